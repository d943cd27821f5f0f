"""The README's commands run as written: every fenced block whose info string is
``sh runnable`` runs in an empty folder, with the venv's ``inpipe`` on PATH, as one
``sh -e`` script, and must exit 0; the README stays under 300 lines and its links into
the checkout point at files that exist."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from tests.helpers import ROOT

README = ROOT / "README.md"
#: A fenced block: its info string and its body.
FENCE = re.compile(r"^```([^\n]*)\n(.*?)^```\s*$", re.MULTILINE | re.DOTALL)
MAX_LINES = 300


def runnable_blocks(text: str) -> list[str]:
    return [body for info, body in FENCE.findall(text) if info.split() == ["sh", "runnable"]]


def test_readme_is_short_and_its_links_exist():
    text = README.read_text(encoding="utf-8")
    assert len(text.splitlines()) <= MAX_LINES
    links = re.findall(r"\]\(([^)#]+)\)", text)
    assert links
    missing = [link for link in links if "://" not in link and not (ROOT / link).exists()]
    assert missing == []


def test_the_readme_marks_runnable_blocks():
    blocks = runnable_blocks(README.read_text(encoding="utf-8"))
    assert len(blocks) >= 4
    assert runnable_blocks("```sh runnable\ntrue\n```\n```sh\nfalse\n```\n") == ["true\n"]


@pytest.mark.slow
def test_the_readmes_runnable_commands_run_as_written(tmp_path):
    """In one folder, in order (later blocks use the files earlier ones wrote)."""
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    for number, block in enumerate(runnable_blocks(README.read_text(encoding="utf-8")), 1):
        done = subprocess.run(["sh", "-e", "-c", block], cwd=tmp_path, env=env,
                              capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, (number, block, done.stdout[-2000:], done.stderr[-2000:])
