"""The three nodes as separate processes on python-can's ``udp_multicast`` inside a
private network namespace whose only interface is the loopback (``unshare -n``), as the
README's recipe runs them: the probe that says whether this machine can, and the script
that starts firmware and host, waits for their ``listening on``, then runs the plant
(optionally with an event, such as a signal, while it runs). Shared by
tests/test_multicast.py and tests/test_interrupted_runs.py."""

from __future__ import annotations

import os
import shlex
import sys
from pathlib import Path
from typing import Any

from devtools.busevents import in_namespace, multicast_unavailable
from tests.helpers import ROOT

__all__ = ["in_namespace", "multicast_unavailable"]

GROUP = "239.74.163.2"
RUN_TIMEOUT_S = 600.0


def three_nodes_script(tmp: Path, node_args: list[str], plant_args: list[str],
                       event: str = "") -> Path:
    """The README's ``three-nodes.sh``, with this test's scenario and output paths: each
    node's stderr and exit status go to files in ``tmp``. ``event``: shell lines run
    while the plant runs (its process id in ``$plant``, firmware's and host's in ``$fw``
    and ``$host``, the output folder in ``$out``)."""
    inpipe = shlex.join([sys.executable, "-m", "hil.cli"])
    bus = shlex.join(["--interface", "udp_multicast", "--channel", GROUP,
                      "--allow-transmit", *node_args])
    out = shlex.quote(str(tmp))
    script = tmp / "three-nodes.sh"
    script.write_text(f"""\
out={out}
{inpipe} firmware {bus} --start-timeout 120 2>$out/fw.err & fw=$!
{inpipe} host {bus} --start-timeout 120 2>$out/host.err & host=$!
n=0
until grep -qs "listening on" $out/fw.err && grep -qs "listening on" $out/host.err; do
    n=$((n + 1))
    if [ $n -gt 1200 ]; then echo "no 'listening on' within 120 s" >&2; kill $fw $host; exit 90; fi
    sleep 0.1
done
{inpipe} plant {bus} {shlex.join(plant_args)} >$out/plant.out 2>$out/plant.err & plant=$!
{event}
wait $plant; echo $? >$out/plant.rc
wait $fw; echo $? >$out/fw.rc
wait $host; echo $? >$out/host.rc
""")
    return script


def run_three(tmp: Path, node_args: list[str], plant_args: list[str],
              event: str = "") -> dict[str, Any]:
    """:func:`three_nodes_script` run in a new namespace: each node's exit status and
    stderr."""
    script = three_nodes_script(tmp, node_args, plant_args, event)
    done = in_namespace(["sh", str(script)], cwd=ROOT, timeout=RUN_TIMEOUT_S,
                        env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert done.returncode == 0, done.stderr

    def text(name: str) -> str:
        path = tmp / name
        return path.read_text(errors="replace") if path.exists() else ""

    status = {n: int(text(f"{n}.rc") or -1) for n in ("plant", "fw", "host")}
    stderr = {n: text(f"{n}.err") for n in ("plant", "fw", "host")}
    return {"rc": status, "stderr": stderr}
