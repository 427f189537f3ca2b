"""The certificate's verdicts hold both ways, on fresh starts, and only within the episode.

"Avoidable" replays collision-free in the env; "proven unavoidable" collides for every
controller tried (a fine joint command grid for 2 UAVs, random and structured controllers for
more); a proof never claims a collision after the episode's end; the search has a size bound.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

import uav_pursuit_env as U
from uav_pursuit_env import UAVPursuitConfig, UAVPursuitCore
from uav_pursuit_env.evaluation.certificates import (
    MAX_HORIZON,
    ManoeuvreLibrary,
    cache_key,
    certify_avoidable,
    certify_states,
    certify_suite,
    prove_by_cells,
    prove_unavoidable,
    search_size,
)
from uav_pursuit_env.evaluation.certificates.prover import _first_step_cells, heading_change_bound
from uav_pursuit_env.evaluation.rollout import suite_initial_states
from uav_pursuit_env.sim import dynamics as dyn
from uav_pursuit_env.sim.errors import InputError

# validation seeds (uav_pursuit_env.evaluation.splits) whose starts the bound of version 2 left
# undecided: proven now by the speed band's forward limit and the crossing window
# (1100208, 1100295: a collision within the first step; 1102137: within the second), and by
# the first-step cells (1100261, 5 UAVs, pair (2, 4))
PROVEN_2UAV = [1100208, 1100295, 1102137]
PROVEN_BY_CELLS_5UAV = (1100261, (2, 4))
# validation seeds whose 5-UAV starts version 3 left undecided and version 4 proves by a group of
# three UAVs (one first-step cell per UAV, no choice leaves all three pairs unproven)
PROVEN_BY_GROUP_5UAV = {1600240: [2, 3, 4], 1600971: [0, 2, 3]}


def _grid_collides(cfg: UAVPursuitConfig, state: dict, steps: int, levels: int) -> float:
    """The largest minimum separation any joint sequence of commands from a ``levels x levels``
    grid per UAV and step reaches within ``steps`` steps (2 UAVs)."""
    lv = np.linspace(-1.0, 1.0, levels)
    cmds = np.array(list(itertools.product(lv, lv)))
    seq = np.array(list(itertools.product(range(len(cmds)), repeat=steps)))  # (S, steps)
    joint = np.array(list(itertools.product(range(len(seq)), repeat=2)))
    n = len(joint)
    core = UAVPursuitCore(cfg.replace(evader="stationary"), num_envs=n)
    core.reset(state={k: np.repeat(np.asarray(v)[None], n, axis=0) for k, v in state.items()})
    for k in range(steps):
        core.step(np.stack([cmds[seq[joint[:, 0], k]], cmds[seq[joint[:, 1], k]]], axis=1))
    return float(core.metrics()["min_separation"].max())


def _random_controllers_collide(cfg: UAVPursuitConfig, state: dict, seconds: float, n: int = 3000) -> float:
    """The largest minimum separation of ``n`` random and structured controllers (uniform
    commands, box corners held, and hard turns either way at each speed) until ``seconds``."""
    rng = np.random.default_rng(0)
    N = cfg.n_uavs
    core = UAVPursuitCore(cfg.replace(evader="stationary"), num_envs=n)
    core.reset(state={k: np.repeat(np.asarray(v)[None], n, axis=0) for k, v in state.items()})
    held = rng.choice([-1.0, 0.0, 1.0], (n, N, 2))
    kind = rng.integers(0, 3, n)[:, None, None]
    for _ in range(max(1, math.ceil(seconds / cfg.dt - 1e-9))):
        fresh = rng.uniform(-1.0, 1.0, (n, N, 2)) * rng.choice([1.0, 3.0], (n, N, 1))
        core.step(np.where(kind == 0, fresh, np.where(kind == 1, held, np.sign(held + 0.1))))
    return float(core.metrics()["min_separation"].max())


def test_avoidable_verdicts_replay_and_proven_ones_collide_on_fresh_starts():
    """Fresh validation starts of 2 and 5 UAVs: every certified start replays its actions
    (then zeros) in the PettingZoo env without a collision; every proven start collides for
    3000 random and structured controllers within the proven time."""
    n_proven = 0
    for n, seeds in ((2, range(1_200_000, 1_200_060)), (5, range(1_200_100, 1_200_140))):
        cfg = UAVPursuitConfig(n_uavs=n)
        for c in certify_suite(cfg, list(seeds)):
            if c.avoidable:
                T = len(c.actions)
                env = U.parallel_env(cfg.replace(max_cycles=T + 100))
                env.reset(seed=c.seed)
                for t in range(T + 100):
                    a = c.actions[t] if t < T else np.zeros((n, 2))
                    _, _, _, _, infos = env.step({f"uav_{i}": a[i] for i in range(n)})
                assert infos["uav_0"]["collisions"] == 0, c.seed
            elif c.proven_unavoidable and not c.starts_in_collision:
                n_proven += 1
                assert c.collision_within <= cfg.max_cycles * cfg.dt
                assert _random_controllers_collide(cfg, c.state, c.collision_within) < cfg.collision_distance, c.seed
    assert n_proven >= 3


def test_newly_proven_2uav_starts_collide_for_a_fine_joint_command_grid():
    """Starts the old bound left undecided, proven to collide within the first step: every
    joint command of a 13 x 13 grid per UAV (28 561) collides, and the library found no
    escape either (a start proven in the second step: the slow test below)."""
    cfg = UAVPursuitConfig(n_uavs=2)
    st = suite_initial_states(cfg, PROVEN_2UAV)
    for k, seed in enumerate(PROVEN_2UAV[:2]):
        state = {key: v[k] for key, v in st.items()}
        got = prove_unavoidable(cfg, state=state)
        assert got["proven"], seed
        assert math.ceil(got["within"] / cfg.dt - 1e-9) == 1
        assert _grid_collides(cfg, state, 1, 13) < cfg.collision_distance, seed
        assert not certify_avoidable(cfg, state=state, prove=False).avoidable


def test_a_cell_proof_holds_for_every_command_of_the_pair():
    """A 5-UAV start proven only by the first-step cells: its pair collides for a fine grid
    of joint commands (whatever the other three do)."""
    seed, (i, j) = PROVEN_BY_CELLS_5UAV
    cfg = UAVPursuitConfig(n_uavs=5)
    st = suite_initial_states(cfg, [seed])
    got = prove_by_cells(cfg, st["uav_pos"][0], st["uav_vel"][0])
    assert got is not None and got[0] == [i, j]
    assert not prove_unavoidable(cfg, seed=seed, refine=False)["proven"]
    pair = {"uav_pos": st["uav_pos"][0, [i, j]], "uav_vel": st["uav_vel"][0, [i, j]], "target_pos": np.zeros(2)}
    assert math.ceil(got[1] / cfg.dt - 1e-9) == 1
    assert _grid_collides(UAVPursuitConfig(n_uavs=2), pair, 1, 13) < cfg.collision_distance


def test_a_group_proof_holds_where_no_pair_alone_is_proven():
    """Two 5-UAV starts proven only for a group of three: no pair of the three is proven by
    its own cells, yet every controller of the three tried collides within the proven time
    (a 7 x 7 joint grid of first commands for the start proven within the first step, and
    3000 random and structured controllers for both)."""
    from uav_pursuit_env.evaluation.certificates.prover import _prove_pair_by_cells, prover_steps

    cfg = UAVPursuitConfig(n_uavs=5)
    st = suite_initial_states(cfg, list(PROVEN_BY_GROUP_5UAV))
    for k, (seed, uavs) in enumerate(PROVEN_BY_GROUP_5UAV.items()):
        pos, vel = st["uav_pos"][k], st["uav_vel"][k]
        got = prove_by_cells(cfg, pos, vel)
        assert got is not None and got[0] == uavs, seed
        for i, j in itertools.combinations(uavs, 2):
            assert not math.isfinite(_prove_pair_by_cells(cfg, pos, vel, i, j, prover_steps(cfg))), (seed, i, j)
        c = certify_states(cfg, {key: v[k : k + 1] for key, v in st.items()})[0]
        assert c.proven_unavoidable and c.unavoidable_pair == uavs and c.collision_within == got[1]
        three = UAVPursuitConfig(n_uavs=3)
        sub = {"uav_pos": pos[uavs], "uav_vel": vel[uavs], "target_pos": np.zeros(2)}
        assert _random_controllers_collide(three, sub, got[1]) < cfg.collision_distance, seed
        if got[1] <= cfg.dt:  # proven within the first step: every joint first command of a grid
            lv = np.linspace(-1.0, 1.0, 7)
            cmds = np.array(list(itertools.product(lv, lv)))  # (49, 2)
            joint = np.array(list(itertools.product(range(len(cmds)), repeat=3)))
            core = UAVPursuitCore(three.replace(evader="stationary"), num_envs=len(joint))
            core.reset(state={key: np.repeat(np.asarray(v)[None], len(joint), axis=0) for key, v in sub.items()})
            core.step(cmds[joint])
            assert float(core.metrics()["min_separation"].max()) < cfg.collision_distance, seed


def test_the_escape_search_finds_what_the_library_lacks_and_its_witness_replays():
    """A head-on pair with a library that can only speed up straight: the library fails, the
    escape search over command sequences finds a way out, and its witness (stored as actions)
    survives the certificate's dict form and replays without a collision in the PettingZoo env."""
    from uav_pursuit_env.evaluation.certificates import Certificate

    cfg = UAVPursuitConfig(n_uavs=2)
    state = {"uav_pos": np.array([[0.0, 0.0], [900.0, 0.0]]), "uav_vel": np.array([[25.0, 0.0], [-25.0, 0.0]]),
             "target_pos": np.array([450.0, 300.0])}
    straight = ManoeuvreLibrary(lateral=(0.0,), longitudinal=(0.0, 1.0), random_samples=0, repair_rounds=0)
    assert not certify_avoidable(cfg, state=state, library=ManoeuvreLibrary(
        lateral=(0.0,), longitudinal=(0.0, 1.0), random_samples=0, repair_rounds=0, escape_rounds=0),
        prove=False).avoidable
    c = certify_avoidable(cfg, state=state, library=straight, prove=False)
    assert c.avoidable and c.stage == "escape" and c.manoeuvres is None
    back = Certificate.from_dict(c.to_dict(with_state=True))
    np.testing.assert_array_equal(back.actions, c.actions)
    T = len(c.actions)
    env = U.parallel_env(cfg.replace(max_cycles=T + 100, evader="stationary"))
    env.reset(seed=0, options={"state": state})
    for t in range(T + 100):
        a = back.actions[t] if t < T else np.zeros((2, 2))
        _, _, _, _, infos = env.step({f"uav_{i}": a[i] for i in range(2)})
    assert infos["uav_0"]["collisions"] == 0
    assert infos["uav_0"]["min_separation"] >= cfg.collision_distance


def test_the_escape_search_also_starts_from_straight_flight():
    """A 5-UAV validation start that version 4 left undecided (its search from the library's
    best manoeuvre found nothing): the search from straight flight escapes, and the witness
    replays without a collision on the core."""
    cfg = UAVPursuitConfig(n_uavs=5)
    c = certify_avoidable(cfg, seed=1628446)
    assert c.avoidable and c.stage == "escape" and c.min_separation >= cfg.collision_distance
    T = len(c.actions)
    core = UAVPursuitCore(cfg.replace(evader="stationary"), num_envs=1)
    core.reset(state={k: np.asarray(v)[None] for k, v in c.state.items()})
    for t in range(T + 150):
        core.step((c.actions[t] if t < T else np.zeros((5, 2)))[None])
    assert core.min_sep[0] >= cfg.collision_distance


def test_first_step_cells_cover_every_feasible_first_step_and_what_follows():
    """Random UAVs with random (and extreme) commands: the first applied body command lies
    in a cell, and the heading and speed at the start of every later step lie in that
    cell's intervals."""
    cfg = UAVPursuitConfig(n_uavs=1, evader="stationary")
    E, K = 3000, 5
    core = UAVPursuitCore(cfg, num_envs=E, seed=5)
    rng = np.random.default_rng(6)
    phi0 = np.arctan2(core.vel[:, 0, 1], core.vel[:, 0, 0])
    s0 = np.linalg.norm(core.vel[:, 0], axis=-1)
    cells = [_first_step_cells(cfg, float(p), float(s), 4, K) for p, s in zip(phi0, s0)]
    which = np.full(E, -1)
    for k in range(K):
        act = rng.uniform(-1.0, 1.0, (E, 1, 2)) * rng.choice([1.0, 4.0], (E, 1, 1))
        v_before = core.vel[:, 0].copy()
        core.step(act)
        if k == 0:  # the applied body command of step 0 (exact: heading and speed known)
            ub = dyn.to_body(core.accel[:, 0], v_before)
            for e in range(E):
                box = cells[e][0]
                inside = ((box[0] - 1e-9 <= ub[e, 0]) & (ub[e, 0] <= box[1] + 1e-9)
                          & (box[2] - 1e-9 <= ub[e, 1]) & (ub[e, 1] <= box[3] + 1e-9))
                assert inside.any(), e
                which[e] = int(np.argmax(inside))
        if k + 1 < K:
            v = core.vel[:, 0]
            phi, s = np.arctan2(v[:, 1], v[:, 0]), np.linalg.norm(v, axis=-1)
            for e in range(E):
                _, phi_c, half, smin, smax, _ = cells[e]
                c = which[e]
                dphi = abs((phi[e] - phi_c[c, k + 1] + np.pi) % (2 * np.pi) - np.pi)
                assert dphi <= half[c, k + 1] + 1e-9
                assert smin[c, k + 1] - 1e-9 <= s[e] <= smax[c, k + 1] + 1e-9
    assert heading_change_bound(cfg) > 0


def test_a_proof_never_reaches_past_the_episode():
    """A start whose proof needs the second step: with max_cycles = 1 it is not proven
    (the episode ends first), the certificate of that episode says so, and the cache key of
    max_cycles = 1 differs from the long episodes' (which share one)."""
    cfg = UAVPursuitConfig(n_uavs=2)
    seed = 1102137  # proven within 3.0 s: in the second step
    long = prove_unavoidable(cfg, seed=seed)
    assert long["proven"] and cfg.dt < long["within"] <= 2 * cfg.dt
    short = cfg.replace(max_cycles=1)
    assert not prove_unavoidable(short, seed=seed)["proven"]
    c = certify_avoidable(short, seed=seed)
    assert not c.proven_unavoidable and not c.avoidable
    assert certify_avoidable(cfg, seed=seed).proven_unavoidable
    assert cache_key(short)["hash"] != cache_key(cfg)["hash"]
    assert cache_key(cfg)["hash"] == cache_key(cfg.replace(max_cycles=500))["hash"]
    # a start already in collision is proven for every episode length
    st = {"uav_pos": np.array([[0.0, 0.0], [10.0, 0.0]]), "uav_vel": np.array([[25.0, 0.0], [0.0, 25.0]]),
          "target_pos": np.zeros(2)}
    assert certify_states(short, {k: np.asarray(v)[None] for k, v in st.items()})[0].proven_unavoidable


def test_the_search_has_a_size_bound():
    """An absurd horizon or team is refused at once with the estimate, before any memory is
    used; the default library's bound admits the team sizes of the evaluation."""
    cfg = UAVPursuitConfig(n_uavs=2)
    with pytest.raises(InputError, match=f"at most {MAX_HORIZON}"):
        certify_avoidable(cfg, seed=1, horizon=10**9)
    with pytest.raises(InputError, match="300 UAVs.*pair-steps"):
        certify_avoidable(UAVPursuitConfig(n_uavs=300, scenario="swarm"), seed=1)
    with pytest.raises(InputError, match="at most"):
        certify_suite(cfg, [1], library=ManoeuvreLibrary(phase_steps=(1, 500)))
    sizes = [search_size(n)["pair_steps"] for n in (2, 5, 10, 20, 40)]
    assert sizes == sorted(sizes) and search_size(10)["table_bytes"] < 2**30
    certify_avoidable(UAVPursuitConfig(n_uavs=10, scenario="swarm"), seed=1)  # admitted


@pytest.mark.slow
def test_newly_proven_starts_collide_for_a_two_step_grid():
    """Slow: 5 x 5 commands per UAV over two steps (390 625 joint sequences) for a start
    proven within the second step."""
    cfg = UAVPursuitConfig(n_uavs=2)
    st = suite_initial_states(cfg, [1102137])
    assert _grid_collides(cfg, {k: v[0] for k, v in st.items()}, 2, 5) < cfg.collision_distance
