"""The joint emergency plan of the reciprocal filter (compiled), solved the same way by
every UAV of the team from its own view.

A *plan* gives every UAV of the team a manoeuvre of the library: a normalised command
``cmds[c]`` held for ``k`` steps (projected onto the feasible set each step, as the env
projects every action), then ``(0, 0)``: straight flight at constant velocity forever, the
reciprocal filter's backup. Its *score* is the smallest separation any pair reaches within
the prediction window ``T_h``: the exact in-step minimum over the manoeuvring steps
(:func:`.geometry.step_min_dist`), then the closed-form closest approach of the straight
lines. A plan is *acceptable* when its score is at least ``d_acc``; its continuation one
step later (the same commands held one step less) is then acceptable too.

:func:`joint_plan` returns the deciding UAV's part of the first acceptable plan in one
fixed order, which depends only on the team's geometry, never on who computes it:

1. ``involved``: the UAVs of a conflicting pair (straight flight brings them within
   ``d_trig``) all hold the same command, the others fly straight;
2. ``uniform``: every UAV holds the same command;

   (1 and 2 interleaved: ``k = 1, 2, ...``, for each ``k`` every command in library
   order, 1 before 2); these need no labels, so they also decide symmetric teams (a ring,
   a head-on pair), where no observation tells the UAVs apart;
2b. ``away``: every UAV turns away from a reference it can name from the geometry alone
   (the centroid of the others, or its nearest neighbour) at one lateral level of
   :data:`AWAY_LATERAL` and one longitudinal level, for ``k`` steps (the certificate's
   structured candidates); skipped for a reference some UAV sees within ``gap_tol`` of dead
   ahead or behind, or whose nearest neighbour is within ``gap_tol`` of tied, since its side
   would depend on rounding;
3. ``prioritised`` (only when the labelling is unambiguous, :func:`_labels`: the UAVs
   ordered by distance from the team's centroid, and those within ``gap_tol`` of each other
   by position along the team's mean velocity, every two at least ``gap_tol`` apart on the
   key that orders them): in that order each UAV takes the first manoeuvre (straight, then
   ``k = 1, 2, ...`` and the library order) that is acceptable against the UAVs already
   placed and, if possible, against the straight flight of those not yet placed (prioritised
   planning);
4. ``repaired`` (labelling unambiguous): coordinate descent from the best plan of families
   1, 2 and 2b: in the same order, each UAV in turn takes the manoeuvre that maximises the
   plan's score with the others fixed (ties: the first), for up to ``rounds`` rounds or
   until the plan is acceptable (the repair of the certificate's search,
   :mod:`uav_pursuit_env.evaluation.certificates`);
5. ``restarted`` (labelling unambiguous): the same repair from each start of a fixed table of
   joint samples (row ``q`` gives the UAV of rank ``r`` the manoeuvre ``samples[q, r]``;
   the table is drawn once from a constant seed), up to the first that becomes acceptable
   (the certificate's random samples, made identical for every member);
6. ``escape`` (labelled unambiguous, the best plan so far predicts a collision, at most
   ``escape_gap`` short of ``d_lost``): a cross-entropy search over command *sequences* from the best plan so far
   (:mod:`.escape`, the certificate's escape search made identical for every member), used
   if it scores higher;
7. ``maximin``: none was acceptable: the best plan found (ties: the first found).

Every "best so far" comparison asks for a gain of more than :data:`SCORE_EPS`, so scores
equal up to rounding are ranked by the fixed order.

Every member computes the same plan up to rounding; two members can choose differently
only if a score, a distance from the centroid or a conflict test lies within rounding
(about 1e-4 m with float32 observations) of its threshold. Every loop runs in an order
fixed by the team's geometry and the library, not by the order of the neighbour slots.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from uav_pursuit_env.sim.dynamics import action_to_body_xy, project_body_xy

from .escape import escape_search
from .geometry import cpa, step_min_dist, uav_step

# the families (the plan's ``family`` output)
NONE, INVOLVED, UNIFORM, PRIORITISED, REPAIRED, RESTARTED, MAXIMIN, AWAY, ESCAPE = 0, 1, 2, 3, 4, 5, 6, 7, 8
FAMILY_NAMES = ("none", "involved", "uniform", "prioritised", "repaired", "restarted", "maximin", "away", "escape")

TRAJ_COLS = 9  # x, y, z, vx, vy, vz, ux, uy, uz (acceleration during the step)
QUICK_STEPS = 3
"""Hold lengths of families 1 and 2 tried one plan at a time before all are scored at once."""
SCORE_EPS = 1e-3
"""A plan replaces the best so far only if it scores more than this higher, m: far above the
rounding of two members' views (about 1e-5 m), so plans whose scores are equal up to
rounding (the same trajectories seen from two frames) are ranked by the fixed order alone."""
AWAY_LATERAL = (0.5, 1.0)
"""The lateral levels of the ``away`` family (each UAV turns away from a reference)."""
AWAY_LONGITUDINAL = (0.0, 1.0, -1.0)
N_AWAY = 2 * len(AWAY_LATERAL) * len(AWAY_LONGITUDINAL)
RESTART_SEED = 20240607
"""The constant seed of the restarts' table (the same table for every UAV and every call)."""


def plan_scratch(team: int, commands: int, kmax: int, samples: int) -> tuple:
    """The scratch of :func:`joint_plan` for teams of up to ``team`` UAVs."""
    M = team
    return (np.zeros((M, commands, kmax + 1, TRAJ_COLS)), np.zeros(M), np.zeros(M), np.zeros(M, dtype=np.int64),
            np.zeros(M, dtype=np.bool_), np.zeros(M, dtype=np.int64), np.zeros(M, dtype=np.int64),
            np.zeros(M, dtype=np.int64), np.zeros(M, dtype=np.int64), np.zeros((M, M)), np.zeros(kmax),
            np.zeros(max(samples, 1)), np.zeros((2 * commands, kmax)), np.zeros((N_AWAY, M), dtype=np.int64),
            np.zeros((N_AWAY, kmax)), np.zeros(M))


def restart_table(n_samples: int, team: int, manoeuvres: int) -> np.ndarray:
    """The restarts' joint samples ``(n_samples, team)``: manoeuvre indices in
    ``[0, manoeuvres)`` (0: straight; ``m >= 1``: command ``(m - 1) % C`` held ``(m - 1) // C
    + 1`` steps), drawn once from :data:`RESTART_SEED`."""
    return np.random.default_rng(RESTART_SEED).integers(0, manoeuvres, (n_samples, team)).astype(np.int64)


@njit(cache=True, error_model="numpy")
def fill_trajectories(M, P, V, dt, lim, cmds, kmax, traj):  # pragma: no cover - compiled
    """``traj[a, c, t]``: UAV ``a``'s state at step ``t`` holding command ``c`` (and its
    acceleration during step ``t``), ``t = 0..kmax``."""
    for a in range(M):
        for c in range(cmds.shape[0]):
            x, y, z = P[a, 0], P[a, 1], P[a, 2]
            vx, vy, vz = V[a, 0], V[a, 1], V[a, 2]
            lon, lat = action_to_body_xy(cmds[c, 0], cmds[c, 1], lim)
            for t in range(kmax):
                nx, ny, nz, nvx, nvy, nvz, ux, uy, uz = uav_step(x, y, z, vx, vy, vz, lon, lat, 0.0, dt, lim)
                row = traj[a, c, t]
                row[0], row[1], row[2], row[3], row[4], row[5] = x, y, z, vx, vy, vz
                row[6], row[7], row[8] = ux, uy, uz
                x, y, z, vx, vy, vz = nx, ny, nz, nvx, nvy, nvz
            row = traj[a, c, kmax]
            row[0], row[1], row[2], row[3], row[4], row[5] = x, y, z, vx, vy, vz
            row[6], row[7], row[8] = 0.0, 0.0, 0.0


@njit(cache=True, error_model="numpy", inline="always")
def _state(P, V, traj, a, c, k, t, dt):  # pragma: no cover - compiled
    """UAV ``a``'s state at step ``t`` flying manoeuvre ``(c, k)`` (``c < 0``: straight)."""
    if c < 0 or k == 0:
        h = t * dt
        return (P[a, 0] + h * V[a, 0], P[a, 1] + h * V[a, 1], P[a, 2] + h * V[a, 2],
                V[a, 0], V[a, 1], V[a, 2], 0.0, 0.0, 0.0)
    if t < k:
        r = traj[a, c, t]
        return r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8]
    r = traj[a, c, k]
    h = (t - k) * dt
    return r[0] + h * r[3], r[1] + h * r[4], r[2] + h * r[5], r[3], r[4], r[5], 0.0, 0.0, 0.0


@njit(cache=True, error_model="numpy")
def pair_score(P, V, traj, dt, T_h, a, ca, ka, b, cb, kb, stop):  # pragma: no cover - compiled
    """The smallest separation within ``T_h`` seconds of UAV ``a`` flying ``(ca, ka)`` and
    ``b`` flying ``(cb, kb)``; returns as soon as it is below ``stop``."""
    T = max(ka if ca >= 0 else 0, kb if cb >= 0 else 0)
    worst = np.inf
    for t in range(T):
        x1, y1, z1, vx1, vy1, vz1, ux1, uy1, uz1 = _state(P, V, traj, a, ca, ka, t, dt)
        x2, y2, z2, vx2, vy2, vz2, ux2, uy2, uz2 = _state(P, V, traj, b, cb, kb, t, dt)
        d = step_min_dist(x2 - x1, y2 - y1, z2 - z1, vx2 - vx1, vy2 - vy1, vz2 - vz1,
                          0.5 * (ux2 - ux1), 0.5 * (uy2 - uy1), 0.5 * (uz2 - uz1), dt, worst)
        if d < worst:
            worst = d
            if worst < stop:
                return worst
    x1, y1, z1, vx1, vy1, vz1, _, _, _ = _state(P, V, traj, a, ca, ka, T, dt)
    x2, y2, z2, vx2, vy2, vz2, _, _, _ = _state(P, V, traj, b, cb, kb, T, dt)
    g, _ = cpa(x2 - x1, y2 - y1, z2 - z1, vx2 - vx1, vy2 - vy1, vz2 - vz1, 0.0, max(T_h - T * dt, 0.0))
    return min(worst, g)


@njit(cache=True, error_model="numpy")
def joint_score(M, P, V, traj, dt, T_h, ch_c, ch_k, conflict, stop):  # pragma: no cover - compiled
    """The plan's score (``ch_c[a], ch_k[a]`` per UAV), conflicting pairs first; returns as
    soon as it is below ``stop``."""
    worst = np.inf
    for first in (True, False):
        for a in range(M):
            for b in range(a + 1, M):
                if conflict[a, b] != first:
                    continue
                d = pair_score(P, V, traj, dt, T_h, a, ch_c[a], ch_k[a], b, ch_c[b], ch_k[b], stop)
                if d < worst:
                    worst = d
                    if worst < stop:
                        return worst
    return worst


@njit(cache=True, error_model="numpy")
def held_scores(M, P, V, traj, dt, T_h, cidx, kmax, out):  # pragma: no cover - compiled
    """``out[k - 1]``: the score of the plan "UAV ``a`` holds command ``cidx[a]`` for ``k``
    steps (``cidx[a] < 0``: straight)" for every ``k = 1..kmax`` at once (every pair's in-step
    minima are shared by all ``k``: the plans agree up to step ``k``)."""
    for k in range(kmax):
        out[k] = np.inf
    for a in range(M):
        ca = cidx[a]
        for b in range(a + 1, M):
            cb = cidx[b]
            if ca < 0 and cb < 0:  # both straight: one closed form for every k
                g, _ = cpa(P[b, 0] - P[a, 0], P[b, 1] - P[a, 1], P[b, 2] - P[a, 2],
                           V[b, 0] - V[a, 0], V[b, 1] - V[a, 1], V[b, 2] - V[a, 2], 0.0, T_h)
                for k in range(kmax):
                    out[k] = min(out[k], g)
                continue
            run = np.inf  # in-step minimum over steps 0..k-1
            for k in range(1, kmax + 1):
                t = k - 1
                x1, y1, z1, vx1, vy1, vz1, ux1, uy1, uz1 = _state(P, V, traj, a, ca, kmax, t, dt)
                x2, y2, z2, vx2, vy2, vz2, ux2, uy2, uz2 = _state(P, V, traj, b, cb, kmax, t, dt)
                run = min(run, step_min_dist(x2 - x1, y2 - y1, z2 - z1, vx2 - vx1, vy2 - vy1, vz2 - vz1,
                                             0.5 * (ux2 - ux1), 0.5 * (uy2 - uy1), 0.5 * (uz2 - uz1), dt, run))
                x1, y1, z1, vx1, vy1, vz1, _, _, _ = _state(P, V, traj, a, ca, kmax, k, dt)
                x2, y2, z2, vx2, vy2, vz2, _, _, _ = _state(P, V, traj, b, cb, kmax, k, dt)
                g, _ = cpa(x2 - x1, y2 - y1, z2 - z1, vx2 - vx1, vy2 - vy1, vz2 - vz1, 0.0, max(T_h - k * dt, 0.0))
                out[k - 1] = min(out[k - 1], min(run, g))


@njit(cache=True, error_model="numpy")
def family_scores(M, P, V, traj, dt, T_h, fam, c, kmax, involved, cidx, out):  # pragma: no cover - compiled
    """``out[k - 1]``: the score of family ``fam``'s plan ``(c, k)`` for every ``k = 1..kmax``
    (:func:`held_scores`; ``cidx`` (M,) is scratch)."""
    for a in range(M):
        cidx[a] = c if (fam == UNIFORM or involved[a]) else -1
    held_scores(M, P, V, traj, dt, T_h, cidx, kmax, out)


@njit(cache=True, error_model="numpy")
def _command_index(cmds, lon, lat):  # pragma: no cover - compiled
    for c in range(cmds.shape[0]):
        if cmds[c, 0] == lon and cmds[c, 1] == lat:
            return c
    return -1


@njit(cache=True, error_model="numpy")
def _away_sides(M, P, V, ref, gap_tol, side):  # pragma: no cover - compiled
    """``side[a]``: +1 if UAV ``a``'s reference (``ref`` 0: the centroid of the others; 1: its
    nearest neighbour) is on its left, -1 on its right; ``False`` if some side, or some
    nearest neighbour, is within ``gap_tol`` of a tie (it would depend on rounding)."""
    for a in range(M):
        if ref == 0:
            rx = ry = 0.0
            for b in range(M):
                if b != a:
                    rx += P[b, 0]
                    ry += P[b, 1]
            rx, ry = rx / (M - 1) - P[a, 0], ry / (M - 1) - P[a, 1]
        else:
            d1 = d2 = np.inf
            rx = ry = 0.0
            for b in range(M):
                if b == a:
                    continue
                dx, dy = P[b, 0] - P[a, 0], P[b, 1] - P[a, 1]
                d = math.sqrt(dx * dx + dy * dy)
                if d < d1:
                    d2, d1, rx, ry = d1, d, dx, dy
                elif d < d2:
                    d2 = d
            if d2 - d1 < gap_tol:
                return False
        s = math.sqrt(V[a, 0] ** 2 + V[a, 1] ** 2)
        if s <= 0.0:
            return False
        cross = (V[a, 0] * ry - V[a, 1] * rx) / s  # m: the reference's offset to the left
        if abs(cross) < gap_tol:
            return False
        side[a] = 1.0 if cross > 0.0 else -1.0
    return True


@njit(cache=True, error_model="numpy")
def away_tables(M, P, V, traj, dt, T_h, cmds, kmax, gap_tol, side, arow, atab):  # pragma: no cover - compiled
    """The ``away`` family: ``arow[r]`` (M,) the commands of plan row ``r`` (``r = (ref, lateral
    level, longitudinal level)``, ``arow[r, 0] == -2``: the reference is ambiguous) and
    ``atab[r, k - 1]`` its score held ``k`` steps (:func:`held_scores`)."""
    nl, no = len(AWAY_LATERAL), len(AWAY_LONGITUDINAL)
    for ref in range(2):
        ok = _away_sides(M, P, V, ref, gap_tol, side)
        for li in range(nl):
            for oi in range(no):
                r = (ref * nl + li) * no + oi
                if not ok:
                    arow[r, 0] = -2
                    continue
                for a in range(M):
                    arow[r, a] = _command_index(cmds, AWAY_LONGITUDINAL[oi], -side[a] * AWAY_LATERAL[li])
                held_scores(M, P, V, traj, dt, T_h, arow[r], kmax, atab[r])


@njit(cache=True, error_model="numpy")
def _set_family(M, fam, c, k, involved, ch_c, ch_k):  # pragma: no cover - compiled
    for a in range(M):
        on = fam == UNIFORM or involved[a]
        ch_c[a] = c if on else -1
        ch_k[a] = k if on else 0


MEAN_SPEED_MIN = 1.0
"""The team's mean velocity orders UAVs (the second key) only if it is at least this fast,
m/s: below it its direction is too sensitive to rounding."""


@njit(cache=True, error_model="numpy")
def _labels(M, P, V, key, key2, order, gap_tol):  # pragma: no cover - compiled
    """Order the UAVs by distance from the team's centroid, UAVs within ``gap_tol`` of each
    other by their position along the team's mean velocity; ``False`` if two UAVs remain
    within ``gap_tol`` on both keys (or the mean velocity is too slow to tell them apart): the
    labelling would then depend on rounding."""
    cx = cy = cz = 0.0
    mx = my = mz = 0.0
    for a in range(M):
        cx += P[a, 0]
        cy += P[a, 1]
        cz += P[a, 2]
        mx += V[a, 0]
        my += V[a, 1]
        mz += V[a, 2]
    cx, cy, cz = cx / M, cy / M, cz / M
    mn = math.sqrt(mx * mx + my * my + mz * mz) / M
    usable = mn >= MEAN_SPEED_MIN
    if usable:
        mx, my, mz = mx / (M * mn), my / (M * mn), mz / (M * mn)
    for a in range(M):
        dx, dy, dz = P[a, 0] - cx, P[a, 1] - cy, P[a, 2] - cz
        key[a] = math.sqrt(dx * dx + dy * dy + dz * dz)
        key2[a] = dx * mx + dy * my + dz * mz if usable else 0.0
        order[a] = a
    for i in range(1, M):  # insertion sort by distance (M is small)
        j = i
        while j > 0 and key[order[j - 1]] > key[order[j]]:
            order[j - 1], order[j] = order[j], order[j - 1]
            j -= 1
    # runs of near-equal distances: ordered by the second key
    i = 0
    while i < M:
        j = i
        while j + 1 < M and key[order[j + 1]] - key[order[j]] < gap_tol:
            j += 1
        if j > i:
            if not usable:
                return False
            for u in range(i + 1, j + 1):
                v = u
                while v > i and key2[order[v - 1]] > key2[order[v]]:
                    order[v - 1], order[v] = order[v], order[v - 1]
                    v -= 1
            for u in range(i + 1, j + 1):
                if key2[order[u]] - key2[order[u - 1]] < gap_tol:
                    return False
        i = j + 1
    return True


@njit(cache=True, error_model="numpy")
def _prioritised(M, P, V, traj, dt, T_h, C, kmax, d_acc, order, placed, ch_c, ch_k):  # pragma: no cover
    """Prioritised planning in ``order`` (module docstring); ``False`` if a UAV finds no
    acceptable manoeuvre."""
    for a in range(M):
        placed[a] = False
        ch_c[a], ch_k[a] = -1, 0
    D = 1 + C * kmax
    for r in range(M):
        a = order[r]
        found = False
        for strict in (True, False):
            for m in range(D):
                ca, ka = (-1, 0) if m == 0 else ((m - 1) % C, (m - 1) // C + 1)
                ok = True
                for b in range(M):
                    if b == a or not (placed[b] or strict):
                        continue
                    if pair_score(P, V, traj, dt, T_h, a, ca, ka, b, ch_c[b], ch_k[b], d_acc) < d_acc:
                        ok = False
                        break
                if ok:
                    ch_c[a], ch_k[a] = ca, ka
                    found = True
                    break
            if found:
                break
        if not found:
            return False
        placed[a] = True
    return True


@njit(cache=True, error_model="numpy")
def scores_against(P, V, traj, dt, T_h, a, c, b, cb, kb, kmax, out, stop):  # pragma: no cover - compiled
    """``out[k - 1] = min(out[k - 1], pair score of a flying (c, k) and b flying (cb, kb))``
    for every ``k = 1..kmax`` at once: the steps where ``a`` holds ``c`` are shared. Entries
    already at most ``stop`` are left as they are (their exact value is not needed)."""
    run = np.inf
    for k in range(1, kmax + 1):
        t = k - 1
        x1, y1, z1, vx1, vy1, vz1, ux1, uy1, uz1 = _state(P, V, traj, a, c, kmax, t, dt)
        x2, y2, z2, vx2, vy2, vz2, ux2, uy2, uz2 = _state(P, V, traj, b, cb, kb, t, dt)
        run = min(run, step_min_dist(x2 - x1, y2 - y1, z2 - z1, vx2 - vx1, vy2 - vy1, vz2 - vz1,
                                     0.5 * (ux2 - ux1), 0.5 * (uy2 - uy1), 0.5 * (uz2 - uz1), dt, run))
        if out[k - 1] <= stop:
            continue
        worst = run
        T = max(k, kb if cb >= 0 else 0)
        for t2 in range(k, T):  # a flies straight, b still manoeuvres
            if worst <= stop:
                break
            x1, y1, z1, vx1, vy1, vz1, ux1, uy1, uz1 = _state(P, V, traj, a, c, k, t2, dt)
            x2, y2, z2, vx2, vy2, vz2, ux2, uy2, uz2 = _state(P, V, traj, b, cb, kb, t2, dt)
            worst = min(worst, step_min_dist(x2 - x1, y2 - y1, z2 - z1, vx2 - vx1, vy2 - vy1, vz2 - vz1,
                                             0.5 * (ux2 - ux1), 0.5 * (uy2 - uy1), 0.5 * (uz2 - uz1), dt, worst))
        if worst <= stop:
            out[k - 1] = min(out[k - 1], worst)
            continue
        x1, y1, z1, vx1, vy1, vz1, _, _, _ = _state(P, V, traj, a, c, k, T, dt)
        x2, y2, z2, vx2, vy2, vz2, _, _, _ = _state(P, V, traj, b, cb, kb, T, dt)
        g, _ = cpa(x2 - x1, y2 - y1, z2 - z1, vx2 - vx1, vy2 - vy1, vz2 - vz1, 0.0, max(T_h - T * dt, 0.0))
        out[k - 1] = min(out[k - 1], min(worst, g))


@njit(cache=True, error_model="numpy")
def _repair(M, P, V, traj, dt, T_h, C, kmax, d_acc, rounds, order, ch_c, ch_k, S, fscore, score):  # pragma: no cover
    """Coordinate descent on the plan ``ch_c, ch_k`` (module docstring, family 4); returns
    its score. ``S`` (M, M) is scratch: the pairs' scores of the current plan; ``fscore``
    (kmax,) scratch too."""
    for a in range(M):
        for b in range(a + 1, M):
            S[a, b] = pair_score(P, V, traj, dt, T_h, a, ch_c[a], ch_k[a], b, ch_c[b], ch_k[b], -np.inf)
            S[b, a] = S[a, b]
    for _ in range(rounds):
        improved = False
        for r in range(M):
            a = order[r]
            rest = np.inf  # the pairs without a
            for b in range(M):
                for c in range(b + 1, M):
                    if b != a and c != a:
                        rest = min(rest, S[b, c])
            if rest <= score + SCORE_EPS:  # a's choice cannot raise the score
                continue
            best, bc, bk = score, ch_c[a], ch_k[a]
            worst = rest  # straight first (manoeuvre 0), then (c, k) for k = 1..kmax, command order
            for b in range(M):
                if b != a:
                    worst = min(worst, pair_score(P, V, traj, dt, T_h, a, -1, 0, b, ch_c[b], ch_k[b], best))
            if worst > best + SCORE_EPS:
                best, bc, bk = worst, -1, 0
            # all commands, every hold length at once; order: command, then k
            for c in range(C):
                for k in range(kmax):
                    fscore[k] = rest
                for b in range(M):
                    if b != a:
                        scores_against(P, V, traj, dt, T_h, a, c, b, ch_c[b], ch_k[b], kmax, fscore,
                                       best + SCORE_EPS)
                for k in range(1, kmax + 1):
                    v = fscore[k - 1]
                    if v > best + SCORE_EPS:  # ties up to SCORE_EPS: the first in this order
                        best, bc, bk = v, c, k
            if best > score:
                ch_c[a], ch_k[a] = bc, bk
                for b in range(M):
                    if b != a:
                        S[a, b] = pair_score(P, V, traj, dt, T_h, a, bc, bk, b, ch_c[b], ch_k[b], -np.inf)
                        S[b, a] = S[a, b]
                score = best
                improved = True
                if score >= d_acc:
                    return score
        if not improved:
            break
    return score


@njit(cache=True, error_model="numpy")
def _sample(M, C, samples, q, order, ch_c, ch_k):  # pragma: no cover - compiled
    """Sample ``q`` of the restarts' table: the UAV of rank ``r`` flies ``samples[q, r]``."""
    for r in range(M):
        m = samples[q, r]
        a = order[r]
        ch_c[a], ch_k[a] = (-1, 0) if m == 0 else ((m - 1) % C, (m - 1) // C + 1)


@njit(cache=True, error_model="numpy")
def joint_plan(M, P, V, dt, lim, cmds, kmax, T_h, d_acc, d_lost, restart_gap, gap_tol, rounds, restart_rounds,
               restart_top, samples, conflict, involved, ws, escape_gap, escape_rounds, escape_seed,
               es):  # pragma: no cover - compiled
    """The deciding UAV's (index 0) part of the team's plan: ``(lon, lat, score, family)``,
    the body command of its first step, the plan's score and its family (module
    docstring). ``conflict`` (M, M) and ``involved`` (M,) mark the conflicting pairs and
    their UAVs; ``rounds`` bounds the repair, ``samples`` (Q, >= M) is the restarts' table
    (:func:`restart_table`); ``ws`` is the scratch of :func:`plan_scratch`. Stages 3-5 are
    skipped when two UAVs are already closer than ``d_lost`` (the collision distance: that
    pair is lost whatever the plan), the restarts unless the repaired plan is at most
    ``restart_gap`` short of ``d_lost``, and the escape search (at most ``escape_rounds``
    rounds, 0 to skip it, noise sequence ``escape_seed``; ``es`` its scratch, :func:`.escape.escape_scratch`) unless the
    best plan predicts a collision (its score is below ``d_lost``) at most ``escape_gap``
    short of ``d_lost``."""
    traj, key, key2, order, placed, ch_c, ch_k, best_c, best_k, S, fscore, qscore, ftable, arow, atab, side = ws
    C = cmds.shape[0]
    eps = SCORE_EPS
    fill_trajectories(M, P, V, dt, lim, cmds, kmax, traj)
    fam = NONE
    score = -np.inf
    rank0 = 0  # the deciding UAV's rank in a sequence of the escape search
    # families 1 and 2 in their order: the short holds one plan at a time (they are often
    # enough, and each stops at its first pair below d_acc), then all hold lengths at once
    k_quick = min(QUICK_STEPS, kmax)
    for k in range(1, k_quick + 1):
        for c in range(C):
            for f in (INVOLVED, UNIFORM):
                _set_family(M, f, c, k, involved, ch_c, ch_k)
                sc = joint_score(M, P, V, traj, dt, T_h, ch_c, ch_k, conflict, d_acc)
                if sc >= d_acc:
                    fam, score = f, sc
                    break
            if fam != NONE:
                break
        if fam != NONE:
            break
    if fam == NONE:
        for c in range(C):
            for i, f in enumerate((INVOLVED, UNIFORM)):
                family_scores(M, P, V, traj, dt, T_h, f, c, kmax, involved, best_c, ftable[2 * c + i])
        bc, bk, bf = 0, 1, INVOLVED  # the first acceptable after the quick ones, else the best
        for k in range(1, kmax + 1):
            for c in range(C):
                for i, f in enumerate((INVOLVED, UNIFORM)):
                    sc = ftable[2 * c + i, k - 1]
                    if fam == NONE and k > k_quick and sc >= d_acc:
                        fam, score, bc, bk, bf = f, sc, c, k, f
                    elif fam == NONE and sc > score + eps:
                        score, bc, bk, bf = sc, c, k, f
        _set_family(M, bf, bc, bk, involved, ch_c, ch_k)
        if fam == NONE:  # family 2b: every UAV turns away from a reference
            away_tables(M, P, V, traj, dt, T_h, cmds, kmax, gap_tol, side, arow, atab)
            br, bk2 = -1, 0
            for k in range(1, kmax + 1):
                for r in range(N_AWAY):
                    if arow[r, 0] == -2:
                        continue
                    sc = atab[r, k - 1]
                    if fam == NONE and sc >= d_acc:
                        fam, score, br, bk2 = AWAY, sc, r, k
                    elif fam == NONE and sc > score + eps:
                        score, br, bk2 = sc, r, k
            if br >= 0:
                for a in range(M):
                    ch_c[a] = arow[br, a]
                    ch_k[a] = bk2 if arow[br, a] >= 0 else 0
    if fam == NONE:
        fam = MAXIMIN
        for a in range(M):  # the best plan of families 1, 2 and 2b
            best_c[a], best_k[a] = ch_c[a], ch_k[a]
        # the labelled stages only where they can matter: no pair inside the collision distance now
        lost = False
        for a in range(M):
            for b in range(a + 1, M):
                if (P[b, 0] - P[a, 0]) ** 2 + (P[b, 1] - P[a, 1]) ** 2 + (P[b, 2] - P[a, 2]) ** 2 < d_lost * d_lost:
                    lost = True
        labelled = not lost and _labels(M, P, V, key, key2, order, gap_tol)
        if labelled and _prioritised(M, P, V, traj, dt, T_h, C, kmax, d_acc, order, placed, ch_c, ch_k):
            fam = PRIORITISED
            score = joint_score(M, P, V, traj, dt, T_h, ch_c, ch_k, conflict, -np.inf)
        else:
            for a in range(M):
                ch_c[a], ch_k[a] = best_c[a], best_k[a]
        if fam == MAXIMIN and labelled:
            score = _repair(M, P, V, traj, dt, T_h, C, kmax, d_acc, rounds, order, ch_c, ch_k, S, fscore, score)
            if score >= d_acc:
                fam = REPAIRED
        if fam == MAXIMIN and labelled and score >= d_lost - restart_gap:
            for a in range(M):
                best_c[a], best_k[a] = ch_c[a], ch_k[a]
            Q = samples.shape[0]
            for q in range(Q):  # every sample's score, then the repair of the best few
                _sample(M, C, samples, q, order, ch_c, ch_k)
                qscore[q] = joint_score(M, P, V, traj, dt, T_h, ch_c, ch_k, conflict, -np.inf)
            for _ in range(min(restart_top, Q)):
                q = 0
                for r in range(1, Q):  # the best remaining (ties up to SCORE_EPS: the first)
                    if qscore[r] > qscore[q] + eps:
                        q = r
                if qscore[q] == -np.inf:
                    break
                _sample(M, C, samples, q, order, ch_c, ch_k)
                sc = _repair(M, P, V, traj, dt, T_h, C, kmax, d_acc, restart_rounds, order, ch_c, ch_k, S, fscore,
                             qscore[q])
                qscore[q] = -np.inf
                if sc > score + eps or (sc >= d_acc and score < d_acc):
                    score = sc
                    for a in range(M):
                        best_c[a], best_k[a] = ch_c[a], ch_k[a]
                    if score >= d_acc:
                        fam = RESTARTED
                        break
            for a in range(M):
                ch_c[a], ch_k[a] = best_c[a], best_k[a]
        if fam == MAXIMIN and labelled and escape_rounds > 0 and d_lost - escape_gap <= score < d_lost:
            sc, rank0 = escape_search(M, P, V, dt, lim, T_h, cmds, order, ch_c, ch_k, d_acc, d_lost, eps,
                                      escape_rounds, escape_seed, es)
            if sc > score + eps:
                fam, score = ESCAPE, sc
    # the deciding UAV's first command: its sequence's first step, or its held command
    if fam == ESCAPE:
        a0, a1 = es[4][0, rank0, 0], es[4][0, rank0, 1]
    elif ch_c[0] < 0 or ch_k[0] == 0:
        return 0.0, 0.0, score, fam
    else:
        a0, a1 = cmds[ch_c[0], 0], cmds[ch_c[0], 1]
    lon, lat = action_to_body_xy(a0, a1, lim)
    lon, lat = project_body_xy(lon, lat, math.sqrt(V[0, 0] ** 2 + V[0, 1] ** 2), dt, lim)
    return lon, lat, score, fam
