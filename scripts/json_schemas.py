"""Write the JSON Schemas of the tool's JSON outputs into the package and their keys into
docs/json-outputs.md, from the typed reports (hil.analysis.schema).

    .venv/bin/python scripts/json_schemas.py          # write them
    .venv/bin/python scripts/json_schemas.py --check  # exit 1 if any is out of date

The test suite runs the check (tests/test_schemas.py).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hil.analysis.schema import SCHEMAS_DIR, docs_text, schema_text, schemas  # noqa: E402

DOCS = ROOT / "docs" / "json-outputs.md"


def outputs() -> dict[Path, str]:
    """Every file this script writes, with its text."""
    files = {SCHEMAS_DIR / f"{name}.schema.json": schema_text(s) for name, s in schemas().items()}
    files[DOCS] = docs_text()
    return files


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only check, write nothing")
    args = parser.parse_args()
    stale = [p for p, text in outputs().items()
             if not p.is_file() or p.read_text(encoding="utf-8") != text]
    if args.check:
        for path in stale:
            print(f"{path.relative_to(ROOT)} is out of date: run scripts/json_schemas.py")
        return 1 if stale else 0
    SCHEMAS_DIR.mkdir(exist_ok=True)
    for path in stale:
        path.write_text(outputs()[path], encoding="utf-8")
        print(f"wrote {path.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
