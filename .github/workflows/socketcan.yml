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
          # socket buffers as in the project's VM (hil/vcan_vm.py: GUEST_RMEM_BYTES)
          sudo sysctl -w net.core.rmem_max=8388608 net.core.rmem_default=8388608
          sudo modprobe vcan
          sudo ip link add dev vcan0 type vcan
          sudo ip link set up vcan0
          ip -details link show vcan0

      - name: Install the project
        run: |
          python -m pip install --upgrade pip
          pip install -e ".[dev]" -c requirements-lock.txt

      - name: Tests against vcan0
        run: pytest -m socketcan -p no:cacheprovider -v
