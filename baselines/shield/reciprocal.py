"""The reciprocal filter (the default): straight-flight backups, half of every pair's margin
each, and one joint plan when the backups are not safe.

Every UAV's backup is to fly straight on (the zero command, always feasible), which every
other UAV can predict from what it observes. The *invariant* is that the joint backup is
safe: no two UAVs flying straight from now would come within ``d_trig`` within the
prediction window ``T_h`` (:func:`horizon_seconds`: the episode by default). For a pair
``(i, j)`` with offset ``p`` and relative velocity ``w`` (``j`` relative to ``i``) a step
of commands ``u_i, u_j`` changes ``w`` to ``w' = w + dt (u_j - u_i)`` and, after the step,
the straight lines meet the obstacle iff ``w'`` lies in the velocity obstacle
``VO = {v : |c + tau v| < d for some tau in [dt/2, T_h - dt/2]}`` with ``c = p + (dt/2) w``:
the step's positions are exact (zero-order hold), so this is a condition on ``w'`` alone,
and ``VO`` is convex. Each UAV decides alone, from its own observation:

* **normal mode** (the invariant holds for every pair it sees): for each neighbour it takes
  the half-space of :func:`.geometry.vo_constraint` that separates the current ``w`` from
  ``VO`` (radius ``d_safe = collision_distance + margin``; a pair already closer than that
  keeps at least its current closest approach) and allows its own velocity change at most
  half of the margin ``m`` along the normal ``n``: ``dt u_i . n <= (m - tolerance) / 2``. The
  neighbour computes the same half-space from its own frame (mirrored) and takes the other
  half, so whatever both choose, ``w'`` stays outside ``VO``: the invariant holds at the next
  step. The same split on the in-step obstacle (``tau`` in ``[0, dt]`` from the current
  offset, radius ``d_trig``) keeps the pair apart during the step. The zero command always
  satisfies every constraint, so the admissible set is never empty. The nominal command is
  returned bit for bit when admissible; otherwise the admissible command nearest to it
  (:func:`.geometry.nearest_admissible`).
* **emergency** (some pair it sees, itself or two neighbours, would come within
  ``d_trig`` flying straight; at a start, typically): the whole team's joint plan of
  :func:`.planner.joint_plan`, which every UAV computes the same way from its own view, and
  its own part of it. Once the plan has run out, every pair is at least ``d_acc`` apart on
  straight lines and the team is back in normal mode.

Both modes need every UAV to see every other: see :func:`required_sensing_range` and the
derivation in ``docs/safety.md`` ("The shield").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from uav_pursuit_env.sim.config import UAVPursuitConfig
from uav_pursuit_env.sim.dynamics import action_to_body_xy, project_body_xy
from uav_pursuit_env.sim.errors import ConfigError

from .escape import ESCAPE_SEED, escape_scratch
from .geometry import admissible, cpa, nearest_admissible, vo_constraint
from .planner import joint_plan, plan_scratch, restart_table
from .registry import FilterParams, Runner, register_filter

# the parameter vector of the compiled filter
R_D_TRIG = 0  # conflict distance: straight flight closer than this is an emergency, m
R_D_SAFE = 1  # the normal mode's obstacle radius, m
R_D_ACC = 2  # a plan's acceptance distance, m
R_TOL = 3  # consistency slack on velocity changes, m/s
R_GAP = 4  # labelling ambiguity tolerance, m
R_KMAX = 5  # longest held command of a plan, steps
R_ROUNDS = 6  # rounds of the plan's repair
R_HORIZON = 7  # the window of every straight-line prediction, s
R_D_LOST = 8  # the collision distance, m
R_RESTART_GAP = 9  # restarts only for plans at least d_lost - this, m
R_RESTART_ROUNDS = 10  # rounds of repair per restart
R_RESTART_TOP = 11  # restarts repaired (the best-scored samples)
R_ESCAPE_GAP = 12  # the escape search only for plans at least d_lost - this, m
R_ESCAPE_ROUNDS = 13  # the escape search's most rounds
R_ESCAPE_SEED = 14  # the escape search's noise sequence
N_R = 15

LIBRARY_LATERAL = (-1.0, -0.5, 0.5, 1.0)
"""The plan library's lateral levels (normalised; right first), with :data:`LIBRARY_LONGITUDINAL`."""
LIBRARY_LONGITUDINAL = (0.0, 1.0, -1.0)


def library_commands() -> np.ndarray:
    """The plan library's held commands ``(C, 2)`` normalised ``(longitudinal, lateral)``:
    turns at every level and speed, then speeding up and slowing down straight."""
    cmds = [(lo, la) for la in LIBRARY_LATERAL for lo in LIBRARY_LONGITUDINAL]
    cmds += [(1.0, 0.0), (-1.0, 0.0)]
    order = sorted(range(len(cmds)), key=lambda i: (abs(cmds[i][1]) != 1.0, i))  # full turns first
    return np.array([cmds[i] for i in order], dtype=np.float64)


@dataclass(frozen=True)
class ReciprocalParams(FilterParams):
    """Options of the ``reciprocal`` filter."""

    margin: float = 5.0
    """Normal mode keeps pairs at least ``collision_distance + margin`` apart on straight lines
    (a pair already closer keeps its closest approach), m."""
    buffer: float = 0.5
    """``d_trig = d_acc = collision_distance + buffer``: straight flight closer than this is a
    conflict, and a plan must keep every pair this far apart, m (at most ``margin``)."""
    steps: int = 25
    """Longest held command of a plan, steps (every length from 1 to ``steps`` is tried)."""
    tolerance: float = 2e-3
    """Slack kept on every velocity change, m/s: covers the rounding that makes two UAVs see
    a pair slightly differently (float32 observations: about 1e-5 m/s)."""
    horizon: float | None = None
    """The window of every straight-line prediction, s (``None``: the episode,
    ``max_cycles * dt``); at least one step."""
    rounds: int = 3
    """Rounds of coordinate descent repairing a plan that no family made acceptable."""
    restarts: int = 64
    """Joint samples scored when the repair is not enough."""
    restart_top: int = 4
    """The best-scored samples the repair restarts from."""
    restart_gap: float = 20.0
    """Restarts run only if the repaired plan keeps every pair at least ``collision_distance -
    restart_gap`` apart (farther from safe, a start is taken as lost), m; the default (the default
    collision distance) runs them wherever no pair is inside the collision distance yet."""
    gap_tol: float = 0.01
    """Prioritised plans are used only if every two UAVs' distances from the team's centroid
    differ by at least this, m."""
    escape_rounds: int = 32
    """Most rounds of the escape search over command sequences (:mod:`.escape`) when no held
    manoeuvre is acceptable (it stops earlier when it stalls); 0 turns it off."""
    escape_samples: int = 512
    """Joint sequences scored per round of the escape search."""
    escape_steps: int = 8
    """Steps of the escape search's command sequences (then straight flight)."""
    escape_seed: int = ESCAPE_SEED
    """The escape search's noise sequence (every member of a team must use the same)."""
    escape_gap: float = 3.0
    """The escape search runs only if the best held plan keeps every pair at least
    ``collision_distance - escape_gap`` apart, m (farther from safe, a start is taken as lost)."""

    def check(self) -> None:
        self.number("margin", 0.0)
        self.number("buffer", 0.0)
        if self.buffer > self.margin:
            raise ConfigError(f"buffer must be <= margin ({self.margin}), got {self.buffer!r}")
        self.integer("steps", 1, 200)
        self.integer("rounds", 0, 100)
        self.integer("restarts", 0, 100_000)
        self.integer("restart_top", 0, 100_000)
        self.number("restart_gap", 0.0)
        if self.horizon is not None:
            self.number("horizon", 0.0, lo_open=True)
        self.number("tolerance", 0.0)
        self.number("gap_tol", 0.0)
        self.integer("escape_rounds", 0, 1000)
        self.integer("escape_samples", 1, 1_000_000)
        self.integer("escape_steps", 1, 200)
        self.integer("escape_seed", 0, 2**52)
        self.number("escape_gap", 0.0)


def horizon_seconds(cfg: UAVPursuitConfig, params: ReciprocalParams) -> float:
    """The prediction window ``T_h``, s: the ``horizon`` option, or the episode ``max_cycles *
    dt``; never shorter than one step."""
    T = cfg.max_cycles * cfg.dt if params.horizon is None else params.horizon
    return max(float(T), float(cfg.dt))


def required_sensing_range(cfg: UAVPursuitConfig, params: ReciprocalParams) -> float:
    """The sensing range the guarantee needs: ``d_safe + 2 v_max (T_h + dt)``, the distance
    two UAVs can close within the prediction window and a step (docs/safety.md, "The
    shield")."""
    return cfg.collision_distance + params.margin + 2.0 * cfg.v_max * (horizon_seconds(cfg, params) + cfg.dt)


def check_sensing(cfg: UAVPursuitConfig, params: ReciprocalParams) -> None:
    """Refuse a config whose UAVs cannot see what the guarantee needs."""
    need_k = cfg.n_uavs - 1
    if cfg.k_neighbors < need_k:
        raise ConfigError(
            f"k_neighbors: the reciprocal shield needs every UAV to observe every other one (k_neighbors >= "
            f"n_uavs - 1 = {need_k}), got {cfg.k_neighbors}; see docs/safety.md, 'The shield'"
        )
    need_r = required_sensing_range(cfg, params)
    if cfg.sensing_range < need_r:
        raise ConfigError(
            f"sensing_range: the reciprocal shield needs sensing_range >= d_safe + 2 v_max (T_h + dt) "
            f"= {need_r:.0f} m (or inf), got {cfg.sensing_range:g}; see docs/safety.md, 'The shield'"
        )


def row_scratch(K: int) -> tuple:
    """The per-row scratch of :func:`reciprocal_batch` for ``K`` neighbour slots: the team
    ``P``, ``V`` (K+1, 3), the half-planes ``G`` (2K, 2), ``b`` (2K,), ``lines`` (2K+4, 3),
    ``best`` (3,), ``conflict`` (K+1, K+1), ``involved`` (K+1,)."""
    M, nc = K + 1, max(2 * K, 1)
    return (np.zeros((M, 3)), np.zeros((M, 3)), np.zeros((nc, 2)), np.zeros(nc), np.zeros((2 * K + 4, 3)),
            np.zeros(3), np.zeros((M, M), dtype=np.bool_), np.zeros(M, dtype=np.bool_))


@njit(cache=True, error_model="numpy")
def reciprocal_batch(s, nb, nbv, mask, nom, dt, lim, prm, cmds, samples, rs, ws, es, out, changed, margin,
                     family):  # pragma: no cover - compiled
    """Filter ``n`` rows (module docstring): ``nom`` (n, 2) normalised nominal actions ->
    ``out`` (n, 2) body commands, ``changed``, ``margin`` (the predicted smallest straight-
    line separation after the step minus ``d_trig``; in an emergency the plan's score minus
    ``d_acc``), ``family`` (0 in normal mode, else the plan's family). ``rs`` is the
    scratch of :func:`row_scratch`, ``ws`` the plan's (:func:`.planner.plan_scratch`), ``es``
    the escape search's (:func:`.escape.escape_scratch`)."""
    P, V, G, b, lines, best, conflict, involved = rs
    n, K = s.shape[0], nb.shape[1]
    d_trig, d_safe, d_acc = prm[R_D_TRIG], prm[R_D_SAFE], prm[R_D_ACC]
    tol, gap = prm[R_TOL], prm[R_GAP]
    kmax = int(prm[R_KMAX])
    rounds = int(prm[R_ROUNDS])
    T = prm[R_HORIZON]
    d_lost = prm[R_D_LOST]
    tau0 = 0.5 * dt
    for i in range(n):
        si = s[i]
        # the team in this UAV's frame: itself, then its visible neighbours
        M = 1
        P[0, 0], P[0, 1], P[0, 2] = 0.0, 0.0, 0.0
        V[0, 0], V[0, 1], V[0, 2] = si, 0.0, 0.0
        for k in range(K):
            if mask[i, k]:
                P[M, 0], P[M, 1], P[M, 2] = nb[i, k, 0], nb[i, k, 1], 0.0
                V[M, 0], V[M, 1], V[M, 2] = si + nbv[i, k, 0], nbv[i, k, 1], 0.0
                M += 1
        # conflicts: pairs whose straight lines come within d_trig
        n_conflict = 0
        for a in range(M):
            involved[a] = False
        for a in range(M):
            for c in range(a + 1, M):
                g, _ = cpa(P[c, 0] - P[a, 0], P[c, 1] - P[a, 1], P[c, 2] - P[a, 2],
                           V[c, 0] - V[a, 0], V[c, 1] - V[a, 1], V[c, 2] - V[a, 2], 0.0, T)
                hit = g < d_trig
                conflict[a, c] = hit
                conflict[c, a] = hit
                if hit:
                    involved[a] = True
                    involved[c] = True
                    n_conflict += 1
        lon0, lat0 = action_to_body_xy(nom[i, 0], nom[i, 1], lim)
        lon0, lat0 = project_body_xy(lon0, lat0, si, dt, lim)
        if n_conflict > 0:
            lon, lat, score, fam = joint_plan(M, P, V, dt, lim, cmds, kmax, T, d_acc, d_lost, prm[R_RESTART_GAP],
                                              gap, rounds, int(prm[R_RESTART_ROUNDS]), int(prm[R_RESTART_TOP]),
                                              samples, conflict, involved, ws, prm[R_ESCAPE_GAP],
                                              int(prm[R_ESCAPE_ROUNDS]), int(prm[R_ESCAPE_SEED]), es)
            out[i, 0], out[i, 1] = lon, lat
            changed[i] = True
            margin[i] = score - d_acc
            family[i] = fam
            continue
        # normal mode: two half-planes per neighbour
        nc = 0
        for j in range(1, M):
            px, py, pz = P[j, 0], P[j, 1], P[j, 2]
            wx, wy, wz = V[j, 0] - si, V[j, 1], V[j, 2]
            nx, ny, _, m = vo_constraint(px + tau0 * wx, py + tau0 * wy, pz + tau0 * wz, wx, wy, wz, tau0,
                                         T - tau0, d_safe)
            G[nc, 0], G[nc, 1] = dt * nx, dt * ny
            b[nc] = 0.5 * max(m - tol, 0.0)
            nc += 1
            nx, ny, _, m = vo_constraint(px, py, pz, wx, wy, wz, 0.0, dt, d_trig)
            G[nc, 0], G[nc, 1] = dt * nx, dt * ny
            b[nc] = max(m - tol, 0.0)
            nc += 1
        family[i] = 0
        if admissible(lon0, lat0, si, dt, lim, G, b, nc, 0.0):
            lon, lat = lon0, lat0
            changed[i] = False
        else:
            lon, lat = nearest_admissible(lon0, lat0, si, dt, lim, G, b, nc, lines, best)
            changed[i] = True
        out[i, 0], out[i, 1] = lon, lat
        worst = np.inf
        for j in range(1, M):  # the straight-line separation after the step, neighbours straight
            cx = P[j, 0] + tau0 * (V[j, 0] - si)
            cy = P[j, 1] + tau0 * V[j, 1]
            cz = P[j, 2] + tau0 * V[j, 2]
            g, _ = cpa(cx, cy, cz, V[j, 0] - si - dt * lon, V[j, 1] - dt * lat, V[j, 2], tau0, T - tau0)
            worst = min(worst, g)
        margin[i] = worst - d_trig if M > 1 else np.inf


class ReciprocalRunner(Runner):
    """The compiled reciprocal filter with its parameter vector and scratch."""

    def __init__(self, cfg: UAVPursuitConfig, params: ReciprocalParams, lim: np.ndarray):
        super().__init__(cfg, params, lim)
        check_sensing(cfg, params)
        cd = cfg.collision_distance
        self.prm = np.empty(N_R)
        self.prm[R_D_TRIG] = cd + params.buffer
        self.prm[R_D_SAFE] = cd + params.margin
        self.prm[R_D_ACC] = cd + params.buffer
        self.prm[R_TOL] = params.tolerance
        self.prm[R_HORIZON] = horizon_seconds(cfg, params)
        self.prm[R_D_LOST] = cd
        self.prm[R_RESTART_GAP] = params.restart_gap
        self.prm[R_RESTART_ROUNDS] = 2
        self.prm[R_RESTART_TOP] = params.restart_top
        self.prm[R_GAP] = params.gap_tol
        self.prm[R_KMAX] = params.steps
        self.prm[R_ROUNDS] = params.rounds
        self.cmds = library_commands()
        M = cfg.k + 1
        self.rs = row_scratch(cfg.k)
        self.ws = plan_scratch(M, len(self.cmds), params.steps, params.restarts)
        self.samples = restart_table(params.restarts, M, 1 + len(self.cmds) * params.steps)
        self.prm[R_ESCAPE_GAP] = params.escape_gap
        self.prm[R_ESCAPE_ROUNDS] = params.escape_rounds
        self.prm[R_ESCAPE_SEED] = params.escape_seed
        self.es = escape_scratch(M, params.escape_samples, params.escape_steps, params.escape_rounds)

    def run(self, s, d, nb, nbv, mask, nom, out, changed, margin) -> dict[str, np.ndarray]:
        family = np.zeros(s.shape[0], dtype=np.int64)
        reciprocal_batch(s, nb, nbv, mask, nom, float(self.cfg.dt), self.lim, self.prm, self.cmds, self.samples,
                         self.rs, self.ws, self.es, out, changed, margin, family)
        return {"emergency": family > 0, "family": family}


register_filter("reciprocal", ReciprocalParams, ReciprocalRunner,
                "straight-flight backups, half of every pair's velocity-obstacle margin each, and one joint "
                "plan of the whole team when the backups are not safe (the default)")

