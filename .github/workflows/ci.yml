name: ci

# Lint, the host test suite, the fuzz job and the C codec test, as .ci/run runs them
# (the SocketCAN tests are the socketcan workflow). GitHub sets CI=true, so make
# installs the exact versions of requirements-lock.txt.
on:
  push:
  pull_request:
  workflow_dispatch:

jobs:
  lint:
    runs-on: ubuntu-latest
    timeout-minutes: 15
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      - name: ruff and mypy (strict)
        run: make lint

  host-tests:
    runs-on: ubuntu-latest
    timeout-minutes: 30
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      - name: can-utils (log2asc, for the candump-log test)
        run: sudo apt-get update && sudo apt-get install -y can-utils
      - name: the host test suite
        run: make test
      - name: the C codec (cantools-generated C, gcc -Werror, a recorded run)
        run: make c-test

  fuzz:
    runs-on: ubuntu-latest
    timeout-minutes: 30
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      - name: hypothesis on every receive path (2500 examples each)
        run: |
          make .venv/.installed
          .venv/bin/python -m pytest -q -m fuzz --hypothesis-profile=fuzz -p no:cacheprovider
