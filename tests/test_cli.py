"""Every env and baseline CLI command runs end to end on a tiny budget."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from uav_pursuit_env.cli import main


def test_render_writes_gif_plot_and_metrics(tmp_path):
    out = tmp_path / "r"
    assert main(["render", "--policy", "zero", "--set", "max_cycles=5", "--out", str(out)]) == 0
    for f in ("episode.gif", "trajectory.png", "metrics.json", "config.json"):
        assert (out / f).stat().st_size > 0
    assert json.loads((out / "config.json").read_text())["env"]["max_cycles"] == 5


def test_render_writes_mp4(tmp_path):
    out = tmp_path / "m"
    assert main(["render", "--policy", "random", "--format", "mp4", "--set", "max_cycles=4", "--out", str(out)]) == 0
    assert (out / "episode.mp4").stat().st_size > 1000


def test_evaluate_prints_table_and_writes_results(tmp_path, capsys):
    out = tmp_path / "e"
    assert main(["evaluate", "--episodes", "3", "--alpha", "0,0.02", "--set", "max_cycles=6", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "tracking cost" in text and "α=0.02" in text
    rows = json.loads((out / "summary.json").read_text())
    assert [r["alpha"] for r in rows] == [0.0, 0.02] and rows[0]["episodes"] == 3
    assert (out / "episodes.csv").read_text().count("\n") == 7
    assert (out / "cost_vs_separation.png").exists()


def test_head_on_writes_plot_gif_and_closest_distance(tmp_path):
    out = tmp_path / "h"
    assert main(["head-on", "--set", "max_cycles=8", "--every", "2", "--out", str(out)]) == 0
    rows = json.loads((out / "head_on.json").read_text())
    assert [r["alpha"] for r in rows] == [0.0, 0.02]
    # with alpha = 0 the symmetric UAVs fly through each other (0 m); the metric is exact
    assert rows[0]["closest_distance_m"] < 1.0 and rows[0]["collisions"] > 0
    assert all(0 <= r["time_of_closest_s"] <= 16 for r in rows)
    assert (out / "head_on.png").exists() and (out / "head_on_alpha0.02.gif").exists()
    cfg = json.loads((out / "config.json").read_text())["env"]
    assert cfg["scenario"] == "head_on" and cfg["evader"] == "stationary_then_dash"


def test_head_on_and_sweep_accept_avoidance_options(tmp_path):
    out = tmp_path / "h"
    args = ["head-on", "--no-gif", "--alpha", "0.02", "--centre", "box", "--escape", "cpa",
            "--head-on-cone", "10", "--set", "max_cycles=10", "--out", str(out)]
    assert main(args) == 0
    cfg = json.loads((out / "config.json").read_text())
    assert (cfg["centre"], cfg["escape"], cfg["head_on_cone_deg"]) == ("box", "cpa", 10.0)
    # the options change the head-on result (default: the UAVs almost meet at t = 14 s)
    base = tmp_path / "b"
    assert main(["head-on", "--no-gif", "--alpha", "0.02", "--set", "max_cycles=10", "--out", str(base)]) == 0
    got = json.loads((out / "head_on.json").read_text())[0]["closest_distance_m"]
    ref = json.loads((base / "head_on.json").read_text())[0]["closest_distance_m"]
    assert got > ref + 50
    out = tmp_path / "s"
    assert main(["sweep", "--runs", "2", "--alpha", "0,0.05", "--n-uavs", "2", "--workers", "1",
                 "--head-on-cone", "20", "--set", "max_cycles=5", "--out", str(out)]) == 0
    assert json.loads((out / "config.json").read_text())["head_on_cone_deg"] == 20.0
    with pytest.raises(SystemExit):
        main(["head-on", "--head-on-cone", "95", "--out", str(tmp_path / "x")])
    with pytest.raises(SystemExit):
        main(["sweep", "--centre", "nope", "--out", str(tmp_path / "x")])


def test_sweep_runs_in_parallel_and_writes_figures(tmp_path):
    out = tmp_path / "s"
    args = ["sweep", "--runs", "2", "--alpha", "0,0.05", "--n-uavs", "2", "3", "--workers", "2",
            "--set", "max_cycles=5", "--out", str(out)]
    assert main(args) == 0
    s = json.loads((out / "sweep.json").read_text())
    assert len(s["rows"]) == 4 and set(s["claims"]) == {"2_uavs", "3_uavs"}
    assert (out / "sweep_2uav.png").exists() and (out / "sweep_3uav.png").exists()


def test_bad_cli_input_gives_clear_errors(tmp_path):
    with pytest.raises(SystemExit, match="unknown config keys"):
        main(["evaluate", "--set", "nope=1", "--out", str(tmp_path)])
    with pytest.raises(SystemExit, match="v_min"):
        main(["evaluate", "--set", "v_min=99", "--out", str(tmp_path)])
    with pytest.raises(SystemExit, match="not found"):
        main(["render", "--config", str(tmp_path / "missing.json"), "--out", str(tmp_path)])


def test_console_script_help():
    r = subprocess.run([sys.executable, "-m", "uav_pursuit_env.cli", "--help"], capture_output=True, text=True)
    assert r.returncode == 0
    for cmd in ("render", "bench", "evaluate", "head-on", "sweep"):
        assert cmd in r.stdout
