"""The certificate search: the cheap stage, the proof, the exhaustive stage, for batches of
starts (:func:`certify_states`), one start (:func:`certify_avoidable`) or a suite's seeds
(:func:`certify_suite`); and its documented size bound (:func:`check_search_size`)."""

from __future__ import annotations

import hashlib
import math
import time
from collections.abc import Sequence

import numpy as np

from ...sim.config import UAVPursuitConfig, resolve_config
from ...sim.errors import InputError
from .csp import _CSP, _maximise
from .library import DEFAULT_LIBRARY, Certificate, ManoeuvreLibrary, actions_from_manoeuvres
from .prover import _prove, prove_by_cells
from .simulate import (
    _check_states,
    _initial_states,
    _pair_distances,
    _sim_config,
    _simulate,
    _simulate_sequences,
    closest_future_approach,
)

MAX_HORIZON = 200
"""The longest manoeuvre phase (steps) a search accepts (``horizon``, ``phase_steps``)."""

MAX_SEARCH_BYTES = 2 * 1024**3
"""The memory the exhaustive stage of one start may need: its pair tables,
``N (N - 1) / 2 * D ** 2`` float64 (bytes)."""

MAX_SEARCH_PAIR_STEPS = 10**9
"""The simulation work the search of one start may need in the worst case, in pair-steps
(one pair of UAVs stepped once): ``(C + repair_rounds N D) P T`` for the cheap stage and the
repair, plus ``P D ** 2 T`` for the exhaustive stage (``P`` pairs, ``D`` manoeuvres, ``T``
the longest phase, ``C`` the cheap stage's joint candidates). With the default library this
admits teams of up to about 55 UAVs (a worst case of roughly 10-20 minutes per start on one
core); :func:`search_size` gives the estimate, and a larger request is an
:class:`~uav_pursuit_env.sim.errors.InputError` before anything runs."""


def _structured(pos, vel, steps_m, cmd_m, lib: ManoeuvreLibrary, rng) -> np.ndarray:
    """Joint candidates ``(J, N)`` (manoeuvre indices) for one initial state."""
    N, D = pos.shape[0], len(steps_m)
    cands = [np.zeros((1, N), dtype=np.int64)]
    if lib.structured:
        cands.append(np.repeat(np.arange(1, D)[:, None], N, axis=1))
    index = {(float(c[0]), float(c[1]), int(k)): m for m, (c, k) in enumerate(zip(cmd_m, steps_m))}
    if N > 1 and lib.structured:
        h = vel / np.linalg.norm(vel, axis=-1, keepdims=True)
        others = (pos.sum(0, keepdims=True) - pos) / (N - 1)
        dist = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
        np.fill_diagonal(dist, np.inf)
        nearest = pos[np.argmin(dist, axis=1)]
        for ref in (others, nearest):
            rel = ref - pos
            side = np.sign(h[:, 0] * rel[:, 1] - h[:, 1] * rel[:, 0])  # +1: ref on the left
            side[side == 0] = 1.0
            for lat in (v for v in lib.lateral if v > 0):
                for lon in lib.longitudinal:
                    for k in sorted(set(steps_m[1:].tolist())):
                        row = [index.get((lon, float(-s * lat), k)) for s in side]
                        if all(r is not None for r in row):
                            cands.append(np.array([row], dtype=np.int64))
    if lib.random_samples:
        cands.append(rng.integers(0, D, (lib.random_samples, N)))
    return np.unique(np.concatenate(cands), axis=0)


def _rng_for(state_pos: np.ndarray, state_vel: np.ndarray) -> np.random.Generator:
    """A generator seeded by the state itself, so a verdict depends only on the state."""
    h = hashlib.sha256(np.ascontiguousarray(state_pos).tobytes() + np.ascontiguousarray(state_vel).tobytes())
    return np.random.default_rng(int.from_bytes(h.digest()[:8], "little"))


def search_size(n_uavs: int, library: ManoeuvreLibrary | None = None, horizon: int | None = None) -> dict[str, int]:
    """The worst-case size of the search of one start (see :data:`MAX_SEARCH_PAIR_STEPS`):
    ``{"manoeuvres" (D), "longest_phase" (T), "pairs" (P), "pair_steps", "table_bytes"}``."""
    lib = DEFAULT_LIBRARY if library is None else library
    D, T = lib.size(horizon), max(lib.steps(horizon))
    N = int(n_uavs)
    P = N * (N - 1) // 2
    C = (D if lib.structured else 0) + 2 * len(lib.lateral) * len(lib.longitudinal) * len(lib.steps(horizon))
    C += lib.random_samples + 1
    work = (C + lib.repair_rounds * N * D) * P * T + P * D * D * T
    return {"manoeuvres": D, "longest_phase": T, "pairs": P, "pair_steps": int(work), "table_bytes": 8 * P * D * D}


def check_search_size(n_uavs: int, library: ManoeuvreLibrary | None = None, horizon: int | None = None) -> None:
    """Raise :class:`InputError` if one start's search could exceed :data:`MAX_HORIZON`,
    :data:`MAX_SEARCH_PAIR_STEPS` or :data:`MAX_SEARCH_BYTES`."""
    lib = DEFAULT_LIBRARY if library is None else library
    T = max(lib.steps(horizon))
    if T > MAX_HORIZON:
        raise InputError(f"the certificate's longest manoeuvre phase would be {T} steps; at most {MAX_HORIZON} "
                         "(horizon, phase_steps)")
    size = search_size(n_uavs, lib, horizon)
    if size["pair_steps"] > MAX_SEARCH_PAIR_STEPS or size["table_bytes"] > MAX_SEARCH_BYTES:
        raise InputError(
            f"the certificate search of one start with {n_uavs} UAVs, {size['manoeuvres']} manoeuvres each and "
            f"phases up to {T} steps could take {size['pair_steps']:.2e} pair-steps and "
            f"{size['table_bytes'] / 2**30:.2f} GiB of tables; the limits are {MAX_SEARCH_PAIR_STEPS:.0e} pair-steps "
            f"and {MAX_SEARCH_BYTES / 2**30:.0f} GiB (fewer UAVs, a smaller library or a shorter horizon)")


def certify_states(
    config: UAVPursuitConfig | dict | None,
    states: dict,
    library: ManoeuvreLibrary | None = None,
    horizon: int | None = None,
    margin: float = 1e-6,
    seeds: Sequence[int | None] | None = None,
    prove: bool = True,
) -> list[Certificate]:
    """Certificates for a batch of initial states ``(E, …)`` (the keys of
    ``UAVPursuitCore.reset(state=...)``), searched together on shared cores. With
    ``prove``, starts the cheap stage does not certify are first tried by
    :func:`prove_unavoidable` and skip the exhaustive stage when proven."""
    t_start = time.perf_counter()
    cfg = resolve_config(config)
    lib = DEFAULT_LIBRARY if library is None else library
    if not isinstance(lib, ManoeuvreLibrary):
        raise InputError(f"library must be a ManoeuvreLibrary, got {type(lib).__name__}")
    if horizon is not None and (isinstance(horizon, bool) or not isinstance(horizon, int | np.integer) or horizon < 1):
        raise InputError(f"horizon must be a positive int, got {horizon!r}")
    if isinstance(margin, bool) or not isinstance(margin, int | float) or not math.isfinite(margin) or margin < 0:
        raise InputError(f"margin must be a finite number >= 0, got {margin!r}")
    check_search_size(cfg.n_uavs, lib, horizon)
    st = _check_states(cfg, states)
    pos0, vel0 = st["uav_pos"], st["uav_vel"]
    E, N = pos0.shape[0], pos0.shape[1]
    seeds = list(seeds) if seeds is not None else [None] * E
    sim_cfg = _sim_config(cfg)
    cd = cfg.collision_distance
    thr = cd + float(margin)
    cmd_m, steps_m = lib.manoeuvres(horizon)
    D = len(steps_m)
    T = int(steps_m.max())
    libd = lib.to_dict()

    start_sep = _pair_distances(pos0).min(-1) if N > 1 else np.full(E, np.inf)
    best = np.full(E, -np.inf)
    best_assign = np.zeros((E, N), dtype=np.int64)
    tried = np.zeros(E, dtype=np.int64)
    pair_tried = np.zeros(E, dtype=np.int64)
    stage = [""] * E
    exhaustive = np.zeros(E, dtype=bool)
    bound = np.full(E, np.inf)
    proven = np.zeros(E, dtype=bool)
    upair: list[list[int] | None] = [None] * E
    within: list[float | None] = [None] * E
    escape: list[np.ndarray | None] = [None] * E  # the escape search's witnesses

    def finish() -> list[Certificate]:
        secs = (time.perf_counter() - t_start) / max(E, 1)
        out = []
        for e in range(E):
            ok = bool(best[e] >= thr)
            man = None
            acts = None
            if ok and escape[e] is not None:
                acts = escape[e]
            elif ok:
                a = best_assign[e]
                man = [[float(cmd_m[m, 0]), float(cmd_m[m, 1]), int(steps_m[m])] for m in a]
                acts = actions_from_manoeuvres(man).reshape(-1, N, 2)
            out.append(
                Certificate(
                    avoidable=ok, actions=acts, min_separation=float(best[e]), horizon=T,
                    candidates_tried=int(tried[e]), library=libd, pair_candidates=int(pair_tried[e]),
                    joint_space=int(D) ** N, exhaustive=bool(ok or exhaustive[e]),
                    starts_in_collision=bool(start_sep[e] < cd), start_separation=float(start_sep[e]),
                    separation_bound=float(bound[e]), proven_unavoidable=bool(proven[e]),
                    unavoidable_pair=upair[e], collision_within=within[e],
                    stage=stage[e], manoeuvres=man, seed=seeds[e],
                    state={k: v[e].copy() for k, v in st.items()}, collision_distance=cd,
                    margin=float(margin), seconds=secs,
                )
            )
        return out

    if N == 1:
        best[:] = np.inf
        stage = ["single"] * E
        return finish()

    hit = start_sep < cd
    best[hit] = start_sep[hit]
    bound[hit] = start_sep[hit]
    exhaustive[hit] = True
    iu, ju = np.triu_indices(N, 1)
    for e in np.where(hit)[0]:
        stage[e] = "start_collision"
        k = int(np.argmin(_pair_distances(pos0[e])))
        proven[e], upair[e], within[e] = True, [int(iu[k]), int(ju[k])], 0.0
    todo = np.where(~hit)[0]

    # --- stage 1: structured and sampled joint candidates, a chunk of starts per core -----
    def cheap(todo: np.ndarray) -> None:
        cand = [_structured(pos0[e], vel0[e], steps_m, cmd_m, lib, _rng_for(pos0[e], vel0[e])) for e in todo]
        owner = np.concatenate([np.full(len(c), e) for e, c in zip(todo, cand)])
        assign = np.concatenate(cand)
        vals = _simulate(sim_cfg, pos0[owner], vel0[owner], cmd_m[assign], steps_m[assign])
        for e, c in zip(todo, cand):
            tried[e] += len(c)
        order = np.lexsort((-vals, owner))
        first = order[np.r_[True, owner[order][1:] != owner[order][:-1]]]
        best[owner[first]] = vals[first]
        best_assign[owner[first]] = assign[first]
        for e in owner[first]:
            stage[e] = "cheap"
        # coordinate descent: each UAV in turn tries every manoeuvre, the others fixed
        for _ in range(lib.repair_rounds):
            for n in range(N):
                todo = todo[best[todo] < thr + lib.repair_margin]
                if not len(todo):
                    break
                cand = np.repeat(best_assign[todo], D, axis=0)
                cand[:, n] = np.tile(np.arange(D), len(todo))
                own = np.repeat(todo, D)
                vals = _simulate(sim_cfg, pos0[own], vel0[own], cmd_m[cand], steps_m[cand]).reshape(len(todo), D)
                tried[todo] += D
                pick = np.argmax(vals, axis=1)
                better = vals[np.arange(len(todo)), pick] > best[todo]
                up = todo[better]
                best[up] = vals[better, pick[better]]
                best_assign[up, n] = pick[better]

    if len(todo):
        per = max(1, (1 << 21) // (N * (D + 2 * len(cmd_m) * len(lib.steps(horizon)) + lib.random_samples)))
        for c0 in range(0, len(todo), per):
            cheap(todo[c0 : c0 + per])
        todo = np.where(~hit & (best < thr))[0]

    # --- a proof that every controller collides settles the rest without a search --------
    if prove and len(todo):
        ok, pr_pair, pr_within = _prove(cfg, pos0[todo], vel0[todo])
        for e, o, pp, w in zip(todo, ok, pr_pair, pr_within):
            if o:
                stage[e] = "proven_unavoidable"
                proven[e], upair[e], within[e] = True, [int(pp[0]), int(pp[1])], float(w)
                exhaustive[e] = True
                bound[e] = min(bound[e], cd)
        todo = todo[~ok]

    # --- stage 2: exhaustive over the library via pair tables + constraint solving -------
    pair_cfg = sim_cfg.replace(n_uavs=2)
    pairs = np.stack(np.triu_indices(N, 1), axis=1)  # (P, 2), the order of closest_future_approach
    P = len(pairs)
    m2 = np.stack(np.divmod(np.arange(D * D), D), axis=1)  # (D*D, 2): manoeuvre of i, of j
    for e in todo:
        stage[e] = "exhaustive"
        # Pair tables, most dangerous pair (straight-line closest approach) first. A pair
        # not yet simulated constrains nothing (+inf), so arc consistency on the partial
        # tables already proves "no joint manoeuvre escapes" when one pair cannot be saved.
        tables = np.full((P, D, D), np.inf)
        csp = _CSP(tables, N, lib.max_nodes)
        refused = False
        for p in np.argsort(closest_future_approach(pos0[e], vel0[e]), kind="stable"):
            # one 2-UAV env per (manoeuvre of the pair's first UAV, manoeuvre of its second)
            pv = pos0[e][pairs[p]][None].repeat(D * D, axis=0)
            vv = vel0[e][pairs[p]][None].repeat(D * D, axis=0)
            tables[p] = _simulate(pair_cfg, pv, vv, cmd_m[m2], steps_m[m2]).reshape(D, D)
            pair_tried[e] += D * D
            if not csp.consistent(thr):
                refused = True
                break
        bound[e] = tables.max(axis=(1, 2)).min()
        if refused:
            exhaustive[e] = True
            continue
        sol, decided = csp.solve(thr)
        if sol is not None:
            _, sol, _ = _maximise(csp, csp.value(sol), sol, bound[e], lib.optimise_steps, inclusive=True)
            # the proof: re-simulate the joint manoeuvre on the N-UAV core
            vj = _simulate(sim_cfg, pos0[e : e + 1], vel0[e : e + 1], cmd_m[sol][None], steps_m[sol][None])
            tried[e] += 1
            if vj[0] >= thr:
                best[e], best_assign[e] = vj[0], sol
                exhaustive[e] = True
                continue
            decided = False  # pair tables and joint simulation disagree: do not certify
        exhaustive[e] = decided
        if lib.optimise_steps:  # the library's best below the threshold (a lower bound)
            v, a, _ = _maximise(csp, best[e], best_assign[e], thr, lib.optimise_steps, inclusive=False)
            if v > best[e]:
                best[e], best_assign[e] = v, a
    # --- the refined proof for what is still undecided (first-step feasible sets in cells) --
    if prove:
        for e in range(E):
            if best[e] >= thr or proven[e]:
                continue
            got = prove_by_cells(cfg, pos0[e], vel0[e])
            if got is not None:
                stage[e] = "proven_unavoidable"
                proven[e], upair[e], within[e] = True, got[0], float(got[1])
                exhaustive[e] = True
                bound[e] = min(bound[e], cd)
    # --- an escape search beyond the library for what is left (sequences of commands) ------
    T_esc = min(lib.escape_steps, T) if T else 0
    for e in range(E):
        if best[e] >= thr or proven[e] or not lib.escape_rounds or not T_esc:
            continue
        acts, runs = _escape(sim_cfg, pos0[e], vel0[e], cmd_m[best_assign[e]], steps_m[best_assign[e]], T_esc, thr,
                             cd, lib, _rng_for(pos0[e], vel0[e]))
        tried[e] += runs * lib.escape_rounds * lib.escape_samples
        if acts is not None:  # the proof: the sequence re-simulated on its own
            v = _simulate_sequences(sim_cfg, pos0[e : e + 1], vel0[e : e + 1], acts[None])[0]
            if v >= thr:
                best[e], escape[e], stage[e] = v, acts, "escape"
    return finish()


ESCAPE_RETRY_GAP = 1.0
"""A search that ends less than this short of the collision distance runs again, m."""
ESCAPE_REFINE_SD = 0.15
"""The initial spread of a search refining around the best sequence so far."""


def _escape(sim_cfg, pos, vel, cmd, steps, T: int, thr: float, cd: float, lib: ManoeuvreLibrary,
            rng) -> tuple[np.ndarray | None, int]:
    """The escape search beyond the library for one start (``pos``, ``vel`` (N, 2)): cross-entropy
    searches over joint sequences of ``T`` commands per UAV (then straight flight), first from
    the library's best joint manoeuvre (``cmd`` (N, 2), ``steps`` (N,)), then from straight
    flight, then, if the best ends less than :data:`ESCAPE_RETRY_GAP` short of the collision
    distance ``cd``, once more around the best sequence (spread :data:`ESCAPE_REFINE_SD`).
    Returns the first sequence whose forever-minimum separation reaches ``thr`` ((T, N, 2)) or
    None, and the number of searches run."""
    held = np.where((np.arange(T)[:, None] < steps[None, :])[..., None], cmd[None], 0.0)  # (T, N, 2)
    best_val, best_seq = -np.inf, held
    runs = 0
    for mu, sd in ((held, 0.5), (np.zeros_like(held), 0.5), (None, ESCAPE_REFINE_SD)):
        if mu is None:  # the refining search: only after a near miss
            if not cd - ESCAPE_RETRY_GAP <= best_val < thr:
                break
            mu = best_seq
        runs += 1
        acts, val, seq = _cross_entropy(sim_cfg, pos, vel, mu, sd, thr, lib, rng)
        if acts is not None:
            return acts, runs
        if val > best_val:
            best_val, best_seq = val, seq
    return None, runs


def _cross_entropy(sim_cfg, pos, vel, mu, sd0: float, thr: float, lib: ManoeuvreLibrary, rng):
    """One cross-entropy search from the mean ``mu`` (T, N, 2) with spread ``sd0``:
    ``lib.escape_rounds`` rounds of ``lib.escape_samples`` sequences, an eighth of them at the
    box's corners, refitted to the best sixteenth. Returns ``(sequence reaching thr or None,
    best value, best sequence)``."""
    B = lib.escape_samples
    T, N = mu.shape[0], mu.shape[1]
    sd = np.full_like(mu, sd0)
    P, V = np.repeat(pos[None], B, axis=0), np.repeat(vel[None], B, axis=0)
    best_val, best_seq = -np.inf, mu
    for _ in range(lib.escape_rounds):
        a = np.clip(mu[None] + sd[None] * rng.standard_normal((B, T, N, 2)), -1.0, 1.0)
        a[: B // 8] = np.sign(a[: B // 8])
        a[0] = mu
        vals = _simulate_sequences(sim_cfg, P, V, a)
        k = int(np.argmax(vals))
        if vals[k] >= thr:
            return a[k].copy(), float(vals[k]), a[k].copy()
        if vals[k] > best_val:
            best_val, best_seq = float(vals[k]), a[k].copy()
        elite = a[np.argsort(-vals, kind="stable")[: max(1, B // 16)]]
        mu, sd = elite.mean(0), np.maximum(elite.std(0), 0.05)
    return None, best_val, best_seq


def certify_avoidable(
    config: UAVPursuitConfig | dict | None = None,
    state: dict | None = None,
    seed: int | None = None,
    horizon: int | None = None,
    library: ManoeuvreLibrary | None = None,
    margin: float = 1e-6,
    prove: bool = True,
) -> Certificate:
    """Whether the whole team had a collision-free way out of an initial state.

    The state is ``state`` (keys of ``reset(options={"state": ...})``: ``uav_pos`` (N, 2),
    ``uav_vel`` (N, 2), ``target_pos``, optional ``target_vel``), or the one a standalone env
    with this config gives after ``reset(seed=seed)`` (a fresh random one if both are None).
    ``horizon`` caps the phase lengths of the library (and adds ``horizon`` itself).

    ``avoidable=True`` comes with ``actions`` (T, N, 2): replaying them in
    ``parallel_env(config)`` from this state and then sending ``(0, 0)`` to every UAV for any
    number of steps gives no collision. **``avoidable=False`` means no manoeuvre in the
    library escaped, not that the collision was proven unavoidable** (module docstring).
    Starts with two UAVs already closer than ``collision_distance`` are never avoidable.
    """
    cfg = resolve_config(config)
    if state is not None and seed is not None:
        raise InputError("give either state or seed, not both")
    if state is None:
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int | np.integer)):
            raise InputError(f"seed must be an int or None, got {seed!r}")
        state = _initial_states(cfg, [seed])
    else:
        state = _check_states(cfg, state)
        if state["uav_pos"].shape[0] != 1:
            raise InputError("certify_avoidable takes one state; use certify_states for a batch")
    return certify_states(cfg, state, library, horizon, margin, seeds=[seed], prove=prove)[0]


def _check_seeds(seeds) -> list[int]:
    try:
        out = list(seeds)
    except TypeError:
        raise InputError(f"seeds must be a sequence of ints, got {seeds!r}") from None
    if not out:
        raise InputError("seeds must not be empty")
    for s in out:
        if isinstance(s, bool) or not isinstance(s, int | np.integer):
            raise InputError(f"seeds must be ints, got {s!r}")
    return [int(s) for s in out]


def certify_suite(
    config: UAVPursuitConfig | dict | None,
    seeds: Sequence[int],
    library: ManoeuvreLibrary | None = None,
    horizon: int | None = None,
    margin: float = 1e-6,
    prove: bool = True,
) -> list[Certificate]:
    """:func:`certify_avoidable` for every seed of a suite (episode ``k`` starts where
    ``reset(seed=seeds[k])`` does, as in :func:`uav_pursuit_env.evaluation.rollout.suite_initial_states`),
    all searched together on shared batched cores."""
    cfg = resolve_config(config)
    seeds = _check_seeds(seeds)
    return certify_states(cfg, _initial_states(cfg, seeds), library, horizon, margin, seeds=seeds, prove=prove)


