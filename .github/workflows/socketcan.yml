name: socketcan

on:
  push:
  pull_request:
  workflow_dispatch:

jobs:
  socketcan:
    runs-on: ubuntu-latest
    timeout-minutes: 20
    steps:
      - uses: actions/checkout@v4

      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"

      - name: Install vcan kernel module and can-utils
        run: |
          sudo apt-get update
          sudo apt-get install -y linux-modules-extra-$(uname -r) can-utils

      - name: Bring up vcan0
        run: |
          sudo modprobe vcan
          sudo ip link add dev vcan0 type vcan
          sudo ip link set up vcan0
          ip -details link show vcan0

      - name: Install the project
        run: |
          python -m pip install --upgrade pip
          pip install -e ".[dev]"

      - name: Tests against vcan0
        run: pytest -m socketcan -p no:cacheprovider -v
