"""The compiled step of the batched core: one numba function per phase, fused per env.

:func:`step_kernel` runs, for each env while its state is in cache, the phases

1. :func:`commands`: normalised actions -> acceleration box -> feasible set
   (:mod:`.dynamics`), body -> global frame;
2. :func:`evader_velocity`: the target's velocity for the step (``worst_case``: the closed
   form :func:`.tracking.worst_case_velocity_xy` of the UAVs' commands; otherwise the
   velocity the registered evader function returned, see :mod:`.registry`);
3. :func:`tracking_cost`: the exact integral of the squared target distance over the step
   (eq. 1), accumulated into the metric;
4. :func:`separation`: pairwise end-of-step distances and the exact in-step minimum
   separation, minimum-separation and collision metrics;
5. :func:`rewards`: tracking term, separation penalty and collision penalty;
6. :func:`integrate`: the exact zero-order-hold step (:mod:`.dynamics`), the target at
   constant velocity;
7. :func:`.observation.write_observation`: the observations of the new state.

The config's scalars reach the kernel packed in one float64 vector, :func:`step_params`,
indexed by the named ``PRM_*`` constants (module-level ints are compile-time constants in
numba), the UAV limits in :func:`.dynamics.limits`; so no two scalars can be swapped
by position.

Speed: the phases are inlined into the drivers (``inline="always"``), and the drivers are
compiled without numba's reference counting (``_nrt=False``; they allocate nothing, the
caller passes the scratch of :func:`step_scratch`). Otherwise every phase would
increment and decrement the reference counts of its array arguments once per env: with
them the 1024-env × 5-UAV core ran at about 0.72 of the speed of the monolithic kernel
(same-process comparison, median of 7), without them at parity.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numba import njit

from .closest import closest_approach_sq
from .dynamics import action_to_body_xy, integrate_xy, project_body_xy, rotate_to_global_xy
from .observation import write_observation
from .registry import EVADER_WORST_CASE
from .tracking import predicted_offsets_xy, worst_case_velocity_xy

if TYPE_CHECKING:  # pragma: no cover
    from .config import UAVPursuitConfig

# --- the parameter vector (step_params) ----------------------------------------------------
PRM_DT = 0  # simulation step, s
PRM_HORIZON_DT = 1  # the worst-case cost's controller interval, s
PRM_W_MAX = 2  # target speed limit, m/s
PRM_REWARD_SCALE2 = 3  # reward_distance_scale ** 2, m^2
PRM_SAFETY = 4  # safety_distance, m
PRM_SEP_PENALTY = 5
PRM_COLLISION_PENALTY = 6
PRM_COLLISION_DISTANCE = 7  # m
PRM_POS_SCALE = 8  # obs_pos_scale, m
PRM_VEL_SCALE = 9  # obs_vel_scale, m/s
PRM_SENSING_RANGE = 10  # m (inf: unlimited)
N_PRM = 11

# --- numerics ------------------------------------------------------------------------------
NOT_CHECKED = np.inf
"""In-step minimum separation recorded for a pair that the lower bound
``|d(t)| >= |A| - |B| t - |C| t^2`` shows to stay beyond every threshold (no penalty)."""


def step_params(cfg: UAVPursuitConfig) -> np.ndarray:
    """The config's scalars as the kernel's float64 parameter vector (``PRM_*`` indices)."""
    p = np.empty(N_PRM, dtype=np.float64)
    p[PRM_DT] = cfg.dt
    p[PRM_HORIZON_DT] = cfg.horizon_dt
    p[PRM_W_MAX] = cfg.w_max
    p[PRM_REWARD_SCALE2] = cfg.reward_distance_scale**2
    p[PRM_SAFETY] = cfg.safety_distance
    p[PRM_SEP_PENALTY] = cfg.sep_penalty
    p[PRM_COLLISION_PENALTY] = cfg.collision_penalty
    p[PRM_COLLISION_DISTANCE] = cfg.collision_distance
    p[PRM_POS_SCALE] = cfg.obs_pos_scale
    p[PRM_VEL_SCALE] = cfg.obs_vel_scale
    p[PRM_SENSING_RANGE] = cfg.sensing_range
    return p


def step_scratch(n_uavs: int) -> tuple[np.ndarray, np.ndarray]:
    """Scratch for the drivers: floats ``(3 + N, N)`` (rows: ``ux``, ``uy``, the step's
    tracking cost, then the ``(N, N)`` in-step minimum separations) and ints ``(2, N)``
    (rows: neighbour order, collision flags). Overwritten by every call."""
    return np.zeros((3 + n_uavs, n_uavs)), np.zeros((2, n_uavs), dtype=np.int64)


def separation_taus(cfg: UAVPursuitConfig) -> np.ndarray:
    """The instants inside a step (and its end) where the separation is sampled."""
    return cfg.dt * np.arange(1, cfg.separation_substeps + 2) / (cfg.separation_substeps + 1)


# ------------------------------------------------------------------------------------------
# phases (env e)
# ------------------------------------------------------------------------------------------
@njit(cache=True, error_model="numpy", inline="always")
def commands(e, vel, actions, prm, lim, ux, uy, clip, clip_total, accel):  # pragma: no cover - compiled
    """Phase 1: the applied global accelerations ``(ux, uy)`` (N,) and the clip metrics."""
    dt = prm[PRM_DT]
    for i in range(vel.shape[1]):
        vx, vy = vel[e, i, 0], vel[e, i, 1]
        s = math.sqrt(vx * vx + vy * vy)
        inv = 1.0 / s
        c, sn = vx * inv, vy * inv
        rl, rt = action_to_body_xy(actions[e, i, 0], actions[e, i, 1], lim)
        pl, pt = project_body_xy(rl, rt, s, dt, lim)
        cl = math.sqrt((pl - rl) ** 2 + (pt - rt) ** 2)
        clip[e, i] = cl
        clip_total[e, i] += cl
        ux[i], uy[i] = rotate_to_global_xy(pl, pt, c, sn)
        accel[e, i, 0], accel[e, i, 1] = ux[i], uy[i]


@njit(cache=True, error_model="numpy", inline="always")
def evader_velocity(e, pos, vel, tpos, ux, uy, w_given, evader_mode, prm):  # pragma: no cover - compiled
    """Phase 2: the target's velocity ``(wx, wy)``. ``EVADER_WORST_CASE``: maximise the sum
    of the UAVs' worst-case costs given their commands; otherwise ``w_given[e]``."""
    if evader_mode == EVADER_WORST_CASE:
        sx, sy = 0.0, 0.0
        for i in range(pos.shape[1]):
            ax, ay, bx, by = predicted_offsets_xy(
                ux[i], uy[i], pos[e, i, 0], pos[e, i, 1], vel[e, i, 0], vel[e, i, 1],
                tpos[e, 0], tpos[e, 1], prm[PRM_HORIZON_DT],
            )
            sx += ax + bx
            sy += ay + by
        return worst_case_velocity_xy(sx, sy, prm[PRM_W_MAX])
    return w_given[e, 0], w_given[e, 1]


@njit(cache=True, error_model="numpy", inline="always")
def cost_coefficients(dt):  # pragma: no cover - compiled
    """``(dt, dt^2, dt^3/3, dt^4/2, dt^5/5)``: the integrals over the step of the powers
    of ``t`` in ``|d(t)|^2`` (computed once per call of the driver)."""
    return dt, dt * dt, dt**3 / 3.0, dt**4 / 2.0, dt**5 / 5.0


@njit(cache=True, error_model="numpy", inline="always")
def tracking_cost(e, pos, vel, tpos, ux, uy, wx, wy, coef, cost, step_cost):  # pragma: no cover - compiled
    """Phase 3: ``step_cost[i]`` = the exact integral over the step of ``|d(t)|^2`` with
    ``d(t) = A + B t + C t^2`` (eq. 1), added to the ``cost`` metric; ``coef``:
    :func:`cost_coefficients`."""
    dt, d2c, d3c, d4c, d5c = coef
    for i in range(pos.shape[1]):
        Ax, Ay = pos[e, i, 0] - tpos[e, 0], pos[e, i, 1] - tpos[e, 1]
        Bx, By = vel[e, i, 0] - wx, vel[e, i, 1] - wy
        Cx, Cy = 0.5 * ux[i], 0.5 * uy[i]
        sc = (
            (Ax * Ax + Ay * Ay) * dt
            + (Ax * Bx + Ay * By) * d2c
            + (Bx * Bx + By * By + 2.0 * (Ax * Cx + Ay * Cy)) * d3c
            + (Bx * Cx + By * Cy) * d4c
            + (Cx * Cx + Cy * Cy) * d5c
        )
        cost[e, i] += sc
        step_cost[i] = sc


@njit(cache=True, error_model="numpy", inline="always")
def separation(e, pos, vel, ux, uy, taus, prm, min_sep, dist, pair_min, hit):  # pragma: no cover - compiled
    """Phase 4: for each pair ``i < j``, the end-of-step distance into ``dist[e]`` and the
    exact in-step minimum into ``pair_min[i, j]`` (``NOT_CHECKED`` where it cannot matter);
    updates ``min_sep[e]``, sets ``hit[i]`` (N,) to 1 for UAVs in a collision, else 0;
    returns the number of colliding pairs."""
    N = pos.shape[1]
    dt = prm[PRM_DT]
    safety, collision_distance = prm[PRM_SAFETY], prm[PRM_COLLISION_DISTANCE]
    d2c = dt * dt
    n_hit = 0
    for i in range(N):
        hit[i] = 0
    for i in range(N):
        for j in range(i + 1, N):
            pair_min[i, j] = NOT_CHECKED
            # d(t) = A + B t + C t^2, |d(t)|^2 = c0 + c1 t + c2 t^2 + c3 t^3 + c4 t^4
            Ax, Ay = pos[e, j, 0] - pos[e, i, 0], pos[e, j, 1] - pos[e, i, 1]
            Bx, By = vel[e, j, 0] - vel[e, i, 0], vel[e, j, 1] - vel[e, i, 1]
            Cx, Cy = 0.5 * (ux[j] - ux[i]), 0.5 * (uy[j] - uy[i])
            c0 = Ax * Ax + Ay * Ay
            c1 = 2.0 * (Ax * Bx + Ay * By)
            c2 = Bx * Bx + By * By + 2.0 * (Ax * Cx + Ay * Cy)
            c3 = 2.0 * (Bx * Cx + By * Cy)
            c4 = Cx * Cx + Cy * Cy
            d2 = max(c0 + dt * (c1 + dt * (c2 + dt * (c3 + dt * c4))), 0.0)  # at the end
            dend = math.sqrt(d2)
            dist[e, i, j] = dend
            dist[e, j, i] = dend
            # |d(t)| >= |A| - |B| t - |C| t^2, so |d(t)|^2 >= c0/2 - (|B| t + |C| t^2)^2 >=
            # c0/2 - reach2: if that stays above every threshold that uses the in-step
            # minimum, the substeps cannot change anything.
            thr = max(min_sep[e], safety, collision_distance)
            reach2 = 2.0 * ((Bx * Bx + By * By) * d2c + c4 * d2c * d2c)
            if c0 > 2.0 * (thr * thr + reach2):
                continue
            # the exact minimum over the step (roots of the cubic derivative, closest.py)
            lo = max(closest_approach_sq(Ax, Ay, Bx, By, Cx, Cy, dt), 0.0)
            dmin = math.sqrt(lo)
            pair_min[i, j] = dmin
            if dmin < min_sep[e]:
                min_sep[e] = dmin
            if dmin < collision_distance:
                n_hit += 1
                hit[i] = 1
                hit[j] = 1
    return n_hit


@njit(cache=True, error_model="numpy", inline="always")
def rewards(e, step_cost, pair_min, hit, prm, out, target_reward):  # pragma: no cover - compiled
    """Phase 5: ``out[e, i] = -step_cost / (dt scale^2)`` minus ``sep_penalty (1 - d_ij /
    safety)^2`` per close neighbour minus ``collision_penalty`` if in a collision; the
    target's reward is the mean tracking term with a plus sign."""
    N = step_cost.shape[0]
    r_scale = 1.0 / (prm[PRM_DT] * prm[PRM_REWARD_SCALE2])
    safety, sep_penalty = prm[PRM_SAFETY], prm[PRM_SEP_PENALTY]
    tr = 0.0
    for i in range(N):
        out[e, i] = -step_cost[i] * r_scale
        tr += step_cost[i] * r_scale
    target_reward[e] = tr * (1.0 / N)
    if safety > 0.0:
        inv_safety = 1.0 / safety
        for i in range(N):
            for j in range(i + 1, N):
                if pair_min[i, j] == NOT_CHECKED:
                    continue
                p = max(1.0 - pair_min[i, j] * inv_safety, 0.0)
                out[e, i] -= sep_penalty * p * p
                out[e, j] -= sep_penalty * p * p
    for i in range(N):
        if hit[i] != 0:
            out[e, i] -= prm[PRM_COLLISION_PENALTY]


@njit(cache=True, error_model="numpy", inline="always")
def integrate(e, pos, vel, tpos, tvel, ux, uy, wx, wy, prm, lim):  # pragma: no cover - compiled
    """Phase 6: the exact zero-order-hold step of every UAV; the target moves at ``w``."""
    dt = prm[PRM_DT]
    for i in range(pos.shape[1]):
        pos[e, i, 0], pos[e, i, 1], vel[e, i, 0], vel[e, i, 1] = integrate_xy(
            pos[e, i, 0], pos[e, i, 1], vel[e, i, 0], vel[e, i, 1], ux[i], uy[i], dt, lim
        )
    tpos[e, 0] += dt * wx
    tpos[e, 1] += dt * wy
    tvel[e, 0], tvel[e, 1] = wx, wy


# ------------------------------------------------------------------------------------------
# drivers (no reference counting: see the module docstring)
# ------------------------------------------------------------------------------------------
@njit(cache=True, error_model="numpy", _nrt=False)
def step_kernel(
    pos, vel, tpos, tvel, actions, w_given, evader_mode, prm, lim, taus, K,
    cost, min_sep, collisions, clip, clip_total, accel, dist, rew, target_reward, collided, uav_hit, obs,
    fscratch, iscratch,
):  # pragma: no cover - compiled
    """One step of every env: state ``pos, vel (E, N, 2)``, ``tpos, tvel (E, 2)`` and the
    metrics are updated in place; ``rew (E, N)``, ``target_reward (E,)``, ``collided (E,)``,
    ``uav_hit (E, N)`` (1 for a UAV within ``collision_distance`` of another at some instant
    of the step, the flag the collision penalty uses, else 0) and ``obs (E, N, D)`` are
    written; ``fscratch``, ``iscratch``: :func:`step_scratch`."""
    E = pos.shape[0]
    ux, uy, step_cost, pair_min = fscratch[0], fscratch[1], fscratch[2], fscratch[3:]
    order, hit = iscratch[0], iscratch[1]
    inv_pos, inv_vel = 1.0 / prm[PRM_POS_SCALE], 1.0 / prm[PRM_VEL_SCALE]
    coef = cost_coefficients(prm[PRM_DT])
    for e in range(E):
        commands(e, vel, actions, prm, lim, ux, uy, clip, clip_total, accel)
        wx, wy = evader_velocity(e, pos, vel, tpos, ux, uy, w_given, evader_mode, prm)
        tracking_cost(e, pos, vel, tpos, ux, uy, wx, wy, coef, cost, step_cost)
        n_hit = separation(e, pos, vel, ux, uy, taus, prm, min_sep, dist, pair_min, hit)
        collisions[e] += n_hit
        collided[e] = n_hit > 0
        rewards(e, step_cost, pair_min, hit, prm, rew, target_reward)
        for i in range(hit.shape[0]):
            uav_hit[e, i] = hit[i]
        integrate(e, pos, vel, tpos, tvel, ux, uy, wx, wy, prm, lim)
        write_observation(e, pos, vel, tpos, tvel, dist, K, inv_pos, inv_vel, prm[PRM_SENSING_RANGE], order, obs)


@njit(cache=True, error_model="numpy", _nrt=False)
def observe_kernel(pos, vel, tpos, tvel, dist, K, prm, iscratch, out):  # pragma: no cover - compiled
    """The observations of the current state of every env into ``out (E, N, D)``."""
    order = iscratch[0]
    inv_pos, inv_vel = 1.0 / prm[PRM_POS_SCALE], 1.0 / prm[PRM_VEL_SCALE]
    for e in range(pos.shape[0]):
        write_observation(e, pos, vel, tpos, tvel, dist, K, inv_pos, inv_vel, prm[PRM_SENSING_RANGE], order, out)
