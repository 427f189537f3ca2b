"""Batched simulator: ``E`` envs × ``N`` UAVs stepped as arrays.

This is where the speed comes from: state lives in preallocated arrays of shape
``(E, N, 2)`` (UAVs) and ``(E, 2)`` (target); every step is a fixed number of NumPy
calls whatever ``E`` and ``N`` are, with no Python loop over envs or UAVs. The physics
is :mod:`uav_pursuit_env.dynamics`, the cost is :mod:`uav_pursuit_env.tracking`; this
module only wires them together. :mod:`.env` (PettingZoo, ``E = 1``) and
:mod:`.vector` (SB3 VecEnv) are thin adapters over :class:`UAVPursuitCore`.

Observation layout (per UAV ``i``, float32, everything in UAV ``i``'s body frame
unless stated; ``P = obs_pos_scale``, ``V = obs_vel_scale``, ``K = min(k_neighbors, N-1)``):

=============  =====================================================================
index          content
=============  =====================================================================
0:2            target position relative to the UAV, ``R_i (z - y_i) / P``
2:4            target velocity relative to the UAV, ``R_i (w - v_i) / V``
4              own airspeed ``|v_i| / V``
5:7            own heading ``(cos phi_i, sin phi_i)`` in the global frame
7+5j : 9+5j    j-th nearest other UAV's relative position ``R_i (y_j - y_i) / P``
9+5j : 11+5j   its relative velocity ``R_i (v_j - v_i) / V``
11+5j          mask: 1 for a neighbour within ``sensing_range``, else 0 and the slot is 0
=============  =====================================================================

``R_i`` rotates global vectors into UAV ``i``'s body frame (x along its velocity).
Neighbours are sorted by distance at the end of the step; ties keep index order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from . import dynamics as dyn
from .config import UAVPursuitConfig
from .dynamics import (
    action_to_body_xy,
    integrate_xy,
    project_body_xy,
    rotate_to_body_xy,
    rotate_to_global_xy,
)
from .tracking import predicted_offsets_xy

OWN_DIM = 7
NEIGHBOR_DIM = 5


def obs_dim(cfg: UAVPursuitConfig) -> int:
    """Length of one UAV's observation vector."""
    return OWN_DIM + NEIGHBOR_DIM * cfg.k


def target_obs_dim(cfg: UAVPursuitConfig) -> int:
    """Length of the ``target`` agent's observation (``evader="agent"``).

    Layout (global frame): own velocity ``w / V`` (2), then for each UAV in index order
    its position relative to the target ``(y_j - z) / P`` (2) and velocity ``v_j / V`` (2).
    """
    return 2 + 4 * cfg.n_uavs


def state_dim(cfg: UAVPursuitConfig) -> int:
    """Length of the global state: UAV positions, velocities, target pos/vel, time."""
    return 4 * cfg.n_uavs + 5


# ------------------------------------------------------------------------------------------
# fused kernels (numba): one pass over envs and UAVs, calling the dynamics' own functions
# ------------------------------------------------------------------------------------------
@njit(cache=True, error_model="numpy")
def _step_kernel(
    pos, vel, tpos, tvel, actions, w_given, worst_case, dt, horizon_dt, w_max, lim, taus,
    reward_scale2, safety, sep_penalty, collision_penalty, collision_distance,
    cost, min_sep, collisions, clip, clip_total, accel, dist, rewards, target_reward, collided,
    K, P, V, sensing_range, obs,
):  # pragma: no cover - compiled
    E, N = pos.shape[0], pos.shape[1]
    ux = np.empty(N)
    uy = np.empty(N)
    hit = np.zeros(N, dtype=np.bool_)
    S = taus.shape[0]
    order = np.empty(N, dtype=np.int64)
    iP, iV = 1.0 / P, 1.0 / V
    r_scale = 1.0 / (dt * reward_scale2)
    inv_safety = 1.0 / safety if safety > 0.0 else 0.0
    d2c, d3c, d4c, d5c = dt * dt, dt**3 / 3.0, dt**4 / 2.0, dt**5 / 5.0
    for e in range(E):
        # 1. commands: action -> box -> feasible set (dynamics), body -> global
        for i in range(N):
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
        # 2. the target's velocity (worst case: maximise the sum of the UAVs' costs)
        if worst_case:
            sx, sy = 0.0, 0.0
            for i in range(N):
                ax, ay, bx, by = predicted_offsets_xy(
                    ux[i], uy[i], pos[e, i, 0], pos[e, i, 1], vel[e, i, 0], vel[e, i, 1],
                    tpos[e, 0], tpos[e, 1], horizon_dt,
                )
                sx += ax + bx
                sy += ay + by
            n = math.sqrt(sx * sx + sy * sy)
            if n > 1e-12:
                wx, wy = w_max * sx / n, w_max * sy / n
            else:
                wx, wy = w_max, 0.0
        else:
            wx, wy = w_given[e, 0], w_given[e, 1]
        # 3. exact integral of |d(t)|^2 with d(t) = A + B t + C t^2 (eq. 1)
        tr = 0.0
        for i in range(N):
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
            rewards[e, i] = -sc * r_scale
            tr += sc * r_scale
            hit[i] = False
        target_reward[e] = tr * (1.0 / N)
        # 4. pairwise separation at the substeps (quartic in t), penalties, collisions
        n_hit = 0
        for i in range(N):
            for j in range(i + 1, N):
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
                # |d(t)| >= |A| - |B| t - |C| t^2: if even that stays above every threshold
                # that uses the in-step minimum, the substeps cannot change anything.
                thr = max(min_sep[e], safety, collision_distance)
                reach2 = 2.0 * ((Bx * Bx + By * By) * d2c + c4 * d2c * d2c)
                if c0 > 2.0 * (thr * thr + reach2):
                    continue
                lo = min(c0, d2)
                t_lo = 0.0 if c0 <= d2 else dt
                for k in range(S - 1):
                    t = taus[k]
                    f = c0 + t * (c1 + t * (c2 + t * (c3 + t * c4)))
                    if f < lo:
                        lo, t_lo = f, t
                # refine: Newton on d/dt |d(t)|^2 inside the bracket around the best sample,
                # so a pass between two samples is not missed (exact to rounding)
                h = dt / S
                a, b = max(t_lo - h, 0.0), min(t_lo + h, dt)
                t = t_lo
                for _ in range(4):
                    g = c1 + t * (2.0 * c2 + t * (3.0 * c3 + t * 4.0 * c4))
                    gg = 2.0 * c2 + t * (6.0 * c3 + t * 12.0 * c4)
                    if gg <= 0.0:
                        break
                    t = min(max(t - g / gg, a), b)
                f = c0 + t * (c1 + t * (c2 + t * (c3 + t * c4)))
                lo = max(min(lo, f), 0.0)
                dmin = math.sqrt(lo)
                if dmin < min_sep[e]:
                    min_sep[e] = dmin
                if safety > 0.0:
                    p = max(1.0 - dmin * inv_safety, 0.0)
                    rewards[e, i] -= sep_penalty * p * p
                    rewards[e, j] -= sep_penalty * p * p
                if dmin < collision_distance:
                    n_hit += 1
                    hit[i] = True
                    hit[j] = True
        for i in range(N):
            if hit[i]:
                rewards[e, i] -= collision_penalty
        collisions[e] += n_hit
        collided[e] = n_hit > 0
        # 5. exact zero-order-hold integration (dynamics)
        for i in range(N):
            pos[e, i, 0], pos[e, i, 1], vel[e, i, 0], vel[e, i, 1] = integrate_xy(
                pos[e, i, 0], pos[e, i, 1], vel[e, i, 0], vel[e, i, 1], ux[i], uy[i], dt, lim
            )
        tpos[e, 0] += dt * wx
        tpos[e, 1] += dt * wy
        tvel[e, 0], tvel[e, 1] = wx, wy
        # 6. observations of the new state, while this env is still in cache
        _observe_env(e, pos, vel, tpos, tvel, dist, K, iP, iV, sensing_range, order, obs)


@njit(cache=True, error_model="numpy")
def _observe_env(e, pos, vel, tpos, tvel, dist, K, iP, iV, sensing_range, order, out):  # pragma: no cover
    """Write env ``e``'s observations (layout in the module docstring) into ``out[e]``."""
    N = pos.shape[1]
    for i in range(N):
        vx, vy = vel[e, i, 0], vel[e, i, 1]
        s = math.sqrt(vx * vx + vy * vy)
        inv = 1.0 / s
        c, sn = vx * inv, vy * inv
        bx, by = rotate_to_body_xy(tpos[e, 0] - pos[e, i, 0], tpos[e, 1] - pos[e, i, 1], c, sn)
        out[e, i, 0], out[e, i, 1] = bx * iP, by * iP
        bx, by = rotate_to_body_xy(tvel[e, 0] - vx, tvel[e, 1] - vy, c, sn)
        out[e, i, 2], out[e, i, 3] = bx * iV, by * iV
        out[e, i, 4] = s * iV
        out[e, i, 5], out[e, i, 6] = c, sn
        if K > 0:
            # stable insertion sort of the others by distance (self is +inf: last)
            for j in range(N):
                m = j
                while m > 0 and dist[e, i, order[m - 1]] > dist[e, i, j]:
                    order[m] = order[m - 1]
                    m -= 1
                order[m] = j
            for k in range(K):
                j = order[k]
                o = 7 + 5 * k
                if dist[e, i, j] > sensing_range:  # padding: all zeros, mask 0
                    for m in range(5):
                        out[e, i, o + m] = 0.0
                    continue
                bx, by = rotate_to_body_xy(pos[e, j, 0] - pos[e, i, 0], pos[e, j, 1] - pos[e, i, 1], c, sn)
                out[e, i, o], out[e, i, o + 1] = bx * iP, by * iP
                bx, by = rotate_to_body_xy(vel[e, j, 0] - vx, vel[e, j, 1] - vy, c, sn)
                out[e, i, o + 2], out[e, i, o + 3] = bx * iV, by * iV
                out[e, i, o + 4] = 1.0


@njit(cache=True, error_model="numpy")
def _observe_kernel(pos, vel, tpos, tvel, dist, K, P, V, sensing_range, out):  # pragma: no cover - compiled
    order = np.empty(pos.shape[1], dtype=np.int64)
    for e in range(pos.shape[0]):
        _observe_env(e, pos, vel, tpos, tvel, dist, K, 1.0 / P, 1.0 / V, sensing_range, order, out)


@dataclass
class StepResult:
    obs: np.ndarray  # (E, N, D) float32
    rewards: np.ndarray  # (E, N) float64
    terminated: np.ndarray  # (E,) bool
    truncated: np.ndarray  # (E,) bool
    target_reward: np.ndarray  # (E,) float64, the target agent's reward


class UAVPursuitCore:
    """``num_envs`` independent episodes of ``config.n_uavs`` UAVs and one target.

    ``rng`` (a ``numpy.random.Generator``) is the only source of randomness; reseed with
    :meth:`seed`. Inputs are validated before any state changes.
    """

    def __init__(self, config: UAVPursuitConfig | None = None, num_envs: int = 1, seed=None):
        if not isinstance(num_envs, int | np.integer) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive int, got {num_envs!r}")
        self.cfg = cfg = config if config is not None else UAVPursuitConfig()
        self.E, self.N, self.K = int(num_envs), cfg.n_uavs, cfg.k
        E, N = self.E, self.N
        self.rng = np.random.default_rng(seed)
        self.obs_dim = obs_dim(cfg)
        self.pos = np.zeros((E, N, 2))
        self.vel = np.zeros((E, N, 2))
        self.tpos = np.zeros((E, 2))
        self.tvel = np.zeros((E, 2))
        self.steps = np.zeros(E, dtype=np.int64)
        # metrics (independent of the reward)
        self.cost = np.zeros((E, N))  # integral of |y - z|^2 dt (eq. 1), m^2 s
        self.min_sep = np.full(E, np.inf)  # minimum inter-UAV separation so far, m
        self.collisions = np.zeros(E, dtype=np.int64)  # pair-steps below collision_distance
        self.clip = np.zeros((E, N))  # this step's |applied - requested| (body, m/s^2)
        self.clip_total = np.zeros((E, N))
        self.accel = np.zeros((E, N, 2))  # applied acceleration, global frame
        self._iu = np.triu_indices(N, 1)
        self._taus = cfg.dt * np.arange(1, cfg.separation_substeps + 2) / (cfg.separation_substeps + 1)
        self._dist = np.full((E, N, N), np.inf)  # end-of-step pairwise distances
        self._lim = dyn.limits(cfg)
        self._w_zero = np.zeros((E, 2))
        self.reset()

    # ---------------------------------------------------------------------------- seeding
    def seed(self, seed=None) -> None:
        self.rng = np.random.default_rng(seed)

    # ---------------------------------------------------------------------------- reset
    def _all(self, mask) -> np.ndarray:
        if mask is None:
            return np.ones(self.E, dtype=bool)
        m = np.asarray(mask, dtype=bool)
        if m.shape != (self.E,):
            raise ValueError(f"reset mask must have shape ({self.E},), got {m.shape}")
        return m

    def check_state(self, state: dict) -> dict:
        """Validate an explicit initial state for every env; return it as float arrays.

        Keys: ``uav_pos`` and ``uav_vel`` of shape ``(N, 2)`` or ``(E, N, 2)``,
        ``target_pos`` of shape ``(2,)`` or ``(E, 2)``, optional ``target_vel``.
        """
        cfg, E, N = self.cfg, self.E, self.N
        known = {"uav_pos", "uav_vel", "target_pos", "target_vel"}
        if not isinstance(state, dict) or not {"uav_pos", "uav_vel", "target_pos"} <= set(state):
            raise ValueError("state needs keys 'uav_pos', 'uav_vel', 'target_pos'")
        if set(state) - known:
            raise ValueError(f"unknown state keys {sorted(set(state) - known)}; valid: {sorted(known)}")
        out = {}
        for key, shape in (("uav_pos", (N, 2)), ("uav_vel", (N, 2)), ("target_pos", (2,)), ("target_vel", (2,))):
            val = np.asarray(state.get(key, np.zeros(2)), dtype=np.float64)
            if val.shape == shape:
                val = np.broadcast_to(val, (E, *shape))
            if val.shape != (E, *shape):
                raise ValueError(f"state[{key!r}] must have shape {shape} or {(E, *shape)}, got {val.shape}")
            if not np.all(np.isfinite(val)):
                raise ValueError(f"state[{key!r}] must be finite")
            out[key] = val
        s = np.linalg.norm(out["uav_vel"], axis=-1)
        tol = dyn.SPEED_RTOL * cfg.v_max
        if np.any(s < cfg.v_min - tol) or np.any(s > cfg.v_max + tol):
            raise ValueError(f"state['uav_vel'] speeds must lie in [v_min, v_max] = [{cfg.v_min}, {cfg.v_max}]")
        if np.any(np.linalg.norm(out["target_vel"], axis=-1) > cfg.w_max * (1 + 1e-9)):
            raise ValueError(f"state['target_vel'] speed must be <= w_max = {cfg.w_max}")
        return out

    def sample_scenario(self, n: int) -> dict:
        """Draw ``n`` initial states of ``config.scenario`` from ``self.rng``."""
        cfg, N, rng = self.cfg, self.N, self.rng
        if cfg.scenario == "random":
            pos = rng.uniform(-cfg.uav_spawn_half_width, cfg.uav_spawn_half_width, (n, N, 2))
            phi = rng.uniform(0.0, 2 * np.pi, (n, N))
            tpos = rng.uniform(-cfg.target_spawn_half_width, cfg.target_spawn_half_width, (n, 2))
        elif cfg.scenario == "head_on":
            half = 0.5 * cfg.head_on_distance
            pos = np.broadcast_to(np.array([[-half, 0.0], [half, 0.0]]), (n, 2, 2)).copy()
            phi = np.broadcast_to(np.array([0.0, np.pi]), (n, 2)).copy()
            tpos = np.zeros((n, 2))
        else:  # ring
            ang = 2 * np.pi * np.arange(N) / N + rng.uniform(0.0, 2 * np.pi, (n, 1))
            pos = cfg.ring_radius * np.stack((np.cos(ang), np.sin(ang)), axis=-1)
            phi = ang + np.pi
            tpos = np.zeros((n, 2))
        vel = cfg.init_speed * np.stack((np.cos(phi), np.sin(phi)), axis=-1)
        return {"uav_pos": pos, "uav_vel": vel, "target_pos": tpos, "target_vel": np.zeros((n, 2))}

    def reset(self, mask=None, state: dict | None = None) -> np.ndarray:
        """Start new episodes where ``mask`` is true (all by default); return all obs."""
        m = self._all(mask)
        if state is not None:
            st = {k: v[m] for k, v in self.check_state(state).items()}
        else:
            st = self.sample_scenario(int(m.sum()))
        self.pos[m], self.vel[m] = st["uav_pos"], st["uav_vel"]
        self.tpos[m], self.tvel[m] = st["target_pos"], st["target_vel"]
        self.steps[m] = 0
        self.cost[m] = 0.0
        self.collisions[m] = 0
        self.clip[m] = 0.0
        self.clip_total[m] = 0.0
        self.accel[m] = 0.0
        self._update_dist()
        if self.N > 1:
            i, j = self._iu
            self.min_sep[m] = self._dist[m][:, i, j].min(axis=-1)
        else:
            self.min_sep[m] = np.inf
        return self.observe()

    # ---------------------------------------------------------------------------- helpers
    def _update_dist(self) -> None:
        """Refresh the (E, N, N) pairwise distance matrix (diagonal = inf)."""
        if self.N == 1:
            return
        i, j = self._iu
        dp = self.pos[:, j] - self.pos[:, i]
        d = np.sqrt((dp * dp).sum(-1))
        self._dist[:, i, j] = d
        self._dist[:, j, i] = d

    def check_actions(self, actions) -> np.ndarray:
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != (self.E, self.N, 2):
            raise ValueError(f"actions must have shape {(self.E, self.N, 2)}, got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError("actions must be finite (got NaN or inf)")
        return a

    def check_target_actions(self, target_actions) -> np.ndarray:
        if target_actions is None:
            raise ValueError("evader='agent' needs target actions of shape (E, 2)")
        a = np.asarray(target_actions, dtype=np.float64)
        if a.shape != (self.E, 2):
            raise ValueError(f"target actions must have shape {(self.E, 2)}, got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError("target actions must be finite (got NaN or inf)")
        return a

    def target_velocity(self, target_actions=None) -> np.ndarray:
        """The target's velocity for this step in the modes that do not depend on the
        UAVs' commands (``worst_case`` is computed inside the step kernel)."""
        cfg = self.cfg
        mode = cfg.evader
        if mode == "random_heading":
            th = self.rng.uniform(0.0, 2 * np.pi, self.E)
            return cfg.w_max * np.stack((np.cos(th), np.sin(th)), axis=-1)
        if mode == "stationary_then_dash":
            dash = (self.steps >= cfg.max_cycles // 2)[:, None]
            return np.where(dash, np.array([cfg.w_max, 0.0]), 0.0)
        if mode == "agent":  # unit-disc action scaled by w_max
            a = target_actions
            n = np.sqrt((a * a).sum(-1, keepdims=True))
            return cfg.w_max * a / np.maximum(n, 1.0)
        return np.zeros((self.E, 2))  # stationary

    # ---------------------------------------------------------------------------- step
    def step(self, actions, target_actions=None) -> StepResult:
        """Advance every env by ``dt``. ``actions``: (E, N, 2) normalised body commands.

        Out-of-range actions are clipped to ``[-1, 1]`` (Box semantics), mapped to the
        acceleration box and projected onto the feasible set. NaN/inf or a wrong shape
        raise ``ValueError`` before anything changes. Finished envs are not reset here.
        """
        cfg = self.cfg
        a = self.check_actions(actions)
        ta = self.check_target_actions(target_actions) if cfg.evader == "agent" else None
        worst = cfg.evader == "worst_case"
        w_given = self._w_zero if worst else self.target_velocity(ta)
        rewards = np.empty((self.E, self.N))
        target_reward = np.empty(self.E)
        collided = np.zeros(self.E, dtype=bool)
        obs = np.empty((self.E, self.N, self.obs_dim), dtype=np.float32)
        _step_kernel(
            self.pos, self.vel, self.tpos, self.tvel, a, w_given, worst, cfg.dt, cfg.horizon_dt,
            cfg.w_max, self._lim, self._taus, cfg.reward_distance_scale**2, cfg.safety_distance,
            cfg.sep_penalty, cfg.collision_penalty, cfg.collision_distance, self.cost,
            self.min_sep, self.collisions, self.clip, self.clip_total, self.accel, self._dist,
            rewards, target_reward, collided, self.K, cfg.obs_pos_scale, cfg.obs_vel_scale,
            cfg.sensing_range, obs,
        )
        self.steps += 1
        terminated = collided & cfg.terminate_on_collision
        truncated = (self.steps >= cfg.max_cycles) & ~terminated
        return StepResult(obs, rewards, terminated, truncated, target_reward)

    # ---------------------------------------------------------------------------- views
    def observe(self) -> np.ndarray:
        """Observations of every UAV, (E, N, D) float32 (layout in the module docstring)."""
        cfg = self.cfg
        out = np.empty((self.E, self.N, self.obs_dim), dtype=np.float32)  # fresh: callers keep it
        _observe_kernel(
            self.pos, self.vel, self.tpos, self.tvel, self._dist, self.K, cfg.obs_pos_scale,
            cfg.obs_vel_scale, cfg.sensing_range, out,
        )
        return out

    def target_observe(self) -> np.ndarray:
        """The target agent's observations, (E, 2 + 4N) float32 (see :func:`target_obs_dim`)."""
        P, V = self.cfg.obs_pos_scale, self.cfg.obs_vel_scale
        rel = (self.pos - self.tpos[:, None]) / P
        per = np.concatenate((rel, self.vel / V), axis=-1).reshape(self.E, -1)
        return np.concatenate((self.tvel / V, per), axis=-1).astype(np.float32)

    def state(self) -> np.ndarray:
        """Global state, (E, 4N + 5) float32: UAV pos/P, vel/V, target pos/P, vel/V, t/T."""
        P, V = self.cfg.obs_pos_scale, self.cfg.obs_vel_scale
        return np.concatenate(
            (
                (self.pos / P).reshape(self.E, -1),
                (self.vel / V).reshape(self.E, -1),
                self.tpos / P,
                self.tvel / V,
                (self.steps / self.cfg.max_cycles)[:, None],
            ),
            axis=-1,
        ).astype(np.float32)

    def metrics(self) -> dict:
        """Episode metrics so far, per env (computed independently of the reward).

        ``tracking_cost`` (E, N): integral of squared distance (eq. 1), m²·s;
        ``rms_distance`` (E, N): sqrt(cost / elapsed time), m; ``min_separation`` (E,):
        closest inter-UAV distance so far (the exact in-step minimum, not only step
        boundaries), m, inf for one UAV; ``collisions`` (E,): UAV pairs below
        ``collision_distance``, summed over steps; ``clip`` (E, N): this step's
        ``|applied - requested|`` body acceleration, m/s²; ``clip_total`` (E, N): its sum.
        """
        elapsed = np.maximum(self.steps, 1)[:, None] * self.cfg.dt
        return {
            "tracking_cost": self.cost.copy(),
            "rms_distance": np.sqrt(self.cost / elapsed),
            "min_separation": self.min_sep.copy(),
            "collisions": self.collisions.copy(),
            "clip": self.clip.copy(),
            "clip_total": self.clip_total.copy(),
            "steps": self.steps.copy(),
        }
