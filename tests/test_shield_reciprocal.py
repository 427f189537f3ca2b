"""The reciprocal filter (baselines/shield/reciprocal.py, planner.py, geometry.py): the invariant it
keeps, the joint plans its UAVs agree on, what it must see, and its geometry against brute force."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from baselines import CollisionAvoidanceTracker, SafetyShield
from baselines.shield.escape import ESCAPE_SEED, escape_noise, escape_scratch, escape_search, sequence_score
from baselines.shield.geometry import cpa, nearest_admissible, vo_constraint
from baselines.shield.planner import ESCAPE, MAXIMIN
from baselines.shield.reciprocal import ReciprocalParams, horizon_seconds, library_commands, required_sensing_range
from uav_pursuit_env.sim import dynamics as dyn
from uav_pursuit_env.sim.config import UAVPursuitConfig
from uav_pursuit_env.sim.core import UAVPursuitCore
from uav_pursuit_env.sim.errors import ConfigError

SETTINGS = settings(max_examples=30, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])


def pair_cpa(pos, vel, t1):
    """Per pair ``(i < j)``: the straight-line closest approach within ``[0, t1]``."""
    n = pos.shape[0]
    out = []
    for i in range(n):
        for j in range(i + 1, n):
            d, w = pos[j] - pos[i], vel[j] - vel[i]
            ww = float(w @ w)
            t = min(max(-float(d @ w) / ww, 0.0), t1) if ww > 0 else 0.0
            out.append(float(np.linalg.norm(d + t * w)))
    return np.array(out)


def zeros_policy(obs):
    return np.zeros(np.shape(obs)[:-1] + (2,))


# ----------------------------------------------------------------------------- what it must see
def test_refuses_a_team_it_cannot_see_whole():
    with pytest.raises(ConfigError, match="k_neighbors"):
        SafetyShield(zeros_policy, UAVPursuitConfig(n_uavs=10))  # k_neighbors = 4 < 9
    cfg = UAVPursuitConfig(n_uavs=3, sensing_range=1000.0)
    with pytest.raises(ConfigError, match="sensing_range"):
        SafetyShield(zeros_policy, cfg)
    need = required_sensing_range(cfg, ReciprocalParams())
    assert need == pytest.approx(25.0 + 2 * 40.0 * (200.0 + 2.0))
    SafetyShield(zeros_policy, cfg.replace(sensing_range=need))
    SafetyShield(zeros_policy, UAVPursuitConfig(n_uavs=10, k_neighbors=9))
    # the other filters do not promise it, so they accept such configs
    SafetyShield(zeros_policy, UAVPursuitConfig(n_uavs=10), filter="gatekeeper")


@pytest.mark.parametrize("filter", ["reciprocal", "gatekeeper"])
def test_refuses_three_dimensions(filter):
    with pytest.raises(ConfigError, match="dims"):
        SafetyShield(zeros_policy, UAVPursuitConfig(n_uavs=3, dims=3), filter=filter)


def test_horizon_defaults_to_the_episode():
    cfg = UAVPursuitConfig(max_cycles=50, dt=1.0, horizon_dt=1.0)
    assert horizon_seconds(cfg, ReciprocalParams()) == 50.0
    assert horizon_seconds(cfg, ReciprocalParams(horizon=0.5)) == 1.0  # never below one step


# ----------------------------------------------------------------------------- the invariant
@SETTINGS
@given(n=st.integers(2, 4), seed=st.integers(0, 2**32 - 1), box=st.sampled_from([300.0, 800.0]))
def test_normal_mode_keeps_the_straight_line_invariant(n, seed, box):
    """From any start where straight flight keeps every pair d_trig apart within the window,
    whatever the nominal commands, one shielded step keeps it so (and the step itself too)."""
    cfg = UAVPursuitConfig(n_uavs=n, evader="stationary")
    prm = ReciprocalParams()
    d_trig, T = cfg.collision_distance + prm.buffer, horizon_seconds(cfg, prm)
    rng = np.random.default_rng(seed)
    for _ in range(200):
        pos = rng.uniform(-box, box, (n, 2))
        phi = rng.uniform(0, 2 * np.pi, n)
        vel = rng.uniform(cfg.v_min, cfg.v_max, n)[:, None] * np.stack((np.cos(phi), np.sin(phi)), -1)
        if pair_cpa(pos, vel, T).min() >= d_trig + 1e-3:
            break
    else:
        return
    core = UAVPursuitCore(cfg, num_envs=1)
    obs = core.reset(state={"uav_pos": pos[None], "uav_vel": vel[None], "target_pos": np.zeros((1, 2))})
    nominal = rng.uniform(-1.5, 1.5, (1, n, 2))
    shield = SafetyShield(lambda o: nominal, cfg)
    act = shield.act_batch(obs)
    assert not shield.last["emergency"].any()
    core.step(act)
    assert core.metrics()["min_separation"][0] >= d_trig - 1e-4
    assert pair_cpa(core.pos[0], core.vel[0], T - cfg.dt).min() >= d_trig - 1e-4


# ----------------------------------------------------------------------------- joint plans
def _rollout(cfg, state, steps, nominal=None):
    core = UAVPursuitCore(cfg, num_envs=1)
    obs = core.reset(state=state)
    shield = SafetyShield(nominal or CollisionAvoidanceTracker(cfg, alpha=0.0), cfg)
    first = None
    for _ in range(steps):
        act = shield.act_batch(obs)
        if first is None:
            first = {k: shield.last[k].copy() for k in ("family", "margin", "emergency")}
        obs = core.step(act).obs
    return float(core.min_sep[0]), first


@pytest.mark.parametrize("skew", [0.0, 0.3])
def test_a_three_uav_conflict_gets_one_joint_plan(skew):
    # three UAVs 150 m from a common point, 120 degrees apart, heading at it (skew: not symmetric)
    cfg = UAVPursuitConfig(n_uavs=3, evader="stationary", max_cycles=40)
    ang = np.array([0.0, 2.1 + skew, 4.2 - skew])
    pos = 150.0 * np.stack((np.cos(ang), np.sin(ang)), -1)
    vel = -25.0 * np.stack((np.cos(ang), np.sin(ang)), -1)
    assert run_straight_min(cfg, pos, vel) < cfg.collision_distance
    sep, first = _rollout(cfg, {"uav_pos": pos, "uav_vel": vel, "target_pos": np.zeros(2)}, cfg.max_cycles)
    assert first["emergency"].all()
    # every member solved the same problem: the same family and the same plan score
    assert len(set(first["family"].ravel().tolist())) == 1
    assert np.ptp(first["margin"]) < 1e-3  # float32 observations: about 1e-6
    assert sep >= cfg.collision_distance


def run_straight_min(cfg, pos, vel):
    core = UAVPursuitCore(cfg.replace(evader="stationary"), num_envs=1)
    core.reset(state={"uav_pos": pos[None], "uav_vel": vel[None], "target_pos": np.zeros((1, 2))})
    for _ in range(cfg.max_cycles):
        core.step(np.zeros((1, cfg.n_uavs, 2)))
    return float(core.min_sep[0])


def test_members_agree_on_random_starts():
    cfg = UAVPursuitConfig(n_uavs=5)
    core = UAVPursuitCore(cfg, num_envs=40, seed=list(range(40)))
    shield = SafetyShield(zeros_policy, cfg)
    shield.act_batch(core.observe())
    fam, mg = shield.last["family"], shield.last["margin"]
    em = shield.last["emergency"].any(axis=1)
    assert em.sum() >= 5  # the case is not vacuous
    for e in np.flatnonzero(em):
        assert len(set(fam[e].tolist())) == 1 and np.ptp(mg[e]) < 1e-3


@pytest.mark.parametrize("seed", [1600123, 1600224])
def test_five_uav_starts_that_need_the_whole_search(seed):
    # validation starts the certificate escapes: 1600123 only with the restarts (its repaired
    # plan is 16.6 m), 1600224 only if every member ranks scores equal up to rounding alike
    cfg = UAVPursuitConfig(n_uavs=5, max_cycles=30)
    core = UAVPursuitCore(cfg, num_envs=1, seed=[seed])
    shield = SafetyShield(CollisionAvoidanceTracker(cfg, alpha=0.0), cfg)
    obs = core.observe()
    for t in range(cfg.max_cycles):
        act = shield.act_batch(obs)
        if t == 0:
            fam, mg = shield.last["family"][0], shield.last["margin"][0]
            assert shield.last["emergency"].all() and len(set(fam.tolist())) == 1 and np.ptp(mg) < 1e-3
            assert mg[0] >= 0.0  # an acceptable plan: every pair at least d_acc apart
        obs = core.step(act).obs
    assert core.min_sep[0] >= cfg.collision_distance


def _episode(cfg, seed, **options):
    """One full shielded u* episode from ``seed``: (min separation, the families of step 0
    (N,), its plan scores minus d_acc (N,))."""
    core = UAVPursuitCore(cfg, num_envs=1, seed=[seed])
    shield = SafetyShield(CollisionAvoidanceTracker(cfg, alpha=0.0), cfg, **options)
    obs = core.observe()
    first = None
    for _ in range(cfg.max_cycles):
        act = shield.act_batch(obs)
        if first is None:
            first = shield.last["family"][0].copy(), shield.last["margin"][0].copy()
        obs = core.step(act).obs
    return float(core.min_sep[0]), first[0], first[1]


@pytest.mark.parametrize("seed", [1101537, 900585])
def test_a_start_only_command_sequences_escape(seed):
    # a validation and a design start that no held manoeuvre escapes (the certificate clears
    # them with its escape search): without the shield's sequence search they collide, with it they do not
    cfg = UAVPursuitConfig(n_uavs=5)
    sep_off, fam_off, _ = _episode(cfg, seed, escape_rounds=0)
    assert sep_off < cfg.collision_distance and (fam_off == MAXIMIN).all()
    sep, fam, mg = _episode(cfg, seed)
    assert (fam == ESCAPE).all() and np.ptp(mg) < 1e-3  # every member found the same sequence
    assert sep >= cfg.collision_distance


def test_the_escape_noise_is_one_fixed_standard_normal_sequence():
    draws = np.array([escape_noise(i, ESCAPE_SEED) for i in range(20000)])
    assert np.array_equal(draws, [escape_noise(i, ESCAPE_SEED) for i in range(20000)])
    assert abs(draws.mean()) < 0.03 and abs(draws.std() - 1.0) < 0.03
    assert not np.array_equal(draws[:100], [escape_noise(i, ESCAPE_SEED + 1) for i in range(100)])


def test_the_escape_search_only_gains():
    # from a held plan, the best sequence scores at least the plan (sample 0 is the plan itself)
    cfg = UAVPursuitConfig(n_uavs=3)
    lim = dyn.limits(cfg)
    rng = np.random.default_rng(3)
    P = np.zeros((3, 3))
    V = np.zeros((3, 3))
    P[:, :2] = rng.uniform(-60, 60, (3, 2))
    V[:, :2] = 25.0 * np.stack((np.cos(a := rng.uniform(0, 2 * np.pi, 3)), np.sin(a)), -1)
    cmds = library_commands()
    order = np.arange(3)
    ch_c, ch_k = np.array([0, 1, -1]), np.array([3, 2, 0])
    es = escape_scratch(3, 64, 4, 6)
    plan = np.zeros((4, 3, 2))
    for a in range(2):
        plan[: ch_k[a], a] = cmds[ch_c[a]]
    held = sequence_score(3, P, V, order, plan, cfg.dt, lim, 200.0, es[5], es[6], -np.inf)
    best, rank0 = escape_search(3, P, V, cfg.dt, lim, 200.0, cmds, order, ch_c, ch_k, np.inf, 20.0, 1e-3, 6,
                                ESCAPE_SEED, es)
    assert rank0 == 0 and best >= held
    again = sequence_score(3, P, V, order, es[4], cfg.dt, lim, 200.0, es[5], es[6], -np.inf)
    assert again == pytest.approx(best)


@pytest.mark.parametrize("bad", [{"escape_rounds": -1}, {"escape_samples": 0}, {"escape_steps": 0},
                                 {"escape_gap": float("nan")}, {"escape_seed": -3}])
def test_escape_options_are_checked(bad):
    with pytest.raises(ConfigError):
        SafetyShield(zeros_policy, UAVPursuitConfig(n_uavs=3), **bad)


@pytest.mark.slow
def test_a_ring_of_ten_heading_to_its_centre():
    cfg = UAVPursuitConfig(n_uavs=10, k_neighbors=9, scenario="ring", evader="stationary", max_cycles=60)
    core = UAVPursuitCore(cfg, num_envs=3, seed=[0, 1, 2])
    shield = SafetyShield(CollisionAvoidanceTracker(cfg, alpha=0.0), cfg)
    obs = core.observe()
    for _ in range(cfg.max_cycles):
        obs = core.step(shield.act_batch(obs)).obs
    assert core.min_sep.min() >= cfg.collision_distance


# ----------------------------------------------------------------------------- geometry
@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), tau_a=st.sampled_from([0.0, 1.0]), tau_b=st.sampled_from([2.0, 200.0]))
def test_vo_half_space_excludes_the_obstacle(seed, tau_a, tau_b):
    rng = np.random.default_rng(seed)
    d = rng.uniform(5.0, 40.0)
    c = rng.uniform(-300, 300, 2)
    x = rng.uniform(-40, 40, 2)
    nx, ny, _, m = vo_constraint(c[0], c[1], 0.0, x[0], x[1], 0.0, tau_a, tau_b, d)
    n = np.array([nx, ny])
    assert abs(np.linalg.norm(n) - 1.0) < 1e-9 and m >= 0.0
    g0, _ = cpa(c[0], c[1], 0.0, x[0], x[1], 0.0, tau_a, tau_b)
    # every velocity on the far side of the half-space is outside the obstacle (radius min(d, g0))
    r = min(d, g0)
    v = x + rng.uniform(-60, 60, (4000, 2))
    keep = (v - x) @ n >= -m
    for vi in v[keep]:
        g, _ = cpa(c[0], c[1], 0.0, vi[0], vi[1], 0.0, tau_a, tau_b)
        assert g >= r - 1e-6
    if g0 > d:  # m is the distance to the obstacle: its closest point lies on the boundary
        q = x - m * n
        g, _ = cpa(c[0], c[1], 0.0, q[0], q[1], 0.0, tau_a, tau_b)
        assert g == pytest.approx(d, abs=1e-6)


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), n_planes=st.integers(0, 6))
def test_nearest_admissible_against_a_dense_grid(seed, n_planes):
    cfg = UAVPursuitConfig()
    lim = dyn.limits(cfg)
    rng = np.random.default_rng(seed)
    s = rng.uniform(cfg.v_min, cfg.v_max)
    G = rng.normal(size=(max(n_planes, 1), 2))
    b = rng.uniform(0.0, 3.0, max(n_planes, 1))  # zero is admissible
    u0 = rng.uniform([-3.0, -4.0], [12.0, 4.0])
    lon, lat = nearest_admissible(u0[0], u0[1], s, cfg.dt, lim, G, b, n_planes, np.zeros((n_planes + 4, 3)),
                                  np.zeros(3))
    assert np.all(G[:n_planes] @ np.array([lon, lat]) <= b[:n_planes] + 1e-9)
    assert dyn.is_feasible(np.array([lon, lat]), np.array([s, 0.0]), cfg.dt, cfg, tol=1e-9)
    la, lb = dyn.lateral_limits(s, cfg.dt, cfg)
    lats = np.linspace(la, lb, 301)
    lo, hi = dyn.longitudinal_limits(s, lats, cfg.dt, cfg)
    grid = np.stack(np.broadcast_arrays(lo[:, None] + (hi - lo)[:, None] * np.linspace(0, 1, 301), lats[:, None]),
                    -1).reshape(-1, 2)
    ok = np.all(grid @ G[:n_planes].T <= b[:n_planes], axis=1)
    best = np.min(np.linalg.norm(grid[ok] - u0, axis=1))
    assert math.hypot(lon - u0[0], lat - u0[1]) <= best + 1e-9
