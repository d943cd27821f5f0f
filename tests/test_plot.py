"""The run plot: every track visible, legends outside the data, sections shaded and
named, the firmware's estimates against truth."""

from __future__ import annotations

import pytest

from tests.helpers import one_line_error

pytest.importorskip("matplotlib")


def test_plot_shows_every_track_and_the_estimates(short_run):
    """The figure of the short run at mu = 0 (its PNG file: tests/test_cli.py)."""
    import matplotlib.pyplot as plt

    from hil.analysis.plot import run_figure

    result = short_run.result
    fig = run_figure(result)
    try:
        speed, slip, distance = fig.axes[:3]
        tracks = [line for line in speed.get_lines() if line.get_label().startswith("track")]
        assert len(tracks) == 3
        # B and C run at the same speed at mu = 0: told apart by style and marker
        assert len({(line.get_linestyle(), line.get_marker()) for line in tracks}) == 3
        labels = [line.get_label() for line in slip.get_lines()]
        assert {"true A", "estimated A", "estimated C"} <= set(labels)
        assert {"estimated - true", "naive odometry - true"} <= \
            {line.get_label() for line in distance.get_lines()}
        for ax in fig.axes[:3]:  # legend right of the data
            box = ax.get_legend().get_window_extent()
            assert box.x0 >= ax.get_window_extent().x1
        names = {text.get_text() for text in speed.texts}
        assert {row["name"] for row in result.report.to_json()["sections"]} <= names
        assert len(speed.patches) >= len(result.report.to_json()["sections"])  # shading
    finally:
        plt.close(fig)


def test_plot_without_matplotlib_is_one_line(short_network, tmp_path, capsys, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "matplotlib", None)
    err = one_line_error(capsys, ["run", "-q", "--network", str(short_network), "--plot",
                                  str(tmp_path / "r.png")])
    assert "pip install 'inpipe[plot]'" in err
    assert not list(tmp_path.iterdir())
