"""Avoidability certificates: proofs replay without collision, refusals are consistent
with brute force over the library, seeding matches the env, the cache detects staleness."""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest

import uav_pursuit_env as U
from uav_pursuit_env import UAVPursuitConfig, UAVPursuitCore
from uav_pursuit_env.evaluation.certificates import (
    Certificate,
    ManoeuvreLibrary,
    _prove,
    acceleration_support,
    actions_from_manoeuvres,
    cache_key,
    certificates_for_suite,
    certificates_path,
    certify_avoidable,
    certify_states,
    certify_suite,
    heading_change_bound,
    prove_unavoidable,
    read_certificates,
    summarise,
    write_certificates,
)
from uav_pursuit_env.evaluation.rollout import suite_initial_states
from uav_pursuit_env.sim import dynamics as dyn
from uav_pursuit_env.sim.errors import InputError


def _replay(cfg: UAVPursuitConfig, cert: Certificate, extra: int) -> dict:
    """Replay the certificate in the PettingZoo env, then zeros for ``extra`` steps."""
    T = len(cert.actions)
    env = U.parallel_env(cfg.replace(max_cycles=T + extra))
    env.reset(options={"state": cert.state})
    for t in range(T + extra):
        a = cert.actions[t] if t < T else np.zeros((cfg.n_uavs, 2))
        _, _, _, _, infos = env.step({f"uav_{i}": a[i] for i in range(cfg.n_uavs)})
    return infos["uav_0"]


@pytest.mark.parametrize(
    "env, seeds",
    [
        ({"n_uavs": 2}, range(40)),
        ({"n_uavs": 3, "evader": "random_heading"}, range(100, 130)),
        ({"n_uavs": 5}, range(200, 230)),
        ({"n_uavs": 2, "scenario": "head_on", "evader": "stationary_then_dash"}, [0]),
        ({"n_uavs": 6, "scenario": "ring", "scenario_params": {"radius": 500.0}}, range(3)),
    ],
)
def test_certified_actions_replay_without_collision(env, seeds):
    """Every certified start: the env, run from the same state with the certificate's actions
    and then zeros for 200 more steps (the target moves; the UAVs do not care), has no
    collision, and its min separation is the certificate's."""
    cfg = UAVPursuitConfig(**env)
    certs = certify_suite(cfg, list(seeds))
    assert any(c.avoidable for c in certs)
    for c in certs:
        assert c.min_separation <= c.separation_bound
        if not c.avoidable:
            assert c.actions is None and c.manoeuvres is None
            continue
        assert c.actions.shape[1:] == (cfg.n_uavs, 2) and c.actions.shape[0] <= c.horizon
        info = _replay(cfg, c, extra=200)
        assert info["collisions"] == 0, c.seed
        assert info["min_separation"] >= cfg.collision_distance
        assert info["min_separation"] == pytest.approx(c.min_separation, rel=1e-9, abs=1e-9)


def test_state_is_the_one_env_reset_with_the_seed_gives():
    cfg = UAVPursuitConfig(n_uavs=4)
    env = U.parallel_env(cfg)
    for s in (0, 7, 12345):
        env.reset(seed=s)
        cert = certify_avoidable(cfg, seed=s)
        np.testing.assert_array_equal(cert.state["uav_pos"], env.core.pos[0])
        np.testing.assert_array_equal(cert.state["uav_vel"], env.core.vel[0])
        np.testing.assert_array_equal(cert.state["target_pos"], env.core.tpos[0])
        suite = suite_initial_states(cfg, [s])
        np.testing.assert_array_equal(cert.state["uav_pos"], suite["uav_pos"][0])
        assert cert.seed == s
    # the suite version agrees with the single-state one
    certs = certify_suite(cfg, [0, 7])
    assert [c.to_dict() | {"seconds": 0} for c in certs] == [
        certify_avoidable(cfg, seed=s).to_dict() | {"seconds": 0} for s in (0, 7)
    ]


def test_start_in_collision_is_never_avoidable():
    cfg = UAVPursuitConfig(n_uavs=3)
    v = np.array([[25.0, 0.0], [-25.0, 0.0], [0.0, 25.0]])
    state = {"uav_pos": np.array([[0.0, 0.0], [15.0, 0.0], [500.0, 500.0]]), "uav_vel": v, "target_pos": np.zeros(2)}
    c = certify_avoidable(cfg, state=state)
    assert not c.avoidable and c.starts_in_collision and c.exhaustive
    assert c.stage == "start_collision" and c.candidates_tried == 0
    assert c.min_separation == pytest.approx(15.0) and c.start_separation == pytest.approx(15.0)
    # diverging but inside the collision distance: still a collision at step 1
    state["uav_vel"] = np.array([[-25.0, 0.0], [25.0, 0.0], [0.0, 25.0]])
    assert not certify_avoidable(cfg, state=state).avoidable


def test_imminent_head_on_is_proven_unavoidable_and_refused_by_the_library():
    """Two UAVs 60 m apart closing at 50 m/s: the bound proves every controller collides;
    without it the exhaustive search refuses having covered the whole library; and 20000
    random per-step command sequences (not in the library) all collide within the proven
    time."""
    cfg = UAVPursuitConfig(n_uavs=2)
    state = {"uav_pos": np.array([[0.0, 0.0], [60.0, 2.0]]), "uav_vel": np.array([[25.0, 0.0], [-25.0, 0.0]]),
             "target_pos": np.zeros(2)}
    c = certify_avoidable(cfg, state=state)
    assert not c.avoidable and c.proven_unavoidable and c.stage == "proven_unavoidable"
    assert c.unavoidable_pair == [0, 1] and 0 < c.collision_within < 2.0
    assert prove_unavoidable(cfg, state=state) == {"proven": True, "pair": [0, 1], "within": c.collision_within}
    r = certify_avoidable(cfg, state=state, prove=False)
    assert not r.avoidable and r.exhaustive and r.stage == "exhaustive" and not r.proven_unavoidable
    assert r.pair_candidates == r.joint_space == ManoeuvreLibrary().size() ** 2
    assert r.min_separation <= r.separation_bound < cfg.collision_distance
    E = 20000
    core = UAVPursuitCore(cfg.replace(evader="stationary"), num_envs=E, seed=0)
    core.reset(state=state)
    rng = np.random.default_rng(1)
    for _ in range(math.ceil(c.collision_within / cfg.dt)):
        core.step(rng.choice([-1.0, 1.0], (E, 2, 2)) * rng.uniform(0.5, 1.0, (E, 2, 2)))
    assert core.metrics()["min_separation"].max() < cfg.collision_distance


def test_heading_change_bound_is_sound_and_tight():
    """No feasible command turns the velocity by more than the bound in one step, and some
    command comes within 1 % of it."""
    for cfg in (UAVPursuitConfig(), UAVPursuitConfig(r_min=200.0, uy_max=3.0, uy_min=-1.0, v_min=15.0)):
        rng = np.random.default_rng(0)
        s = rng.uniform(cfg.v_min, cfg.v_max, 200000)
        s[:5] = [cfg.v_min, cfg.v_max, math.sqrt(max(-cfg.uy_min, cfg.uy_max) * cfg.r_min), 25.0, 30.0]
        s = np.clip(s, cfg.v_min, cfg.v_max)
        a = rng.uniform(-1.2, 1.2, (200000, 2))
        ub = dyn.project_body(dyn.action_to_body(a, cfg), s, cfg.dt, cfg)
        turn = np.abs(np.arctan2(ub[:, 1] * cfg.dt, s + ub[:, 0] * cfg.dt))
        bound = heading_change_bound(cfg)
        assert turn.max() <= bound
        assert turn.max() >= 0.99 * bound


def test_acceleration_support_bounds_every_applied_acceleration():
    """Run 4096 UAVs with random commands for 6 steps; every applied (global) acceleration
    of step k, projected on 32 directions, stays under the support bound from the initial
    heading and speed."""
    cfg = UAVPursuitConfig(n_uavs=1, evader="stationary")
    E, K = 4096, 6
    core = UAVPursuitCore(cfg, num_envs=E, seed=2)
    rng = np.random.default_rng(3)
    phi0 = np.arctan2(core.vel[:, 0, 1], core.vel[:, 0, 0])
    s0 = np.linalg.norm(core.vel[:, 0], axis=-1)
    ang = np.arange(32) * (2 * np.pi / 32)
    dirs = np.broadcast_to(np.stack((np.cos(ang), np.sin(ang)), -1), (E, 32, 2))
    h = acceleration_support(cfg, phi0, s0, dirs, K)  # (E, 32, K)
    slack = []
    for k in range(K):
        act = rng.choice([-1.0, -0.5, 0.5, 1.0], (E, 1, 2)) if k % 2 else np.sign(rng.normal(size=(E, 1, 2)))
        core.step(act)
        proj = (dirs * core.accel[:, 0, None, :]).sum(-1)  # (E, 32)
        assert np.all(proj <= h[:, :, k] + 1e-9)
        slack.append((h[:, :, k] - proj).min())
    assert min(slack) < 0.05  # and the bound is nearly reached


def test_proofs_never_contradict_certificates_and_random_controls_confirm_them():
    """On 180 random starts (2-5 UAVs, some crowded): no start is both certified and proven
    unavoidable, and from every proven start 4000 random command sequences collide within
    the proven time."""
    n_proven = 0
    for n, half, seeds in ((2, 60.0, range(60)), (3, 80.0, range(60)), (5, 100.0, range(60))):
        cfg = UAVPursuitConfig(n_uavs=n, scenario_params={"uav_half_width": half})
        certs = certify_suite(cfg, list(seeds), prove=False)
        init = suite_initial_states(cfg, list(seeds))
        ok, pair, within = _prove(cfg, init["uav_pos"], init["uav_vel"])
        assert not any(c.avoidable and o for c, o in zip(certs, ok))
        for e in np.where(ok)[0][:6]:
            n_proven += 1
            E = 4000
            core = UAVPursuitCore(cfg.replace(evader="stationary"), num_envs=E, seed=int(e))
            core.reset(state={k: v[e] for k, v in init.items()})
            rng = np.random.default_rng(int(e))
            for _ in range(max(1, math.ceil(within[e] / cfg.dt))):
                core.step(rng.uniform(-1.0, 1.0, (E, n, 2)) * rng.choice([1.0, 3.0], (E, n, 1)))
            assert core.metrics()["min_separation"].max() < cfg.collision_distance
    assert n_proven >= 10


def test_exhaustive_stage_agrees_with_brute_force_over_the_joint_library():
    """With a small library (5 manoeuvres per UAV, 125 joint ones for 3 UAVs), the pairwise
    constraint search gives the same verdict as simulating every joint manoeuvre, and when
    it certifies, the largest smallest separation."""
    lib = ManoeuvreLibrary(lateral=(-1.0, 0.0, 1.0), longitudinal=(0.0,), phase_steps=(4, 12),
                           structured=False, random_samples=0, repair_rounds=0, optimise_steps=64,
                           escape_rounds=0)  # the library alone (the escape search looks beyond it)
    cfg = UAVPursuitConfig(n_uavs=3, collision_distance=45.0)
    seeds = list(range(40))
    certs = certify_suite(cfg, seeds, library=lib)
    cmd, steps = lib.manoeuvres()
    D = len(steps)
    joint = np.array(list(itertools.product(range(D), repeat=3)))
    init = suite_initial_states(cfg, seeds)
    E, J = len(seeds), len(joint)
    core = UAVPursuitCore(cfg.replace(evader="stationary"), num_envs=E * J)
    core.reset(state={k: np.repeat(v, J, axis=0) for k, v in init.items()})
    a, k = np.tile(cmd[joint], (E, 1, 1)), np.tile(steps[joint], (E, 1))[..., None]
    for t in range(int(steps.max())):
        core.step(np.where(t < k, a, 0.0))
    # then straight flight, long enough for every pair to pass its closest approach
    # (|d| <= ~2 km, |w| >= ~1e-2 m/s would need longer; checked below)
    zero = np.zeros_like(a)
    for _ in range(400):
        core.step(zero)
    i, j = np.triu_indices(3, 1)
    d = core.pos[:, j] - core.pos[:, i]
    w = core.vel[:, j] - core.vel[:, i]
    assert np.all(((d * w).sum(-1) >= 0) | (np.linalg.norm(d, axis=-1) > 1e5))  # all separating now
    brute = core.metrics()["min_separation"].reshape(E, J).max(1)
    verdicts = [c.avoidable for c in certs]
    assert 0 < sum(verdicts) < E  # the threshold makes both verdicts occur
    stages = {c.stage for c in certs}
    assert "exhaustive" in stages
    for c, b in zip(certs, brute):
        if c.starts_in_collision:
            assert not c.avoidable
            continue
        assert c.avoidable == (b >= cfg.collision_distance + 1e-6)
        assert c.exhaustive
        if c.stage == "exhaustive" and c.avoidable:
            assert c.min_separation == pytest.approx(b, rel=1e-9)
        assert c.min_separation <= b * (1 + 1e-9)


def test_exhaustive_stage_certifies_what_the_cheap_stage_misses():
    """Head-on 1 km apart: flying straight collides; with the cheap stage reduced to
    "all straight", the exhaustive stage must find the escape, and it replays cleanly."""
    lib = ManoeuvreLibrary(structured=False, random_samples=0, repair_rounds=0)
    cfg = UAVPursuitConfig(n_uavs=2, scenario="head_on")
    c = certify_avoidable(cfg, seed=0, library=lib)
    assert c.avoidable and c.stage == "exhaustive" and c.exhaustive
    assert c.min_separation > 100.0  # maximised, not just above 20 m
    assert c.min_separation <= c.separation_bound
    info = _replay(cfg.replace(evader="stationary_then_dash"), c, extra=100)
    assert info["collisions"] == 0
    assert info["min_separation"] == pytest.approx(c.min_separation, rel=1e-9)


def test_zero_action_flies_straight_at_constant_speed():
    """The premise of the closed-form future: action (0, 0) is zero acceleration exactly."""
    cfg = UAVPursuitConfig(n_uavs=4, v_min=20.0)
    core = UAVPursuitCore(cfg, num_envs=64, seed=3)
    core.step(np.random.default_rng(0).uniform(-1, 1, (64, 4, 2)))  # arbitrary speeds/headings
    v0 = core.vel.copy()
    p0 = core.pos.copy()
    for _ in range(10):
        core.step(np.zeros((64, 4, 2)))
    np.testing.assert_array_equal(core.vel, v0)
    np.testing.assert_allclose(core.pos, p0 + 10 * cfg.dt * v0, rtol=0, atol=1e-9)
    assert np.all(core.accel == 0.0)


def test_single_uav_and_far_apart_starts():
    one = certify_avoidable(UAVPursuitConfig(n_uavs=1), seed=0)
    assert one.avoidable and one.min_separation == math.inf and one.actions.shape == (0, 1, 2)
    # diverging UAVs: flying straight is the certificate (no manoeuvre needed)
    st = {"uav_pos": np.array([[0.0, 0.0], [500.0, 0.0]]), "uav_vel": np.array([[-25.0, 0.0], [25.0, 0.0]]),
          "target_pos": np.zeros(2)}
    c = certify_avoidable(UAVPursuitConfig(), state=st)
    assert c.avoidable and c.manoeuvres == [[0.0, 0.0, 0], [0.0, 0.0, 0]]
    assert c.actions.shape == (0, 2, 2) and c.min_separation == pytest.approx(500.0)


def test_horizon_caps_the_phase_lengths():
    lib = ManoeuvreLibrary()
    assert lib.steps(4) == (1, 2, 3, 4)
    assert lib.size(4) == 1 + 14 * 4 and lib.size() == 113
    c = certify_avoidable(UAVPursuitConfig(n_uavs=3), seed=5, horizon=4)
    assert c.horizon == 4
    if c.avoidable:
        assert c.actions.shape[0] <= 4


def test_certificate_json_roundtrip():
    cfg = UAVPursuitConfig(n_uavs=3)
    for c in certify_suite(cfg, [1, 2, 3, 4]):
        d = json.loads(json.dumps(c.to_dict(with_state=True)))
        back = Certificate.from_dict(d, library=c.library)
        assert back.avoidable == c.avoidable and back.min_separation == c.min_separation
        if c.avoidable:
            np.testing.assert_array_equal(back.actions, c.actions)
            np.testing.assert_array_equal(back.actions, actions_from_manoeuvres(d["manoeuvres"]))
        np.testing.assert_array_equal(back.state["uav_pos"], c.state["uav_pos"])


def test_bad_input_raises_input_error():
    cfg = UAVPursuitConfig(n_uavs=2)
    good = {"uav_pos": np.zeros((2, 2)) + [[0.0, 0.0], [100.0, 0.0]], "uav_vel": np.full((2, 2), 20.0),
            "target_pos": np.zeros(2)}
    with pytest.raises(InputError, match="either state or seed"):
        certify_avoidable(cfg, state=good, seed=1)
    with pytest.raises(InputError, match="shape"):
        certify_avoidable(cfg, state={**good, "uav_pos": np.zeros((3, 2))})
    with pytest.raises(InputError, match="finite"):
        certify_avoidable(cfg, state={**good, "uav_pos": np.full((2, 2), np.nan)})
    with pytest.raises(InputError, match="speeds"):
        certify_avoidable(cfg, state={**good, "uav_vel": np.ones((2, 2))})
    with pytest.raises(InputError, match="dict"):
        certify_avoidable(cfg, state=[1, 2])
    with pytest.raises(InputError, match="horizon"):
        certify_avoidable(cfg, seed=0, horizon=0)
    with pytest.raises(InputError, match="margin"):
        certify_avoidable(cfg, seed=0, margin=-1.0)
    with pytest.raises(InputError, match="seed"):
        certify_avoidable(cfg, seed=1.5)
    with pytest.raises(InputError, match="empty"):
        certify_suite(cfg, [])
    with pytest.raises(InputError, match="ints"):
        certify_suite(cfg, [1, "2"])
    with pytest.raises(InputError, match="lateral"):
        ManoeuvreLibrary(lateral=(0.0, 2.0))
    with pytest.raises(InputError, match="phase_steps"):
        ManoeuvreLibrary(phase_steps=(0, 3))
    with pytest.raises(InputError, match="phase_steps"):
        ManoeuvreLibrary(phase_steps=(1.5,))
    with pytest.raises(InputError, match="at least one command"):
        ManoeuvreLibrary(lateral=(0.0,), longitudinal=(0.0,))
    with pytest.raises(InputError, match="library must be"):
        certify_avoidable(cfg, seed=0, library={"lateral": (1.0,)})
    with pytest.raises(InputError, match="unknown library keys"):
        ManoeuvreLibrary.from_dict({"laterals": [1.0]})


def test_suite_cache_roundtrip_and_staleness(tmp_path, monkeypatch):
    cfg = UAVPursuitConfig(n_uavs=3)
    seeds = [3, 4, 5]
    path = certificates_path(tmp_path / "demo.json")
    assert path.name == "demo.certificates.json"
    got = certificates_for_suite(cfg, seeds, cache=path, suite="demo")
    assert sorted(got) == seeds and path.exists()
    doc = json.loads(path.read_text())
    assert doc["summary"]["episodes"] == 3 and doc["suite"] == "demo"

    import uav_pursuit_env.evaluation.certificates.cache as C  # where certificates_for_suite looks it up

    def boom(*a, **k):  # the second call must come from the file
        raise AssertionError("recomputed")

    monkeypatch.setattr(C, "certify_suite", boom)
    again = certificates_for_suite(cfg, seeds, cache=path)
    assert again == {int(k): v for k, v in doc["certificates"].items()}
    assert read_certificates(path, cfg, seeds[:2]) is not None  # a subset is served
    # fields that cannot change a verdict do not invalidate the cache ...
    assert read_certificates(path, cfg.replace(evader="random_heading", sep_penalty=3.0), seeds) is not None
    # ... everything else does
    assert read_certificates(path, cfg.replace(collision_distance=25.0), seeds) is None
    assert read_certificates(path, cfg.replace(r_min=300.0), seeds) is None
    assert read_certificates(path, cfg, seeds, library=ManoeuvreLibrary(phase_steps=(1, 2))) is None
    assert read_certificates(path, cfg, seeds, horizon=10) is None
    assert read_certificates(path, cfg, seeds + [6]) is None
    # a seed that now draws another state (e.g. a changed scenario generator)
    doc["certificates"]["4"]["state_digest"] = "0" * 16
    path.write_text(json.dumps(doc))
    assert read_certificates(path, cfg, seeds) is None
    assert read_certificates(tmp_path / "missing.json", cfg, seeds) is None
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(InputError, match="not a readable"):
        read_certificates(bad, cfg, seeds)
    bad.write_text(json.dumps({"format": "something else"}))
    with pytest.raises(InputError, match="not a certificates file"):
        read_certificates(bad, cfg, seeds)
    with pytest.raises(InputError, match="seeded"):
        write_certificates(tmp_path / "x.json", cfg, certify_states(cfg, suite_initial_states(cfg, [1])))
    assert cache_key(cfg)["hash"] != cache_key(cfg, margin=1.0)["hash"]


def test_module_docstring_examples():
    import doctest

    import uav_pursuit_env.evaluation.certificates as S

    assert doctest.testmod(S).failed == 0


def test_summary_counts():
    cfg = UAVPursuitConfig(n_uavs=5)
    certs = certify_suite(cfg, list(range(20)))
    s = summarise(certs)
    assert s == summarise([c.to_dict() for c in certs])
    assert s["episodes"] == 20
    assert s["certified_avoidable"] + s["not_certified"] == 20
    assert s["not_certified"] == s["starts_in_collision"] + s["proven_unavoidable_excl_start"] + s["undecided"]
    assert s["starts_in_collision"] == sum(c.start_separation < cfg.collision_distance for c in certs) > 0
    assert s["proven_unavoidable_excl_start"] > 0


def test_bundled_suite_certificates_are_current():
    """The committed ``uav_pursuit_env/evaluation/suites/<name>.certificates.json`` match the current code
    (cache key and every initial state), and re-certifying a few episodes agrees; if this
    fails, regenerate them: ``python benchmarks/certify_library.py --write-cache``."""
    from pathlib import Path

    suites = Path(__file__).resolve().parent.parent / "uav_pursuit_env" / "evaluation" / "suites"
    files = sorted(suites.glob("*.certificates.json"))
    if not files:
        pytest.skip("no bundled certificates")
    for f in files:
        suite = json.loads((suites / f.name.replace(".certificates.json", ".json")).read_text())
        cfg = UAVPursuitConfig(**suite["env"])
        stored = read_certificates(f, cfg, suite["seeds"])
        assert stored is not None, f"{f.name} is stale"
        check = suite["seeds"][:3]
        for c in certify_suite(cfg, check):
            assert stored[c.seed]["avoidable"] == c.avoidable
            assert stored[c.seed]["min_separation"] == pytest.approx(c.min_separation, rel=1e-12)


def test_certificates_for_episodes_reads_stored_never_writes_it_and_caches_the_rest(tmp_path, monkeypatch):
    import uav_pursuit_env.evaluation.certificates as S

    cfg = UAVPursuitConfig(n_uavs=3)
    seeds = [3, 4, 5]
    stored = certificates_path(tmp_path / "suite.json")
    certificates_for_suite(cfg, seeds, cache=stored, suite="suite")
    before = stored.read_text()
    cache = tmp_path / "out" / "certificates.json"
    cache.parent.mkdir()
    got, where = S.certificates_for_episodes(cfg, seeds[::-1], stored=stored, cache=cache)
    assert "stored with the suite" in where and not cache.exists()
    assert [c["seed"] for c in got] == seeds[::-1]  # in the order asked
    # a config the stored file does not cover: computed once, cached beside the run, the stored file untouched
    other = cfg.replace(collision_distance=30.0)
    got2, where2 = S.certificates_for_episodes(other, seeds, stored=stored, cache=cache)
    assert where2.startswith("computed") and cache.exists() and stored.read_text() == before
    assert [c["collision_distance"] for c in got2] == [30.0] * 3

    def boom(*a, **k):
        raise AssertionError("recomputed")

    import uav_pursuit_env.evaluation.certificates.cache as C  # where certificates_for_episodes looks it up

    monkeypatch.setattr(C, "certify_suite", boom)
    got3, where3 = S.certificates_for_episodes(other, seeds, stored=stored, cache=cache)
    assert where3.startswith("cached") and got3 == got2
    with pytest.raises(AssertionError, match="recomputed"):  # no cache, nothing stored: computed
        S.certificates_for_episodes(other, [7])
