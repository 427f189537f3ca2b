"""Training on a mix of evader modes (training/mixed.py, train --evaders / the 'evaders'
hyperparameter): the mix is the native VecEnvs' episodes side by side, under SB3's contract."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from training.hyperparams import check_evaders  # noqa: E402
from training.mixed import MixedVecEnv, split_envs  # noqa: E402
from uav_pursuit_env import UAVPursuitConfig  # noqa: E402
from uav_pursuit_env.envs.vector import UAVPursuitVecEnv  # noqa: E402
from uav_pursuit_env.sim.errors import ConfigError, InputError  # noqa: E402

TINY = ["--num-envs", "2", "--total-timesteps", "512", "--checkpoint-freq", "0", "--no-progress",
        "--set", "max_cycles=40"]
MODES = ["worst_case", "random_heading"]


def _cli(argv):
    from uav_pursuit_cli.main import main

    return main(argv)


def test_split_envs_is_even_with_the_remainder_first():
    assert split_envs(5, 2) == [3, 2]
    assert split_envs(4, 2) == [2, 2]
    assert split_envs(3, 3) == [1, 1, 1]
    for n in range(1, 20):
        for k in range(1, n + 1):
            parts = split_envs(n, k)
            assert sum(parts) == n and max(parts) - min(parts) <= 1


def test_the_mix_is_the_native_envs_side_by_side_bit_for_bit():
    cfg = UAVPursuitConfig(n_uavs=2, max_cycles=6)
    mix = MixedVecEnv(cfg, MODES, num_envs=3, seed=11)
    assert mix.num_envs == 6 and mix.per_env == 2 and mix.n_envs == 3
    # env e of the mix has seed 11 + e: the first two envs are worst_case, the third random_heading
    wc = UAVPursuitVecEnv(cfg, num_envs=2, seed=11)
    rh = UAVPursuitVecEnv(UAVPursuitConfig(n_uavs=2, max_cycles=6, evader="random_heading"), num_envs=1, seed=13)
    np.testing.assert_array_equal(mix.reset(), np.concatenate([wc.reset(), rh.reset()]))
    rng = np.random.default_rng(0)
    for _ in range(14):  # across two auto-resets
        a = rng.uniform(-1, 1, size=(6, 2))
        o, r, d, i = mix.step(a)
        o1, r1, d1, i1 = wc.step(a[:4])
        o2, r2, d2, i2 = rh.step(a[4:])
        np.testing.assert_array_equal(o, np.concatenate([o1, o2]))
        np.testing.assert_array_equal(r, np.concatenate([r1, r2]))
        np.testing.assert_array_equal(d, np.concatenate([d1, d2]))
        for k, (x, y) in enumerate(zip(i, i1 + i2, strict=True)):
            assert sorted(set(x) - {"evader"}) == sorted(y)
            if "episode_metrics" in y:  # a finished episode names its mode
                assert x["evader"] == ("worst_case" if k < 4 else "random_heading")
                assert x["episode_metrics"] == y["episode_metrics"]
            else:
                assert "evader" not in x
    np.testing.assert_array_equal(mix.core.collisions, np.concatenate([wc.core.collisions, rh.core.collisions]))
    assert [c.evader for c in mix.get_attr("config")] == ["worst_case"] * 4 + ["random_heading"] * 2


def test_the_mix_rejects_bad_actions_before_any_part_steps():
    mix = MixedVecEnv(UAVPursuitConfig(n_uavs=2), MODES, num_envs=2, seed=0)
    obs = mix.reset()
    bad = np.zeros((4, 2))
    bad[3, 0] = np.nan  # the last part's row
    with pytest.raises(InputError):
        mix.step(bad)
    with pytest.raises(InputError):
        mix.step(np.zeros((3, 2)))
    o, *_ = mix.step(np.zeros((4, 2)))  # both parts still at their first step
    fresh = MixedVecEnv(UAVPursuitConfig(n_uavs=2), MODES, num_envs=2, seed=0)
    np.testing.assert_array_equal(fresh.reset(), obs)
    np.testing.assert_array_equal(fresh.step(np.zeros((4, 2)))[0], o)
    with pytest.raises(InputError):
        mix.seed(-1)


@pytest.mark.parametrize("value, msg", [
    ([], "non-empty"), ("worst_case,worst_case", "once"), (["nope"], "unknown evader mode"),
    (["agent"], "target policy"), ([1], "non-empty"), ("worst_case,random_heading,stationary", "scenario copies"),
])
def test_check_evaders_refuses_bad_mixes(value, msg):
    with pytest.raises(ConfigError, match=msg):
        check_evaders(value, 2)
    assert check_evaders("worst_case, random_heading") == MODES


@pytest.mark.slow
def test_train_on_a_mix_end_to_end_with_the_shield_and_resume(tmp_path):
    from training.train import add_train_args, build_model, plan_run

    run = tmp_path / "mix"
    argv = ["train", "--n-uavs", "2", *TINY, "--evaders", "worst_case,random_heading", "--shield", "reciprocal",
            "--lagrangian", "--cost-limit", "0", "--out", str(run)]
    assert _cli(argv) == 0
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["hyperparams"]["evaders"] == MODES and cfg["env"]["evader"] == "worst_case"
    assert cfg["safety"]["shield"] == "reciprocal"
    assert (run / "model.zip").is_file()
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    (events,) = (run / "tb").rglob("events.*")
    acc = EventAccumulator(str(events))
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    assert {"env/worst_case/tracking_cost", "env/random_heading/tracking_cost",
            "env/random_heading/min_separation_mean", "safety/intervention_rate"} <= tags
    assert _cli(["train", "--resume", str(run), "--total-timesteps", "1024", "--no-progress"]) == 0
    import argparse

    p = argparse.ArgumentParser()
    add_train_args(p)
    model, _ = build_model(plan_run(p.parse_args(["--resume", str(run), "--total-timesteps", "2048"]), "x"))
    from training.safe import find_safe_env

    mix = find_safe_env(model.get_env()).venv
    assert isinstance(mix, MixedVecEnv) and mix.evaders == MODES


def _train_refused(tmp_path, capsys, extra, msg):
    """``train`` with ``extra`` fails with one ``error:`` line naming ``msg`` and writes nothing."""
    out = tmp_path / "r"
    assert _cli(["train", "--n-uavs", "2", *TINY, "--out", str(out), *extra]) != 0
    err = capsys.readouterr().err
    assert "error:" in err and msg in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


@pytest.mark.parametrize("extra, msg", [
    (["--evaders", "worst_case,nope"], "unknown evader mode"),
    (["--evaders", "worst_case", "--evader", "random_heading"], "exclude each other"),
    (["--evaders", "worst_case,random_heading,stationary"], "scenario copies"),
    (["--evaders", "agent"], "target policy"),
    (["--algo", "rllib-ppo", "--evaders", "worst_case"], "not supported"),
])
def test_bad_evader_mixes_are_one_line_errors_and_write_nothing(tmp_path, capsys, extra, msg):
    _train_refused(tmp_path, capsys, extra, msg)


def test_a_hyperparameter_file_can_ask_for_the_mix(tmp_path, capsys):
    hp = tmp_path / "hp.yaml"
    hp.write_text("algo: ppo\nevaders: [random_heading, worst_case]\nn_steps: 64\nbatch_size: 128\n")
    run = tmp_path / "run"
    assert _cli(["train", "--hyperparams", str(hp), "--n-uavs", "2", *TINY, "--out", str(run)]) == 0
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["hyperparams"]["evaders"] == ["random_heading", "worst_case"]
    assert cfg["env"]["evader"] == "random_heading"
    hp.write_text("algo: ppo\nevaders: 5\n")
    assert _cli(["train", "--hyperparams", str(hp), "--n-uavs", "2", *TINY, "--out", str(tmp_path / "bad")]) != 0
    assert "evaders" in capsys.readouterr().err and not (tmp_path / "bad").exists()


# ------------------------------------------------------------------ behaviour cloning warm start
def test_clone_brings_the_policy_to_the_tracker(tmp_path):
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    from baselines import CollisionAvoidanceTracker
    from training.imitation import BCSettings, clone, demonstrate

    cfg = UAVPursuitConfig(n_uavs=2, max_cycles=30)
    env = VecNormalize(MixedVecEnv(cfg, MODES, num_envs=4, seed=3), gamma=0.98)
    model = PPO("MlpPolicy", env, n_steps=32, batch_size=64, seed=0, device="cpu")
    tracker = CollisionAvoidanceTracker(cfg, alpha=0.0)
    raw, act, ret = demonstrate(env, tracker.act_batch, 400, 0.98)
    assert raw.shape == (400, env.observation_space.shape[0]) and act.shape == (400, 2) and ret.shape == (400,)
    assert np.all(np.abs(act) <= 1.0)
    np.testing.assert_allclose(act, np.clip(tracker.act_batch(raw), -1, 1), rtol=0, atol=1e-6)
    test_raw, test_act, _ = demonstrate(VecNormalize(MixedVecEnv(cfg, MODES, num_envs=4, seed=50)),
                                        tracker.act_batch, 400, 0.98)

    def mse() -> float:
        obs = torch.as_tensor(env.normalize_obs(test_raw), dtype=torch.float32)
        with torch.no_grad():
            mean = model.policy.get_distribution(obs).distribution.mean.numpy()
        return float(np.mean((mean - test_act) ** 2))

    before = mse()
    log_std = model.policy.log_std.detach().clone()
    fit = clone(model, BCSettings(steps=4000, epochs=20, batch_size=256), seed=0)
    after = mse()
    assert fit["samples"] == 4000 and math.isfinite(fit["value_mse"])
    assert after < 0.5 * before  # on episodes it was not fitted on
    assert torch.equal(model.policy.log_std.detach(), log_std)


def test_train_with_a_bc_warm_start_records_it(tmp_path, capsys):
    run = tmp_path / "bc"
    argv = ["train", "--n-uavs", "2", *TINY, "--evaders", "worst_case,random_heading", "--bc-steps", "800",
            "--bc-epochs", "2", "--bc-alpha", "0.01", "--out", str(run)]
    assert _cli(argv) == 0
    assert "behaviour cloning: the tracker (alpha 0.01) on 800 agent-steps" in capsys.readouterr().out
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["bc"] == {"steps": 800, "alpha": 0.01, "epochs": 2, "batch_size": 4096, "lr": 0.001,
                         "teacher": "tracker"}
    assert _cli(["train", "--resume", str(run), "--bc-steps", "10"]) != 0
    assert "--bc-steps" in capsys.readouterr().err


def test_the_shielded_teacher_demonstrates_what_the_shield_flies():
    from stable_baselines3.common.vec_env import VecNormalize

    from baselines import CollisionAvoidanceTracker
    from training.imitation import demonstrate
    from training.safe import safe_env

    cfg = UAVPursuitConfig(n_uavs=3, max_cycles=30, scenario="swarm", k_neighbors=2)
    safety = {"shield": "reciprocal", "shield_options": {}, "shield_penalty": 0.0, "lagrangian": None}

    def stack():
        return VecNormalize(safe_env(MixedVecEnv(cfg, MODES, num_envs=2, seed=4), cfg, safety), gamma=0.98)

    tracker = CollisionAvoidanceTracker(cfg, alpha=0.0)
    raw, nominal, ret = demonstrate(stack(), tracker.act_batch, 600, 0.98)
    raw_f, flown, ret_f = demonstrate(stack(), tracker.act_batch, 600, 0.98, flown=True)
    np.testing.assert_array_equal(raw, raw_f)  # the same episodes: the env flies the shielded commands either way
    np.testing.assert_array_equal(ret, ret_f)
    np.testing.assert_allclose(nominal, np.clip(tracker.act_batch(raw), -1, 1), rtol=0, atol=1e-6)
    changed = np.any(flown != nominal, axis=1)
    assert 0 < changed.sum() < len(changed)  # the shield replaced some commands, and only some
    assert np.all(np.abs(flown) <= 1.0)
    from training.imitation import BCSettings

    with pytest.raises(ConfigError, match="teacher must be one of tracker, shielded"):
        BCSettings(steps=10, teacher="oracle")
    with pytest.raises(ConfigError, match="needs a shield"):
        demonstrate(VecNormalize(MixedVecEnv(cfg, MODES, num_envs=2, seed=4)), tracker.act_batch, 10, 0.98,
                    flown=True)


def test_train_with_the_shielded_teacher_records_it(tmp_path, capsys):
    run = tmp_path / "bc"
    argv = ["train", "--n-uavs", "2", *TINY, "--evaders", "worst_case,random_heading", "--bc-steps", "800",
            "--bc-epochs", "2", "--bc-teacher", "shielded", "--shield", "reciprocal", "--out", str(run)]
    assert _cli(argv) == 0
    out = capsys.readouterr().out
    assert "behaviour cloning: the shield around the tracker (alpha 0), which changed " in out
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["bc"]["teacher"] == "shielded" and cfg["safety"]["shield"] == "reciprocal"


@pytest.mark.parametrize("extra, msg", [
    (["--bc-alpha", "0.1"], "need(s) --bc-steps"),
    (["--bc-steps", "100", "--algo", "sac"], "PPO"),
    (["--bc-steps", "100", "--algo", "rllib-ppo"], "not supported"),
    (["--bc-teacher", "shielded", "--shield", "reciprocal"], "need(s) --bc-steps"),
    (["--bc-steps", "100", "--bc-teacher", "shielded"], "give --shield"),
])
def test_bad_bc_flags_are_one_line_errors_and_write_nothing(tmp_path, capsys, extra, msg):
    _train_refused(tmp_path, capsys, extra, msg)


@pytest.mark.parametrize("extra", [["--bc-steps", "0"], ["--bc-alpha", "-1", "--bc-steps", "5"],
                                   ["--bc-epochs", "0", "--bc-steps", "5"],
                                   ["--bc-teacher", "oracle", "--bc-steps", "5"]])
def test_bad_bc_numbers_are_usage_errors(tmp_path, capsys, extra):
    out = tmp_path / "r"
    with pytest.raises(SystemExit) as exc:
        _cli(["train", "--n-uavs", "2", *TINY, "--out", str(out), *extra])
    assert exc.value.code == 2 and not out.exists()
