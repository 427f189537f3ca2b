"""A proof of unavoidability: a sound over-approximation of every feasible command sequence
(not a library) showing that some pair must collide within a few steps, whatever it does."""

from __future__ import annotations

import math

import numpy as np

from ...sim.config import UAVPursuitConfig, resolve_config
from ...sim.errors import InputError
from .simulate import _check_states, _initial_states, _pair_distances

PROVER_STEPS = 6
"""Steps :func:`prove_unavoidable` looks ahead by default (capped at ``max_cycles``)."""

REFINE_PAIRS = 10
"""Pairs (most dangerous first) whose cell tables the refined proof :func:`prove_by_cells`
combines per start."""

REFINE_RANGE = 60.0
"""The refined proof tables only pairs that come at most this close (m) within its
look-ahead if both fly straight on."""

COARSE_RES, COARSE_DIRS = 10, 25
"""Time points per step and crossing directions of the refined proof's first, coarse tables."""

REFINE_CELLS = 4
"""Cells per axis of each UAV's first-step feasible set in the refined proof (16 per UAV,
256 cell pairs per pair of UAVs)."""

REFINE_SPLIT = 3
"""Sub-cells per axis when the refined proof looks more closely at one pair of cells."""

REFINE_RES = 200
"""Time points per step when the refined proof looks more closely at a pair of cells (50
elsewhere): near misses are decided by centimetres."""

REFINE_BUDGET = 24
"""Pairs of cells the refined proof looks at more closely, per start."""


def heading_change_bound(cfg: UAVPursuitConfig) -> float:
    """The largest heading change of one step under any feasible command (rad).

    In the body frame the new velocity is ``(s + u_lon dt, u_lat dt)``, so the turn is
    ``atan(|u_lat| dt / (s + u_lon dt)) <= atan(g(s))`` with ``g(s) = min(L, s^2/r_min) dt /
    (s + ux_min dt)`` (``L`` the larger lateral limit; ``s + ux_min dt > 0`` by the config's
    no-reversing rule). ``g`` is smooth between its kink ``s = sqrt(L r_min)`` and the
    stationary point ``s = -2 ux_min dt`` of ``s^2 / (s + c)``, so its maximum on
    ``[v_min, v_max]`` is at one of those points or an end (a hair is added for rounding)."""
    L = max(-cfg.uy_min, cfg.uy_max)
    c = cfg.ux_min * cfg.dt
    cands = [cfg.v_min, cfg.v_max, math.sqrt(L * cfg.r_min), -2.0 * c]
    g = max(min(L, s * s / cfg.r_min) * cfg.dt / (s + c) for s in (min(max(x, cfg.v_min), cfg.v_max) for x in cands))
    return math.atan(g) * (1.0 + 1e-9) + 1e-12


def acceleration_support(cfg: UAVPursuitConfig, phi0, s0, dirs, steps: int) -> np.ndarray:
    """Upper bounds on ``e . u`` over every feasible global acceleration ``u`` of a UAV
    during each of its next ``steps`` steps, for unit directions ``e``.

    ``phi0``, ``s0`` (…) are the UAV's heading and speed now, ``dirs`` (…, M, 2); returns
    (…, M, steps). During step ``k`` the heading is within ``k * heading_change_bound`` of
    ``phi0`` and the speed ``s`` at the step's start lies in ``[s_lo,k, s_hi,k]`` with
    ``s_hi,k = min(v_max, s0 + k dt |u|_max)`` and ``s_lo,k = max(v_min, s0 + k dt ux_min)``
    (a step changes the speed by at most ``|u| dt``, and the forward component alone keeps
    ``|v + dt u| >= s + dt ux_min > 0``). The feasible set of docs/paper-notes.md §1.4 at
    that speed, (N3)–(N4), then lies in the body box

        lon in [max(ux_min, (sqrt(max(v_min^2 - (dt L_k)^2, 0)) - s_hi,k) / dt),
                min(ux_max, (v_max - s_lo,k) / dt)]
        lat in [max(uy_min, -L_k), min(uy_max, L_k)],   L_k = s_hi,k^2 / r_min

    (the speed band's ``hi(lat) <= (v_max - s) / dt`` caps the forward acceleration: at 25 m/s
    and the paper's values it is 7.5, not ``ux_max = 10`` m/s²), rotated by such a heading (a
    superset of the feasible set). At step 0 the heading and speed are exact. The bound is
    exact for that superset: the largest of ``|b| cos(angle)`` over the box's corners ``b``
    and the heading interval."""
    umax = _umax(cfg)
    dt = cfg.dt
    k = np.arange(steps)
    half = np.broadcast_to(k * heading_change_bound(cfg), (*np.shape(s0), steps))  # (…, K)
    phi_c = np.broadcast_to(np.asarray(phi0, dtype=float)[..., None], half.shape)
    s0 = np.asarray(s0, dtype=float)[..., None]
    smax = np.minimum(cfg.v_max, s0 + dt * umax * k)  # (…, K)
    smin = np.maximum(cfg.v_min, s0 + dt * cfg.ux_min * k)
    return _support(cfg, phi_c, half, smin, smax, dirs)


def _umax(cfg: UAVPursuitConfig) -> float:
    return math.hypot(max(-cfg.ux_min, cfg.ux_max), max(-cfg.uy_min, cfg.uy_max))


def _support(cfg: UAVPursuitConfig, phi_c, half, smin, smax, dirs, box0=None) -> np.ndarray:
    """:func:`acceleration_support` from per-step heading intervals ``phi_c ± half`` and
    speed intervals ``[smin, smax]`` (…, K); ``box0`` (``(lon_lo, lon_hi, lat_lo, lat_hi)``,
    each (…)) narrows step 0's body box to a cell of it. Returns (…, M, K)."""
    dt = cfg.dt
    turn = smax * smax / cfg.r_min
    lo, hi = np.maximum(cfg.uy_min, -turn), np.minimum(cfg.uy_max, turn)
    lat = np.maximum(-lo, hi)
    lon_hi = np.minimum(cfg.ux_max, (cfg.v_max - smin) / dt)
    lon_lo = np.maximum(cfg.ux_min, (np.sqrt(np.maximum(cfg.v_min**2 - (dt * lat) ** 2, 0.0)) - smax) / dt)
    lon_hi = np.maximum(lon_hi, lon_lo)  # rounding only: the interval is never empty
    if box0 is not None:
        lon_lo, lon_hi, lo, hi = (np.array(x, dtype=float, copy=True) for x in (lon_lo, lon_hi, lo, hi))
        for arr, v, f in ((lon_lo, box0[0], np.maximum), (lon_hi, box0[1], np.minimum),
                          (lo, box0[2], np.maximum), (hi, box0[3], np.minimum)):
            arr[..., 0] = f(arr[..., 0], v)
    bx = np.stack((lon_lo, lon_lo, lon_hi, lon_hi), axis=-1)
    by = np.stack((lo, hi, lo, hi), axis=-1)  # (…, K, 4)
    rad, beta = np.hypot(bx, by), np.arctan2(by, bx)
    th = np.arctan2(dirs[..., 1], dirs[..., 0])  # (…, M)
    psi = phi_c[..., None, :, None] + beta[..., None, :, :] - th[..., None, None]
    psi = np.abs((psi + np.pi) % (2.0 * np.pi) - np.pi)  # (…, M, K, 4), in [0, pi]
    return (rad[..., None, :, :] * np.cos(np.maximum(psi - half[..., None, :, None], 0.0))).max(-1)


def prover_steps(cfg: UAVPursuitConfig, max_steps: int = PROVER_STEPS) -> int:
    """Steps the proof looks ahead: ``max_steps``, but never past the episode's end
    (``max_cycles``): a collision the proof finds is then always inside the episode."""
    return max(1, min(int(max_steps), int(cfg.max_cycles)))


def _prove(cfg: UAVPursuitConfig, pos: np.ndarray, vel: np.ndarray, steps: int = PROVER_STEPS, res: int = 50,
           n_dir: int = 49, spread: float = 0.8, n_disc: int = 64):
    """Batched :func:`prove_unavoidable` (looking ``prover_steps(cfg, steps)`` ahead, in
    chunks of starts that keep the arrays near 20 M numbers)."""
    steps = prover_steps(cfg, steps)
    E, N = pos.shape[0], pos.shape[1]
    per = max(1, N * (N - 1) // 2 * max(n_dir, n_disc) * steps * res)
    chunk = max(1, 20_000_000 // per)
    if E <= chunk:
        return _prove_chunk(cfg, pos, vel, steps, res, n_dir, spread, n_disc)
    parts = [_prove_chunk(cfg, pos[s : s + chunk], vel[s : s + chunk], steps, res, n_dir, spread, n_disc)
             for s in range(0, E, chunk)]
    return tuple(np.concatenate([p[k] for p in parts]) for k in range(3))


def _prove_chunk(cfg: UAVPursuitConfig, pos: np.ndarray, vel: np.ndarray, steps: int, res: int,
                 n_dir: int, spread: float, n_disc: int):
    """:func:`_prove` for one chunk: ``(proven (E,), pair (E, 2), within (E,))``.

    For each pair, ``d(t) = d0 + w0 t + D(t)`` with ``D(t) = int_0^t (t - tau) (u_j - u_i) dtau``
    (exact for piecewise-constant accelerations), so along any unit ``e``,
    ``e . d(t) <= U_e(t) = e . d0 + (e . w0) t + sum_k (h_j,k(e) + h_i,k(-e)) W_k(t)``, with
    ``h`` from :func:`acceleration_support` and ``W_k(t) = int over step k within [0, t] of
    (t - tau)`` (non-decreasing in ``t``). Two sound tests, on a time grid of ``res`` points
    per step over ``steps`` steps:

    * *crossing*: for ``e`` near the closing direction ``-w0`` with ``e . d0 >= 0``, if
      ``U_e(t_c) <= 0`` then ``e . d`` vanishes at some ``tau <= t_c``, where
      ``|d(tau)| = |n . d(tau)|`` (``n`` normal to ``e``) is at most
      ``max(U_n, U_-n)`` over ``[0, t_c]``; if that is below ``collision_distance``, every
      controller collides by ``t_c``;
    * *disc*: if at some ``t`` the bounds ``U_u(t)`` over ``n_disc`` evenly spread ``u``
      put the whole reachable set of ``d(t)`` inside the collision disc
      (``max_u U_u(t) / cos(pi / n_disc) < collision_distance``).
    A slack of 1e-6 m covers rounding (the speed clamp after each step only removes it)."""
    E, N = pos.shape[0], pos.shape[1]
    proven = np.zeros(E, dtype=bool)
    pair = np.full((E, 2), -1, dtype=np.int64)
    within = np.full(E, np.inf)
    if N < 2 or E == 0:
        return proven, pair, within
    i, j = np.triu_indices(N, 1)
    P = len(i)
    d0 = (pos[:, j] - pos[:, i]).reshape(-1, 2)  # (E P, 2)
    w0 = (vel[:, j] - vel[:, i]).reshape(-1, 2)
    phi = np.arctan2(vel[..., 1], vel[..., 0])
    sp = np.hypot(vel[..., 0], vel[..., 1])

    def support(idx):
        ph, s0 = phi[:, idx].reshape(-1), sp[:, idx].reshape(-1)
        return lambda u: acceleration_support(cfg, ph, s0, u, steps)

    t_pair = _pair_times(cfg, d0, w0, support(j), support(i), steps, res, n_dir, spread, n_disc).reshape(E, P)
    best = np.argmin(t_pair, axis=1)
    within = t_pair[np.arange(E), best]
    proven = np.isfinite(within)
    pair = np.where(proven[:, None], np.stack((i[best], j[best]), axis=1), -1)
    return proven, pair, within


def _pair_times(cfg: UAVPursuitConfig, d0: np.ndarray, w0: np.ndarray, supp_j, supp_i, steps: int, res: int,
                n_dir: int, spread: float, n_disc: int) -> np.ndarray:
    """The tests of :func:`_prove_chunk` for ``B`` pairs ``(i, j)`` with relative position and
    velocity ``d0``, ``w0`` (B, 2) and acceleration supports ``supp_x(dirs (B, M, 2)) -> (B, M,
    K)``: the time by which each pair is certain to collide (``inf`` if not proven)."""
    cd = cfg.collision_distance - 1e-6
    dt = cfg.dt
    t = np.arange(1, steps * res + 1) * (dt / res)  # (T,)
    a = np.arange(steps)[:, None] * dt
    b = np.clip(t[None], a, a + dt)
    W = np.where(t[None] > a, 0.5 * ((t[None] - a) ** 2 - (t[None] - b) ** 2), 0.0)  # (K, T)

    dW = np.concatenate((np.zeros((steps, 1)), W[:, :-1]), axis=1) - W  # W_k(t_(j-1)) - W_k(t_j) <= 0
    step = dt / res

    def bound(u, interval: bool = False):  # (B, M, 2) -> U_u(t_j), or its sup over [t_(j-1), t_j]: (B, M, T)
        h = supp_j(u) + supp_i(-u)  # (B, M, K)
        uw = (u * w0[:, None]).sum(-1)[..., None]
        out = (u * d0[:, None]).sum(-1)[..., None] + uw * t + h @ W
        if interval:
            # the linear part is largest at an end of the interval, and each h_k W_k(tau) is
            # monotone (W_k rises; h_k < 0 where a first-step cell excludes zero acceleration)
            out += np.maximum(0.0, -uw) * step + np.minimum(h, 0.0) @ dW
        return out

    # crossing test
    ang = np.arctan2(-w0[..., 1], -w0[..., 0])[..., None] + np.linspace(-spread, spread, n_dir)
    e = np.stack((np.cos(ang), np.sin(ang)), axis=-1)  # (B, M, 2)
    nrm = np.stack((-e[..., 1], e[..., 0]), axis=-1)
    Ue = bound(e)
    hit = ((e * d0[:, None]).sum(-1) >= 0.0)[..., None] & (Ue <= 0.0)
    first = np.where(hit.any(-1), hit.argmax(-1), -1)  # (B, M)
    tc = t[np.maximum(first, 0)]
    # Any zero tau of e.d lies where the lower bound -U_-e(tau) <= 0. On a grid interval
    # [t_(j-1), t_j], U_u(tau) is at most bound(u, interval=True)[j], so no zero lies in
    # intervals j < g, g the first j where that bound of U_-e is >= 0; and at a zero,
    # |d| = |n.d| <= max(U_n, U_-n), bounded on each interval the same way: the sup over
    # intervals g..first.
    low = bound(-e, interval=True) >= 0.0
    g = np.where(low.any(-1), low.argmax(-1), Ue.shape[-1])  # (B, M)
    side = np.maximum(bound(nrm, interval=True), bound(-nrm, interval=True))  # (B, M, T)
    jj = np.arange(Ue.shape[-1])
    inside = (jj >= g[..., None]) & (jj <= first[..., None])
    lat = np.where(inside, side, -np.inf).max(-1)
    lat = np.where((first >= 0) & inside.any(-1), lat, np.inf)
    ok_cross = lat < cd  # (B, M)
    # disc test
    ang2 = np.arange(n_disc) * (2.0 * np.pi / n_disc)
    u = np.broadcast_to(np.stack((np.cos(ang2), np.sin(ang2)), axis=-1), (d0.shape[0], n_disc, 2))
    rmax = bound(u).max(1) / math.cos(math.pi / n_disc)  # (B, T)
    ok_disc = rmax < cd
    t_cross = np.where(ok_cross, tc, np.inf).min(-1)  # (B,)
    t_disc = np.where(ok_disc, t, np.inf).min(-1)
    return np.minimum(t_cross, t_disc)


def _first_step_box(cfg: UAVPursuitConfig, s0: float) -> tuple[float, float, float, float]:
    """The bounding box ``(lon_lo, lon_hi, lat_lo, lat_hi)`` of a UAV's first-step feasible set
    at speed ``s0`` (docs/paper-notes.md §1.4: the lateral limits (N3) and the speed band's
    forward limit)."""
    dt = cfg.dt
    b = min(s0 * s0 / cfg.r_min, math.sqrt(max(cfg.v_max**2 - (s0 + dt * cfg.ux_min) ** 2, 0.0)) / dt)
    lat_lo, lat_hi = max(cfg.uy_min, -b), min(cfg.uy_max, b)
    lon_lo, lon_hi = cfg.ux_min, max(cfg.ux_min, min(cfg.ux_max, (cfg.v_max - s0) / dt))
    return lon_lo, lon_hi, lat_lo, lat_hi


def _first_step_cells(cfg: UAVPursuitConfig, phi0: float, s0: float, cells: int, steps: int, box=None):
    """Split ``box`` (default :func:`_first_step_box`, the bounding box of a UAV's first-step
    feasible set) into ``cells x cells`` body boxes, each shrunk to the bounding box of its
    part of the feasible set, and for each give the heading and speed intervals of every
    later step: ``(box0 (4, C), phi_c (C, K), half (C, K), smin (C, K), smax (C, K), empty
    (C,))``; ``empty`` marks the cells that hold no feasible command.

    The feasible longitudinal interval at a lateral value ``a`` is ``[lo(a), hi(a)]``
    (:func:`~uav_pursuit_env.sim.dynamics.longitudinal_limits_xy`: the box and the speed band
    ``v_min <= |v + dt u| <= v_max``), and both ends fall as ``|a|`` grows, so within a cell
    ``lon <= hi(min |a|)`` and ``lon >= lo(max |a|)``. After a first step in a cell the
    heading change is ``atan2(dt lat, s0 + dt lon)`` and the speed ``|(s0 + dt lon, dt lat)|``,
    both extreme at the cell's corners (or at ``lat = 0`` for the slowest); each later step
    adds at most :func:`heading_change_bound` and ``dt |u|_max``."""
    dt = cfg.dt
    full = _first_step_box(cfg, s0)
    lat_f = full[2:]
    box = full if box is None else box
    el = np.linspace(box[0], box[1], cells + 1)
    ea = np.linspace(box[2], box[3], cells + 1)
    L0, L1 = np.meshgrid(el[:-1], ea[:-1], indexing="ij")
    H0, H1 = np.meshgrid(el[1:], ea[1:], indexing="ij")
    l0, a0, l1, a1 = L0.ravel(), L1.ravel(), H0.ravel(), H1.ravel()  # (C,)
    a0, a1 = np.maximum(a0, lat_f[0]), np.minimum(a1, lat_f[1])
    absmin = np.where((a0 <= 0.0) & (a1 >= 0.0), 0.0, np.minimum(np.abs(a0), np.abs(a1)))
    absmax = np.maximum(np.abs(a0), np.abs(a1))
    slack = 1e-9 * (1.0 + cfg.ux_max)  # rounding of the env's own limits

    def lon_limit(v, a):
        return (np.sqrt(np.maximum(v * v - (dt * a) ** 2, 0.0)) - s0) / dt

    l1 = np.minimum(l1, np.minimum(cfg.ux_max, lon_limit(cfg.v_max, absmin)) + slack)
    l0 = np.maximum(l0, np.maximum(cfg.ux_min, lon_limit(cfg.v_min, absmax)) - slack)
    empty = (l0 > l1) | (a0 > a1)
    l1, a1 = np.maximum(l1, l0), np.maximum(a1, a0)
    corners_lon = np.stack((l0, l0, l1, l1))
    corners_lat = np.stack((a0, a1, a0, a1))
    turn = np.arctan2(dt * corners_lat, s0 + dt * corners_lon)  # (4, C)
    tmin, tmax = turn.min(0), turn.max(0)
    absmin = np.where((a0 <= 0.0) & (a1 >= 0.0), 0.0, np.minimum(np.abs(a0), np.abs(a1)))
    absmax = np.maximum(np.abs(a0), np.abs(a1))
    s1min = np.clip(np.hypot(s0 + dt * l0, dt * absmin), cfg.v_min, cfg.v_max)
    s1max = np.clip(np.hypot(s0 + dt * l1, dt * absmax), cfg.v_min, cfg.v_max)
    k = np.arange(steps)
    dphi = heading_change_bound(cfg)
    later = np.maximum(k - 1, 0)
    phi_c = np.where(k == 0, phi0, phi0 + 0.5 * (tmin + tmax)[:, None])
    half = np.where(k == 0, 0.0, 0.5 * (tmax - tmin)[:, None] + later * dphi)
    smin = np.where(k == 0, s0, np.maximum(cfg.v_min, s1min[:, None] + later * dt * cfg.ux_min))
    smax = np.where(k == 0, s0, np.minimum(cfg.v_max, s1max[:, None] + later * dt * _umax(cfg)))
    return np.stack((l0, l1, a0, a1)), phi_c, half, smin, smax, empty


def _prove_pair_by_cells(cfg: UAVPursuitConfig, pos: np.ndarray, vel: np.ndarray, i: int, j: int, steps: int,
                         cells: int = 4, res: int = 50, n_dir: int = 49, spread: float = 0.8,
                         n_disc: int = 64) -> float:
    """Prove that UAVs ``i`` and ``j`` of one start collide by splitting both first-step
    feasible sets into cells (:func:`_first_step_cells`) and proving every pair of cells;
    the time by which they collide whatever both do (``inf`` if some cell pair is not
    proven). Sound because the cells cover each UAV's whole first-step feasible set."""
    parts = [_uav_cells(cfg, vel, u, cells, steps) for u in (i, j)]
    return float(_cell_pair_times(cfg, pos, vel, i, j, parts[0], parts[1], steps, res, n_dir, spread, n_disc).max())


def _uav_cells(cfg: UAVPursuitConfig, vel: np.ndarray, u: int, cells: int, steps: int, box=None):
    """:func:`_first_step_cells` of UAV ``u`` of a start (``vel`` (N, 2))."""
    phi0 = float(np.arctan2(vel[u, 1], vel[u, 0]))
    s0 = float(np.hypot(vel[u, 0], vel[u, 1]))
    return _first_step_cells(cfg, phi0, s0, cells, steps, box=box)


def _cell_pair_times(cfg: UAVPursuitConfig, pos: np.ndarray, vel: np.ndarray, i: int, j: int, cells_i, cells_j,
                     steps: int, res: int = 50, n_dir: int = 49, spread: float = 0.8,
                     n_disc: int = 64, pairwise: bool = False) -> np.ndarray:
    """For UAVs ``i`` and ``j`` of one start and their first-step cells (:func:`_uav_cells`),
    the time by which the pair is certain to collide when ``i``'s first step lies in cell
    ``a`` and ``j``'s in cell ``b``, whatever both do afterwards: ``(C_i, C_j)`` (``inf``
    where not proven); with ``pairwise``, only for the pairs of the ``k``-th cell of each,
    ``(C,)``."""
    parts = (cells_i, cells_j)
    Ci, Cj = cells_i[1].shape[0], cells_j[1].shape[0]
    if pairwise:
        ci = cj = np.arange(Ci)
    else:
        ci, cj = (x.ravel() for x in np.meshgrid(np.arange(Ci), np.arange(Cj), indexing="ij"))
    B = len(ci)
    d0 = np.broadcast_to(pos[j] - pos[i], (B, 2))
    w0 = np.broadcast_to(vel[j] - vel[i], (B, 2))

    def support(part, idx):
        box0, phi_c, half, smin, smax = part[:5]
        args = (phi_c[idx], half[idx], smin[idx], smax[idx])
        return lambda u: _support(cfg, *args, u, box0=tuple(box0[:, idx]))

    t = _pair_times(cfg, d0, w0, support(parts[1], cj), support(parts[0], ci), steps, res, n_dir, spread, n_disc)
    return t if pairwise else t.reshape(Ci, Cj)


def prove_unavoidable(config: UAVPursuitConfig | dict | None = None, state: dict | None = None,
                      seed: int | None = None, max_steps: int = PROVER_STEPS, refine: bool = True) -> dict:
    """Try to prove that **every** controller collides from an initial state (the state,
    or the one ``reset(seed=seed)`` gives): some pair is so close and fast that, whatever
    both UAVs do within the acceleration box, turn-radius and speed limits, they come
    within ``collision_distance`` in the next ``max_steps`` steps, and never later than the
    episode's end: the look-ahead is ``min(max_steps, config.max_cycles)`` steps, so a proof
    holds for an episode of that config (tests in ``_prove``). With ``refine``, a start the
    bound does not prove is tried again with each UAV's first-step feasible set split into
    cells (:func:`prove_by_cells`, for its most dangerous pairs).

    Returns ``{"proven": bool, "pair": [i, j] or None, "within": seconds or None}``;
    ``proven=False`` decides nothing (the bound is conservative). Starts already in
    collision are proven with ``within=0``."""
    cfg = resolve_config(config)
    if state is not None and seed is not None:
        raise InputError("give either state or seed, not both")
    if isinstance(max_steps, bool) or not isinstance(max_steps, int | np.integer) or max_steps < 1:
        raise InputError(f"max_steps must be a positive int, got {max_steps!r}")
    st = _initial_states(cfg, [seed]) if state is None else _check_states(cfg, state)
    if st["uav_pos"].shape[0] != 1:
        raise InputError("prove_unavoidable takes one state")
    pos, vel = st["uav_pos"], st["uav_vel"]
    if cfg.n_uavs > 1:
        dist = _pair_distances(pos)[0]
        if dist.min() < cfg.collision_distance:
            i, j = np.triu_indices(cfg.n_uavs, 1)
            k = int(np.argmin(dist))
            return {"proven": True, "pair": [int(i[k]), int(j[k])], "within": 0.0}
    proven, pair, within = _prove(cfg, pos, vel, steps=int(max_steps))
    if proven[0]:
        return {"proven": True, "pair": [int(pair[0, 0]), int(pair[0, 1])], "within": float(within[0])}
    if refine:
        got = prove_by_cells(cfg, pos[0], vel[0], steps=int(max_steps))
        if got is not None:
            return {"proven": True, "pair": got[0], "within": got[1]}
    return {"proven": False, "pair": None, "within": None}


def prove_by_cells(cfg: UAVPursuitConfig, pos: np.ndarray, vel: np.ndarray, steps: int = PROVER_STEPS,
                   pairs: int = REFINE_PAIRS, cells: int = REFINE_CELLS, split: int = REFINE_SPLIT,
                   budget: int = REFINE_BUDGET) -> tuple[list[int], float] | None:
    """The refined proof for one start (``pos``, ``vel`` (N, 2)), for pairs and for groups.

    Each UAV's first-step feasible set is split into ``cells x cells`` cells
    (:func:`_first_step_cells`); they cover every feasible first step. For up to ``pairs``
    pairs (smallest straight-line closest approach first, among the pairs that fly within
    :data:`REFINE_RANGE` of each other), a table says for which pairs of cells (one per UAV) the
    pair is proven to collide, whatever both do afterwards (:func:`_cell_pair_times`).
    Every controller's first step puts each UAV in some cell, so if **no choice of one cell
    per UAV** leaves every tabled pair unproven (a small constraint problem,
    :class:`~.csp._CSP`, solved exactly), every controller collides: a pair when one table is
    all proven, a group of three or more UAVs otherwise.

    The tables are first computed on a coarse time grid; a choice that survives points at
    the cell pairs to look at more closely, each in turn on the full grid, then (at most
    ``budget`` per start) split into ``split x split`` sub-cells per UAV on the fine grid of
    :data:`REFINE_RES` points per step (surviving sub-cell pairs split once more); a cell pair
    counts as proven if every non-empty sub-cell pair is. The choice is then searched again.

    Returns ``(uavs, within)``: the UAVs of a smallest set of tabled pairs that still leaves
    no choice (``[i, j]`` for one pair; sorted), and the time by which one of those pairs is
    certain to collide; ``None`` if not proven."""
    from .csp import _CSP
    from .simulate import closest_future_approach

    n = pos.shape[0]
    if n < 2:
        return None
    steps = prover_steps(cfg, steps)
    iu, ju = np.triu_indices(n, 1)
    near = _closest_within(pos, vel, steps * cfg.dt) <= REFINE_RANGE
    order = [int(p) for p in np.argsort(closest_future_approach(pos, vel), kind="stable") if near[p]]
    order = order[: max(1, int(pairs))]
    if not order:
        return None
    parts = [_uav_cells(cfg, vel, u, cells, steps) for u in range(n)]
    C = cells * cells
    times = np.full((len(iu), C, C), -np.inf)  # pairs not tabled forbid nothing (never "proven")
    allowed = np.ones((len(iu), C, C))
    dom = np.stack([~part[5] for part in parts])  # empty cells hold no feasible first step
    for p in order:
        i, j = int(iu[p]), int(ju[p])
        t = _cell_pair_times(cfg, pos, vel, i, j, parts[i], parts[j], steps, res=COARSE_RES, n_dir=COARSE_DIRS)
        if np.isfinite(t).any():  # a pair the coarse grid proves nowhere is left out
            left = np.argwhere(np.isinf(t) & dom[i][:, None] & dom[j][None, :])
            if len(left):  # the rest of its table on the full grid
                t[left[:, 0], left[:, 1]] = _cell_pair_times(cfg, pos, vel, i, j, _take(parts[i], left[:, 0]),
                                                             _take(parts[j], left[:, 1]), steps, pairwise=True)
            times[p] = t
            allowed[p] = np.where(np.isfinite(t), -1.0, 1.0)
    csp = _CSP(allowed, n, 20000)
    tried: set = set()
    while True:
        sol, decided = csp.solve(0.0, dom)
        if sol is None:
            if not decided:
                return None
            break
        todo = [(p, int(sol[iu[p]]), int(sol[ju[p]])) for p in order]
        todo = [x for x in todo if allowed[x] > 0 and np.isfinite(times[x[0]]).any() and x not in tried]
        if not todo or len(tried) >= budget:
            return None
        for p, a, b in todo[: budget - len(tried)]:
            tried.add((p, a, b))
            i, j = int(iu[p]), int(ju[p])
            t = _refine_cell_pair(cfg, pos, vel, i, j, parts[i][0][:, a], parts[j][0][:, b], steps, split, 2,
                                  REFINE_RES)
            if math.isfinite(t):
                times[p, a, b] = t
                allowed[p, a, b] = -1.0
    # a smallest set of tabled pairs that still leaves no choice (least dangerous dropped first)
    keep = list(order)
    for p in order[::-1]:
        if len(keep) == 1:
            break
        saved = allowed[p].copy()
        allowed[p] = 1.0
        sol, decided = csp.solve(0.0, dom)
        if sol is None and decided:
            keep.remove(p)
        else:
            allowed[p] = saved
    uavs = sorted({int(iu[p]) for p in keep} | {int(ju[p]) for p in keep})
    within = max(float(times[p][np.isfinite(times[p])].max()) for p in keep if np.isfinite(times[p]).any())
    return uavs, within


def _closest_within(pos: np.ndarray, vel: np.ndarray, horizon: float) -> np.ndarray:
    """Per pair (``triu_indices`` order), the closest approach within ``[0, horizon]`` s if
    every UAV flies straight on."""
    i, j = np.triu_indices(pos.shape[0], 1)
    d, w = pos[j] - pos[i], vel[j] - vel[i]
    ww = (w * w).sum(-1)
    t = np.clip(-(d * w).sum(-1) / np.where(ww > 0.0, ww, 1.0), 0.0, horizon)
    return np.hypot(*(d + t[:, None] * w).T)


def _take(part, idx):
    """Some cells (an index array) of :func:`_first_step_cells`' output, in the same form."""
    box0, phi_c, half, smin, smax, empty = part
    return box0[:, idx], phi_c[idx], half[idx], smin[idx], smax[idx], empty[idx]


def _refine_cell_pair(cfg: UAVPursuitConfig, pos: np.ndarray, vel: np.ndarray, i: int, j: int, box_i, box_j,
                      steps: int, split: int, depth: int, res: int = 50) -> float:
    """The time by which UAVs ``i`` and ``j`` collide when their first steps lie in the body
    boxes ``box_i`` and ``box_j`` (``(lon_lo, lon_hi, lat_lo, lat_hi)``): both boxes split into
    ``split x split`` sub-cells, every pair of non-empty sub-cells proven (those left
    unproven split again, ``depth`` levels in all); ``inf`` if not proven."""
    cells = [_uav_cells(cfg, vel, u, split, steps, box=tuple(float(x) for x in box))
             for u, box in ((i, box_i), (j, box_j))]
    t = _cell_pair_times(cfg, pos, vel, i, j, cells[0], cells[1], steps, res=res)
    t[cells[0][5], :] = -np.inf  # no feasible first step there: nothing to prove
    t[:, cells[1][5]] = -np.inf
    left = np.argwhere(np.isposinf(t))
    if len(left) and (depth <= 1 or len(left) > split * split):
        return math.inf
    for a, b in left:
        t[a, b] = _refine_cell_pair(cfg, pos, vel, i, j, cells[0][0][:, a], cells[1][0][:, b], steps, split,
                                    depth - 1, res)
        if not math.isfinite(t[a, b]):
            return math.inf
    fin = t[np.isfinite(t)]
    return float(fin.max()) if len(fin) else 0.0
