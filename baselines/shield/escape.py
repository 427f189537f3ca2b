"""The joint plan's last stage (compiled): a cross-entropy search over command *sequences*,
for the starts where no held manoeuvre of the library keeps the team apart.

The held manoeuvres of :mod:`.planner` (one command held ``k`` steps, then straight flight)
are the family the certificate's library certifies. A start the certificate clears only with
its escape search (:mod:`uav_pursuit_env.evaluation.certificates`) needs commands that change
from step to step, so the shield searches the same family: every UAV flies ``steps``
normalised commands (projected onto the feasible set each step, as the env projects every
action), then straight on. The score of a joint sequence is the team's smallest separation
within the prediction window ``T_h``, exactly as for a held plan (the in-step minimum of every
step, then the closed form of the straight lines).

The search is the certificate's, made identical for every member of the team:

* UAVs are addressed by their rank of :func:`.planner._labels` (distance from the team's
  centroid), which every member computes the same way from its own view; body-frame commands
  mean the same in every member's frame;
* the sampling noise is a fixed sequence (:func:`escape_noise`, a counter-based generator
  seeded by a constant, :data:`ESCAPE_SEED` by default), indexed by round, sample, step, rank
  and axis;
* the mean starts at the best held plan found before (in rank order), the spread at 0.5;
  each round the first eighth of the samples is pushed to the box's corners and sample 0 is
  the mean itself; the mean and spread are refitted to the best sixteenth (stable order: ties
  go to the lower sample index), the spread kept at least 0.05;
* the search stops at the first sample whose score reaches ``d_acc``, after ``rounds`` rounds,
  or when the best score has gained less than :data:`ESCAPE_STALL` m over the last
  :data:`ESCAPE_PATIENCE` rounds (a start with no way out stalls early, one with a narrow way
  out keeps improving); a search ending short of the collision distance by less than
  :data:`ESCAPE_RETRY_GAP` runs again with fresh noise, alternately around its best sequence and
  from the held plan, up to :data:`ESCAPE_TRIES` searches; it returns the best sample (a gain of more than ``SCORE_EPS``
  replaces the best so far).

Two members can diverge only where two scores lie within rounding (about 1e-5 m with float32
observations) of each other at an elite boundary or at the best, as for the restarts.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from uav_pursuit_env.sim.dynamics import action_to_body_xy

from .geometry import cpa, step_min_dist, uav_step

ESCAPE_SEED = 20261222
"""The default seed of the escape search's noise sequence (the same for every UAV and call)."""
ESCAPE_SD0 = 0.5
"""The search's initial spread per command component (normalised units)."""
ESCAPE_SD_MIN = 0.05
"""The smallest spread a refit keeps."""
ESCAPE_PATIENCE = 4
"""Rounds over which the search must gain at least :data:`ESCAPE_STALL` to go on."""
ESCAPE_STALL = 0.01
"""The gain of the best score, m, below which the search stops (over :data:`ESCAPE_PATIENCE` rounds)."""
ESCAPE_TRIES = 8
"""Searches at most: while the best ends within :data:`ESCAPE_RETRY_GAP` short of the collision
distance, the search runs again with fresh noise, alternately refining around its best
sequence (spread :data:`ESCAPE_SD_REFINE`) and starting afresh from the held plan."""
ESCAPE_SD_REFINE = 0.15
"""The initial spread of a refining try."""
ESCAPE_RETRY_GAP = 1.0
"""How far short of the collision distance a search may end and still be tried again, m."""


@njit(cache=True, error_model="numpy", inline="always")
def _uniform(i, seed):  # pragma: no cover - compiled
    """The ``i``-th number of a fixed uniform sequence in ``(0, 1)`` (SplitMix64 of ``i`` and
    ``seed``): a counter-based generator, so every member draws the same numbers."""
    z = np.uint64(i) * np.uint64(0x9E3779B97F4A7C15) + np.uint64(seed)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    z = z ^ (z >> np.uint64(31))
    return (float(z >> np.uint64(11)) + 0.5) * (1.0 / 9007199254740992.0)


@njit(cache=True, error_model="numpy", inline="always")
def escape_noise(i, seed):  # pragma: no cover - compiled
    """The ``i``-th standard-normal draw of the escape search's sequence ``seed`` (Box-Muller
    on two uniforms)."""
    return math.sqrt(-2.0 * math.log(_uniform(2 * i, seed))) * math.cos(2.0 * math.pi * _uniform(2 * i + 1, seed))


def escape_scratch(team: int, samples: int, steps: int, rounds: int) -> tuple:
    """The scratch of :func:`escape_search`: the samples ``seq`` (B, T, M, 2), their scores
    (B,), the mean and spread (T, M, 2), the best sequence (T, M, 2), the team's state and
    next state (M, 9), the round's best scores (B,), the best score after each round."""
    B, T, M = max(samples, 1), max(steps, 1), team
    return (np.zeros((B, T, M, 2)), np.zeros(B), np.zeros((T, M, 2)), np.zeros((T, M, 2)), np.zeros((T, M, 2)),
            np.zeros((M, 9)), np.zeros((M, 9)), np.zeros(B), np.zeros(max(rounds, 1)))


@njit(cache=True, error_model="numpy")
def sequence_score(M, P, V, order, seq, dt, lim, T_h, st, nx, stop):  # pragma: no cover - compiled
    """The score of the joint sequence ``seq`` (T, M, 2) (the UAV of rank ``r`` flies
    ``seq[:, r]``, then straight): the smallest separation within ``T_h``; returns as soon
    as it is below ``stop``. ``st``, ``nx`` (M, 9) are scratch."""
    T = seq.shape[0]
    for a in range(M):
        st[a, 0], st[a, 1], st[a, 2] = P[a, 0], P[a, 1], P[a, 2]
        st[a, 3], st[a, 4], st[a, 5] = V[a, 0], V[a, 1], V[a, 2]
    worst = np.inf
    for t in range(T):
        for r in range(M):
            a = order[r]
            lon, lat = action_to_body_xy(seq[t, r, 0], seq[t, r, 1], lim)
            x, y, z, vx, vy, vz, ux, uy, uz = uav_step(st[a, 0], st[a, 1], st[a, 2], st[a, 3], st[a, 4], st[a, 5],
                                                       lon, lat, 0.0, dt, lim)
            nx[a, 0], nx[a, 1], nx[a, 2], nx[a, 3], nx[a, 4], nx[a, 5] = x, y, z, vx, vy, vz
            st[a, 6], st[a, 7], st[a, 8] = ux, uy, uz
        for a in range(M):
            for b in range(a + 1, M):
                d = step_min_dist(st[b, 0] - st[a, 0], st[b, 1] - st[a, 1], st[b, 2] - st[a, 2],
                                  st[b, 3] - st[a, 3], st[b, 4] - st[a, 4], st[b, 5] - st[a, 5],
                                  0.5 * (st[b, 6] - st[a, 6]), 0.5 * (st[b, 7] - st[a, 7]),
                                  0.5 * (st[b, 8] - st[a, 8]), dt, worst)
                if d < worst:
                    worst = d
                    if worst < stop:
                        return worst
        for a in range(M):
            for c in range(6):
                st[a, c] = nx[a, c]
    rest = max(T_h - T * dt, 0.0)
    for a in range(M):
        for b in range(a + 1, M):
            g, _ = cpa(st[b, 0] - st[a, 0], st[b, 1] - st[a, 1], st[b, 2] - st[a, 2],
                       st[b, 3] - st[a, 3], st[b, 4] - st[a, 4], st[b, 5] - st[a, 5], 0.0, rest)
            if g < worst:
                worst = g
                if worst < stop:
                    return worst
    return worst


@njit(cache=True, error_model="numpy")
def escape_search(M, P, V, dt, lim, T_h, cmds, order, ch_c, ch_k, d_acc, d_lost, score_eps, rounds, seed,
                  es):  # pragma: no cover - compiled
    """The cross-entropy search of the module docstring from the held plan ``ch_c, ch_k``
    (per UAV; ``c < 0``: straight): returns ``(score, rank)`` of the best sequence, left in
    ``es[4]`` (T, M, 2) in rank order, and the deciding UAV's (index 0) rank; at most
    ``rounds`` rounds per try, noise sequence ``seed`` (:func:`escape_noise`); ``es`` is
    :func:`escape_scratch`'s."""
    seq, vals, mu, sd, best_seq, st, nx, top, hist = es
    B, T = seq.shape[0], seq.shape[1]
    rank0 = 0
    for r in range(M):
        if order[r] == 0:
            rank0 = r
    best = -np.inf
    n_corner, n_elite = B // 8, max(1, B // 16)
    for tr in range(ESCAPE_TRIES):
        if tr > 0 and not d_lost - ESCAPE_RETRY_GAP <= best < d_lost:
            break  # found, or too far short to be a near miss
        if tr % 2 == 0:  # from the held plan (a fresh start on the first and every other try)
            for r in range(M):
                a = order[r]
                for t in range(T):
                    on = ch_c[a] >= 0 and t < ch_k[a]
                    mu[t, r, 0] = cmds[ch_c[a], 0] if on else 0.0
                    mu[t, r, 1] = cmds[ch_c[a], 1] if on else 0.0
            sd[:, :M] = ESCAPE_SD0
        else:  # refine around the best sequence so far
            mu[:, :M] = best_seq[:, :M]
            sd[:, :M] = ESCAPE_SD_REFINE
        for rd in range(rounds):
            top[:n_elite] = -np.inf  # the round's best scores so far, descending
            for q in range(B):
                for t in range(T):
                    for r in range(M):
                        for ax in range(2):
                            v = mu[t, r, ax]
                            if q > 0:
                                i = ((((tr * rounds + rd) * B + q) * T + t) * M + r) * 2 + ax
                                v = min(max(v + sd[t, r, ax] * escape_noise(i, seed), -1.0), 1.0)
                                if q < n_corner:
                                    v = 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)
                            seq[q, t, r, ax] = v
                # a sample below the round's n_elite-th best so far can neither be an elite nor
                # the best: its exact score is not needed (the elites are those of an exact sort)
                v = vals[q] = sequence_score(M, P, V, order, seq[q], dt, lim, T_h, st, nx, top[n_elite - 1])
                if v > top[n_elite - 1]:
                    e = n_elite - 1
                    while e > 0 and top[e - 1] < v:
                        top[e] = top[e - 1]
                        e -= 1
                    top[e] = v
                if v > best + score_eps:
                    best = v
                    best_seq[:, :M] = seq[q, :, :M]
                    if best >= d_acc:
                        return best, rank0
            hist[rd] = best
            if rd >= ESCAPE_PATIENCE and best - hist[rd - ESCAPE_PATIENCE] < ESCAPE_STALL:
                break
            idx = np.argsort(-vals, kind="mergesort")  # stable: ties go to the lower sample index
            for t in range(T):
                for r in range(M):
                    for ax in range(2):
                        m = 0.0
                        for e in range(n_elite):
                            m += seq[idx[e], t, r, ax]
                        m /= n_elite
                        s2 = 0.0
                        for e in range(n_elite):
                            s2 += (seq[idx[e], t, r, ax] - m) ** 2
                        mu[t, r, ax] = m
                        sd[t, r, ax] = max(np.sqrt(s2 / n_elite), ESCAPE_SD_MIN)
    return best, rank0
