"""``uav-pursuit safety-eval`` end to end on tiny budgets, its reproducers, and the exact bound."""

from __future__ import annotations

import json

import numpy as np
import pytest

from uav_pursuit_cli.main import main
from uav_pursuit_env.evaluation.reproducers import read_reproducer, replay
from uav_pursuit_env.evaluation.stats import clopper_pearson_upper
from uav_pursuit_env.sim.errors import InputError

BASE = ["safety-eval", "--no-progress", "--evaders", "worst_case", "--k-neighbors", "default"]


def _run(capsys, tmp_path, *argv, name="out"):
    out = tmp_path / name
    code = main([*BASE, *argv, "--out", str(out)])
    cap = capsys.readouterr()
    assert code == 0, cap.err
    return out, json.loads((out / "results.json").read_text()), cap


def test_clopper_pearson_upper_bound():
    assert clopper_pearson_upper(0, 5000) == pytest.approx(1 - 0.05 ** (1 / 5000), rel=1e-12)
    assert clopper_pearson_upper(0, 5000) < 0.0006
    assert clopper_pearson_upper(5, 5) == 1.0
    scipy_stats = pytest.importorskip("scipy.stats")
    # the defining property: P(X <= k | p = upper) = 1 - level
    for k, n in ((1, 50), (3, 100), (10, 1000)):
        p = clopper_pearson_upper(k, n)
        assert scipy_stats.binom.cdf(k, n, p) == pytest.approx(0.05, rel=1e-6)
    with pytest.raises(InputError):
        clopper_pearson_upper(3, 2)
    with pytest.raises(InputError):
        clopper_pearson_upper(0, 0)


def test_clopper_pearson_without_scipy(monkeypatch):
    import builtins

    real = builtins.__import__

    def no_scipy(name, *a, **k):
        if name.startswith("scipy"):
            raise ImportError(name)
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_scipy)
    assert clopper_pearson_upper(0, 100) == pytest.approx(1 - 0.05 ** (1 / 100))
    assert clopper_pearson_upper(2, 100) is None


def test_safety_eval_ustar_writes_results_and_reproducers_that_replay(capsys, tmp_path):
    """u* collides in certified-avoidable 2-UAV starts: every failing start is a reproducer
    that replays in the PettingZoo env to the same first collision and separation."""
    out, res, cap = _run(capsys, tmp_path, "--policy", "ustar", "--n-uavs", "2", "--scenarios", "random",
                         "--episodes", "60", "--role", "validation", "--batch", "25")
    assert res["role"] == "validation" and res["seeds"] == [1_500_000, 1_500_059]
    (row,) = res["rows"]
    assert row["episodes"] == 60 and row["role"] == "validation" and row["intervention_rate"] is None
    assert row["certified_avoidable"] + row["starts_in_collision"] + row["proven_unavoidable"] + row["undecided"] == 60
    assert row["collisions_certified"] >= 1
    assert row["collision_rate_upper95"] == pytest.approx(
        clopper_pearson_upper(row["collisions_certified"], row["certified_avoidable"]))
    assert row["tracking_cost_lo"] <= row["tracking_cost_mean"] <= row["tracking_cost_hi"]
    files = sorted((out / "reproducers").glob("*.json"))
    assert len(files) == row["collisions_certified"] == row["reproducers"]
    for f in files[:3]:
        doc = read_reproducer(f)
        got = replay(f)
        assert got["first_collision_step"] == doc["observed"]["first_collision_step"]
        assert got["min_separation"] == doc["observed"]["min_separation"]
        assert doc["context"]["certificate"]["avoidable"]
    assert "validation seeds 1500000-1500059" in cap.out
    assert (out / "results.csv").exists() and (out / "results.md").exists()
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["role"] == "validation" and cfg["policy"]["policy"] == "ustar"


def test_safety_eval_shield_random_and_model_on_tiny_budgets(capsys, tmp_path):
    """The shield reports an intervention rate; the random nominal is reproducible; a shipped
    model runs where it can read the observations and skips the rest with a note; 'min'
    finds the smallest k the policy supports."""
    few = ["--episodes", "6", "--role", "validation", "--set", "max_cycles=8", "--scenarios", "random,swarm"]
    _, res, _ = _run(capsys, tmp_path, "--policy", "random", "--shield", "--shield-option", "margin=10",
                     "--n-uavs", "3", *few, name="shield")
    for row in res["rows"]:
        assert 0.0 <= row["intervention_rate"] <= 1.0 and "SafetyShield(reciprocal, margin=10)" in row["policy"]
    _, a, _ = _run(capsys, tmp_path, "--policy", "random", "--n-uavs", "2", *few, name="r1")
    _, b, _ = _run(capsys, tmp_path, "--policy", "random", "--n-uavs", "2", *few, "--batch", "4", name="r2")
    assert [r["tracking_cost_mean"] for r in a["rows"]] == [r["tracking_cost_mean"] for r in b["rows"]]
    _, m, cap = _run(capsys, tmp_path, "--policy", "ppo_2uav_worst_case", "--n-uavs", "2,5",
                     "--k-neighbors", "default,min", *few[:-2], "--scenarios", "random", name="model")
    # the 2-UAV network reads one neighbour: 5 UAVs at k_neighbors=1 only (its default k=4 is skipped)
    assert sorted((r["n_uavs"], r["k"]) for r in m["rows"]) == [(2, 1), (5, 1)]
    assert "note: skipped n_uavs=5 random worst_case k=default" in cap.err
    _, t, _ = _run(capsys, tmp_path, "--policy", "tracker", "--n-uavs", "3", "--k-neighbors", "min,default",
                   *few, name="kmin")
    assert sorted({r["k"] for r in t["rows"]}) == [0, 2]


@pytest.mark.parametrize("argv, message", [
    (["--role", "test", "--seed", "5"], "--role test holds seeds"),
    (["--n-uavs", "1"], "at least 2 UAVs"),
    (["--k-neighbors", "x"], "neither an integer"),
    (["--shield-option", "margin=3"], "needs --shield"),
    (["--policy", "ppo_2uav_worst_case", "--n-uavs", "5", "--k-neighbors", "default"], "no configuration"),
    (["--set", "dims=3"], "planar"),
])
def test_safety_eval_refuses_bad_input_before_writing(capsys, tmp_path, argv, message):
    out = tmp_path / "bad"
    code = main([*BASE, "--episodes", "2", "--n-uavs", "2", *argv, "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and message in err, err
    assert not out.exists()


def test_reproducer_refuses_other_files(tmp_path):
    p = tmp_path / "x.json"
    p.write_text(json.dumps({"format": "nope"}))
    with pytest.raises(InputError, match="not a reproducer"):
        replay(p)
    assert np.isfinite(clopper_pearson_upper(0, 10))


def test_cert_cache_serves_sub_blocks_and_runs_pool(capsys, tmp_path, monkeypatch):
    """A run over a block inside an earlier run's reads its certificates from the cache (the
    prover is not called again); episodes.csv pools runs over consecutive blocks."""
    import csv

    import uav_pursuit_env.safety as safety
    from benchmarks.pool_safety_eval import main as pool

    few = ["--policy", "ustar", "--n-uavs", "2", "--scenarios", "random", "--role", "validation",
           "--set", "max_cycles=10", "--cert-cache", str(tmp_path / "cc")]
    _, whole, _ = _run(capsys, tmp_path, *few, "--episodes", "12", name="whole")

    def no_prover(*a, **k):
        raise AssertionError("certified again")

    monkeypatch.setattr(safety, "certify_states", no_prover)
    _, a, _ = _run(capsys, tmp_path, *few, "--episodes", "5", "--seed", "1500000", name="a")
    _, b, _ = _run(capsys, tmp_path, *few, "--episodes", "7", "--seed", "1500005", name="b")
    rows = list(csv.DictReader(open(tmp_path / "a" / "episodes.csv"))) + list(
        csv.DictReader(open(tmp_path / "b" / "episodes.csv")))
    assert [int(r["seed"]) for r in rows] == list(range(1500000, 1500012))
    assert a["rows"][0]["certified_avoidable"] + b["rows"][0]["certified_avoidable"] == whole["rows"][0][
        "certified_avoidable"]
    assert pool(["--runs", str(tmp_path / "a"), str(tmp_path / "b"), "--label", "u", "u",
                 "--reference", str(tmp_path / "whole")]) == 0
    line = [x for x in capsys.readouterr().out.splitlines() if x.startswith("| u |")][0]
    cells = [c.strip() for c in line.strip("|").split("|")]
    assert cells[2].startswith("12 (1500000–1500011)")
    assert cells[3] == f"{whole['rows'][0]['certified_avoidable']} (1500000–1500011)"
    assert cells[8] == "12" and cells[9].startswith("1.000")  # the same episodes as the reference: ratio 1
    assert pool(["--runs", str(tmp_path / "a"), str(tmp_path / "a"), "--label", "u", "u"]) == 2  # a seed twice


def test_certified_only_rolls_out_the_counted_episodes_alone_and_pools(capsys, tmp_path):
    """``--certified-only`` rolls out exactly the certified-avoidable episodes, each the same
    as in a full run (same seed, same batch composition does not matter: the core is per
    episode); pooled with a full block it adds to the collision count and nothing else."""
    import csv

    from benchmarks.pool_safety_eval import main as pool

    few = ["--policy", "ustar", "--n-uavs", "2", "--scenarios", "random", "--role", "validation",
           "--set", "max_cycles=30", "--cert-cache", str(tmp_path / "cc"), "--episodes", "40"]
    _, full, _ = _run(capsys, tmp_path, *few, name="full")
    _, only, cap = _run(capsys, tmp_path, *few, "--certified-only", name="only")
    (f,), (o,) = full["rows"], only["rows"]
    assert only["certified_only"] and not full["certified_only"]
    assert o["rolled_out"] == o["certified_avoidable"] == f["certified_avoidable"] < f["rolled_out"] == 40
    assert o["collisions_certified"] == f["collisions_certified"] >= 1
    assert o["episodes"] == 40 and o["undecided"] == f["undecided"]
    rows_f = {r["seed"]: r for r in csv.DictReader(open(tmp_path / "full" / "episodes.csv"))}
    rows_o = list(csv.DictReader(open(tmp_path / "only" / "episodes.csv")))
    assert {r["certificate"] for r in rows_o} == {"avoidable"} and len(rows_o) == o["rolled_out"]
    for r in rows_o:
        assert r == rows_f[r["seed"]]
    assert "--certified-only" in cap.out
    _, b, _ = _run(capsys, tmp_path, *few[:-1], "20", "--seed", "1500040", "--certified-only", name="b")
    assert pool(["--runs", str(tmp_path / "full"), str(tmp_path / "b"), "--label", "u", "u"]) == 0
    line = [x for x in capsys.readouterr().out.splitlines() if x.startswith("| u |")][0]
    cells = [c.strip() for c in line.strip("|").split("|")]
    n_av = f["certified_avoidable"] + b["rows"][0]["certified_avoidable"]
    assert cells[2].startswith("40 (1500000–1500039)")  # cost and separation: the full block alone
    assert cells[3] == f"{n_av} (1500000–1500059)"
    assert cells[4] == f"**{f['collisions_certified'] + b['rows'][0]['collisions_certified']}**"
    # as a reference, a certified-only run pairs with nothing: only the full block is paired
    assert pool(["--runs", str(tmp_path / "full"), "--label", "u", "--reference", str(tmp_path / "only")]) == 0
    line = [x for x in capsys.readouterr().out.splitlines() if x.startswith("| u |")][0]
    assert [c.strip() for c in line.strip("|").split("|")][8:10] == ["–", "–"]
