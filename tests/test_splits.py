"""The seed split: suites carry their role, selection tools refuse test seeds, reports print the role."""

from __future__ import annotations

import json

import pytest
from hypothesis import given
from hypothesis import strategies as st

from uav_pursuit_cli.main import main
from uav_pursuit_env.evaluation import splits
from uav_pursuit_env.evaluation.suites import SUITES, bundled_suites, load_suite
from uav_pursuit_env.sim.errors import InputError


def test_the_ranges_are_disjoint_and_adjacent():
    rs = [splits.RANGES[r] for r in splits.ROLES]
    assert rs[0].start == 0 and all(a.stop == b.start for a, b in zip(rs, rs[1:]))
    assert [len(r) for r in rs] == [1_000_000] * 3
    assert splits.SELECTION_ROLES == ("design", "validation")
    for role, start in splits.SAFETY_EVAL_START.items():
        assert splits.role_of_seed(start) == role


@given(st.integers(-10, 4_000_000))
def test_role_of_seed_is_the_range_that_holds_it(seed):
    role = splits.role_of_seed(seed)
    holders = [r for r in splits.ROLES if seed in splits.RANGES[r]]
    assert (holders == [role]) if role is not None else (holders == [])


def test_every_bundled_suite_has_a_role_that_holds_its_seeds():
    roles = {}
    blocks = {}
    for name in bundled_suites():
        raw = json.loads((SUITES / f"{name}.json").read_text())
        assert raw.get("role") in splits.ROLES, name  # written in the file, not inferred
        suite = load_suite(name)
        roles[name] = suite["role"]
        r = splits.RANGES[suite["role"]]
        assert all(s in r for s in suite["seeds"]), name
        if suite["role"] != "design":
            assert len(suite["seeds"]) >= 500, name
            assert (suite["seeds"][0] - r.start) % splits.SUITE_BLOCK == 0
            assert max(suite["seeds"]) - suite["seeds"][0] < splits.SUITE_BLOCK
            blocks[name] = set(suite["seeds"])
            assert not set(suite["seeds"]) & set(range(splits.SAFETY_EVAL_START[suite["role"]], r.stop))
    assert {n for n, r in roles.items() if r == "design"} >= {"random_2uav", "random_5uav", "head_on",
                                                              "random_2uav_random_heading", "tune_train_5uav"}
    for n in ("2uav", "5uav", "2uav_random_heading", "5uav_random_heading", "10uav_ring", "10uav_swarm",
              "10uav_swarm_random_heading"):
        assert roles[f"test_{n}"] == "test" and roles[f"validation_{n}"] == "validation"
    names = sorted(blocks)
    for i, a in enumerate(names):  # disjoint blocks
        for b in names[i + 1:]:
            assert not blocks[a] & blocks[b], (a, b)


def _suite(tmp_path, **doc):
    p = tmp_path / "s.json"
    p.write_text(json.dumps({"env": {"n_uavs": 2, "max_cycles": 5}, **doc}))
    return p


def test_a_suite_whose_seeds_leave_its_role_is_an_error(tmp_path):
    with pytest.raises(InputError, match=r"role 'test' holds seeds \[2_000_000, 3_000_000\), but seed 5 "):
        load_suite(_suite(tmp_path, role="test", seeds=[2_000_000, 5]))
    with pytest.raises(InputError, match="role must be one of design, validation, test"):
        load_suite(_suite(tmp_path, role="holdout", seeds=[1]))
    with pytest.raises(InputError, match="span several roles"):
        load_suite(_suite(tmp_path, seeds=[1, 2_000_001]))
    with pytest.raises(InputError, match="leave every range|must lie in"):  # a negative seed
        load_suite(_suite(tmp_path, seeds=[-1]))
    with pytest.raises(InputError, match="name must be a non-empty string"):
        load_suite(_suite(tmp_path, name=7, seeds=[1]))
    assert load_suite(_suite(tmp_path, seeds=[2_000_000, 2_000_001]))["role"] == "test"  # inferred
    assert load_suite(_suite(tmp_path, seeds=[1_000_000]))["role"] == "validation"


def test_refusals_name_the_seed_and_the_tool():
    splits.refuse_test_seeds(range(1_999_990, 2_000_000), "x")
    with pytest.raises(InputError, match=r"^mytool chooses on its seeds, and seed 2000000 is a test seed"):
        splits.refuse_test_seeds(range(1_999_990, 2_000_010), "mytool")
    with pytest.raises(InputError, match="is a test suite"):
        splits.refuse_test_suite(load_suite("test_2uav"), "mytool")
    splits.refuse_test_suite(load_suite("validation_2uav"), "mytool")
    assert splits.seeds_label([1, 2]) == "design seeds"
    assert splits.seeds_label([1, 2_000_000]) == "seeds of mixed roles"
    assert splits.seeds_label([3_000_000]) == "seeds outside the split"


def _refused(capsys, tmp_path, argv):
    out = tmp_path / "out"
    code = main([*argv, "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1 and err.startswith("error: ") and "test" in err, err
    assert not out.exists()
    return err


def test_tune_tracker_refuses_test_suites(capsys, tmp_path):
    pytest.importorskip("optuna")
    err = _refused(capsys, tmp_path, ["tune-tracker", "--train-suite", "test_5uav", "--trials", "1"])
    assert "--train-suite" in err
    err = _refused(capsys, tmp_path, ["tune-tracker", "--heldout-suite", "test_5uav", "--trials", "1"])
    assert "--heldout-suite" in err


def test_tune_refuses_test_suites_and_test_seeds(capsys, tmp_path):
    pytest.importorskip("ray")
    pytest.importorskip("optuna")
    base = ["tune", "--hyperparams", "ppo_2uav", "--num-samples", "1", "--max-timesteps", "256"]
    _refused(capsys, tmp_path, [*base, "--eval-suite", "test_2uav"])
    err = _refused(capsys, tmp_path, [*base, "--eval-seed-start", "1999999", "--eval-episodes", "3"])
    assert "seed 2000000" in err


def test_select_shield_margin_refuses_test_seeds(capsys):
    from benchmarks.select_shield_margin import main as select

    assert select(["--suite", "test_2uav", "--episodes", "2"]) == 2
    assert "is a test suite" in capsys.readouterr().err
    assert select(["--first-seed", "2000000", "--episodes", "2"]) == 2
    assert "seed 2000000 is a test seed" in capsys.readouterr().err


def test_tune_tracker_library_refuses_a_test_suite(tmp_path):
    from baselines.tuning import search_space, tune
    from uav_pursuit_env import UAVPursuitConfig

    with pytest.raises(InputError, match="test suite"):
        tune(UAVPursuitConfig(n_uavs=2), {"name": "a", "seeds": [1]}, {"name": "b", "role": "test", "seeds": [2]},
             search_space(["alpha"], {}, {}), 1, 0, tmp_path)
    with pytest.raises(InputError, match="test seed"):
        tune(UAVPursuitConfig(n_uavs=2), {"name": "a", "seeds": [2_000_001]}, {"name": "b", "seeds": [2]},
             search_space(["alpha"], {}, {}), 1, 0, tmp_path)


def test_evaluate_names_the_role_of_its_seeds(capsys, tmp_path):
    out = tmp_path / "ev"
    code = main(["evaluate", "--episodes", "2", "--seed", "2000000", "--alpha", "0", "--no-certify",
                 "--set", "max_cycles=3", "--out", str(out)])
    assert code == 0
    assert "test seeds 2000000-2000001" in capsys.readouterr().out
    assert json.loads((out / "config.json").read_text())["seed_role"] == "test seeds"
