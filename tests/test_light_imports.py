"""Light commands stay light: `inpipe --help` and `inpipe decode` load neither scipy nor
filterpy (the estimator imports filterpy only where a filter is made)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LOG = ROOT / "tests" / "data" / "golden-short-seed1.log"

_PROBE = """
import sys
from hil.cli import main
try:
    main(sys.argv[1:])
except SystemExit:
    pass
heavy = sorted(m for m in ("scipy", "filterpy", "matplotlib", "dask") if m in sys.modules)
print("HEAVY", ",".join(heavy), file=sys.stderr)
"""


@pytest.mark.parametrize(("argv", "said"), [(["--help"], "usage: inpipe"),
                                             (["decode", str(LOG)], "PLANT_MotorEncoder")])
def test_light_commands_import_no_scipy_or_filterpy(argv, said):
    out = subprocess.run([sys.executable, "-c", _PROBE, *argv], capture_output=True,
                         text=True, cwd=ROOT, timeout=120)
    assert said in out.stdout  # the command ran
    line = [x for x in out.stderr.splitlines() if x.startswith("HEAVY")][-1]
    assert line == "HEAVY ", line
