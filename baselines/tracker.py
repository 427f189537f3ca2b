"""The paper's collision-avoidance tracker as a scripted, decentralised policy.

Each UAV decides from **its own observation only** (exactly what a learned policy reads):
it decodes (:meth:`CollisionAvoidanceTracker.decode`, with the named indices of
:mod:`uav_pursuit_env.observation`), in its body frame, its speed ``s = obs[SPEED] V``, the
target's offset ``obs[TARGET_POS] P`` and the offsets (and relative velocities, used only by the options
``head_on_cone_deg`` and ``escape="cpa"``) of the ``K`` nearest other UAVs in its
neighbour slots (``mask`` = slot valid, i.e. within ``sensing_range``); its own position
is 0 and its velocity ``(s, 0)``. Then, per decision:

1. ``u* = argmin J_worst`` over the feasible set for ``h = horizon_dt``
   (:mod:`baselines.solvers`, ``solver="exact"`` or ``"sampling"``);
2. if a neighbour slot holds a UAV within ``r_th``: ``u_avd`` (eqs. 19, 27, 28) and
   Problem 1 (eqs. 22–26), :mod:`baselines.avoidance`; else ``u*``;
3. the body-frame command is mapped to the env's normalised action with
   :func:`uav_pursuit_env.dynamics.body_to_action`.

Tolerance of "the env leaves the action unchanged"
    Commands are feasible for ``horizon_dt``; the env projects with ``dt`` (equal by
    default; if they differ the env may clip). Through :meth:`act_batch` (float64) the
    env's clip (``core.clip``) is below ``1e-9`` m/s² when the tracker is fed float64
    state (:meth:`act_state`); decoding float32 observations perturbs the speed and
    offsets by ~1e-7 relative, so the clip is below ``1e-4`` m/s² (measured: ~6e-7).
    :meth:`act` returns float32 actions (the env's ``Box`` dtype), which adds float32
    rounding of the action (~6e-7 m/s² at the box limits).

Randomness (``solver="sampling"``, ``line_search="sampling"``) comes from one
``numpy.random.Generator`` seeded with ``seed`` (:meth:`seed` reseeds).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from uav_pursuit_env import dynamics as dyn
from uav_pursuit_env.config import UAVPursuitConfig
from uav_pursuit_env.observation import MASK, REL_POS, REL_VEL, SPEED, TARGET_POS, neighbor_slots, obs_dim

from .avoidance import (
    DEFAULT_ACTIVATION,
    DEFAULT_BUDGET,
    DEFAULT_CENTRE,
    DEFAULT_ESCAPE,
    _check,
    activation_flag,
    budget_flag,
    centre_flag,
    cone_cosine,
    draw_taus,
    escape_flag,
    tracker_batch,
)
from .solvers import SOLVERS, exact_body, sampling_body


class CollisionAvoidanceTracker:
    """Collision-avoidance worst-case tracker (paper Algorithm 1) over env observations.

    Parameters
    ----------
    config: the env's :class:`~uav_pursuit_env.config.UAVPursuitConfig` (limits,
        ``horizon_dt``, ``w_max``, observation scales, ``k``).
    alpha: ``J_th = (1 + alpha) J_worst(u*)``; ``0`` disables avoidance (paper: 0.02).
    r_th: activation radius, m (paper: 1000).
    solver: ``"exact"`` (default) or ``"sampling"`` ([11]) for ``u*``.
    line_search: ``"exact"`` (default) or ``"sampling"`` (Algorithm 1, ``n_gamma`` samples).
    seed: seed of the generator used by the sampling variants.
    n_gamma: number of random ``gamma`` in Algorithm 1 (the paper does not give it).
    centre: the centre of the control set in eq. 19: ``"centroid"``, ``"origin"``, ``"velocity"``
        or ``"box"`` (see :mod:`baselines.avoidance`); default
        :data:`~baselines.avoidance.DEFAULT_CENTRE` (docs/paper-notes.md §3.10).
    head_on_tol: head-on tie-break threshold on ``|r_lat| / |r|`` (both turn right).
    head_on_cone_deg: half-angle (degrees, in ``[0, 90)``) of the rules-of-the-air cone:
        an intruder ahead within this bearing of the nose and closing makes the UAV take
        its right as the escape direction. ``0`` (default, docs/paper-notes.md §3) = exact symmetry only.
    escape: the vector ``r`` of eq. 19: ``"position"`` (from the other UAV to this one) or
        ``"cpa"`` (interpretation: the predicted miss vector at the closest point of
        approach); default :data:`~baselines.avoidance.DEFAULT_ESCAPE`. See :mod:`baselines.avoidance`.
    activation: when an intruder counts: ``"le"`` (``d <= r_th``, Algorithm 1, the default)
        or ``"lt"`` (``d < r_th``, Assumption 3); docs/paper-notes.md §3.2.
    budget: the cost of Problem 1: ``"worst"`` (default: ``J_worst`` of the two predicted
        intervals, ``J_th = (1 + alpha) J*``) or ``"eq11"`` (with eq. 11's current-distance
        term ``d0 = |z0 - y0|^2``: ``J_th = J* + alpha (J* + d0)``); docs/paper-notes.md §3.6.
    """

    def __init__(
        self,
        config: UAVPursuitConfig | None = None,
        alpha: float = 0.02,
        r_th: float = 1000.0,
        solver: str = "exact",
        line_search: str = "exact",
        seed=None,
        n_gamma: int = 100,
        centre: str = DEFAULT_CENTRE,
        head_on_tol: float = 1e-6,
        head_on_cone_deg: float = 0.0,
        escape: str = DEFAULT_ESCAPE,
        activation: str = DEFAULT_ACTIVATION,
        budget: str = DEFAULT_BUDGET,
    ):
        self.config = cfg = config if config is not None else UAVPursuitConfig()
        if solver not in SOLVERS:
            raise ValueError(f"solver must be one of {SOLVERS}, got {solver!r}")
        _check(line_search, centre, escape, float(head_on_cone_deg), activation, budget)
        if not (alpha >= 0.0 and np.isfinite(alpha)):
            raise ValueError(f"alpha must be finite and >= 0, got {alpha!r}")
        if not r_th >= 0.0:
            raise ValueError(f"r_th must be >= 0, got {r_th!r}")
        if int(n_gamma) < 0:
            raise ValueError(f"n_gamma must be >= 0, got {n_gamma!r}")
        self.alpha, self.r_th = float(alpha), float(r_th)
        self.solver, self.line_search = solver, line_search
        self.n_gamma, self.centre, self.head_on_tol = int(n_gamma), centre, float(head_on_tol)
        self.head_on_cone_deg, self.escape = float(head_on_cone_deg), escape
        self.activation, self.budget = activation, budget
        self.obs_dim = obs_dim(cfg)
        self.k = cfg.k
        self._lim = dyn.limits(cfg)
        self.rng = np.random.default_rng(seed)
        self.last: dict[str, np.ndarray] = {}

    def seed(self, seed=None) -> None:
        self.rng = np.random.default_rng(seed)

    # ---------------------------------------------------------------------------- core
    def command_body(self, speed, d, nb, mask, nbv=None) -> np.ndarray:
        """Body-frame commands for flat inputs: ``speed (n,)``, target offsets ``d (n, 2)``,
        neighbour offsets ``nb (n, K, 2)``, ``mask (n, K)`` and optional neighbour relative
        velocities ``nbv (n, K, 2)`` (``None``: unknown, taken as 0; only the cone's
        "closing" test and ``escape="cpa"`` use them). Diagnostics of the last call
        (``u_star``, ``u_avd``, ``gamma``, ``gamma_max``, ``active``) are in :attr:`last`."""
        cfg = self.config
        s = np.ascontiguousarray(speed, dtype=np.float64).reshape(-1)
        n = s.shape[0]
        d = np.ascontiguousarray(d, dtype=np.float64).reshape(n, 2)
        nb = np.ascontiguousarray(nb, dtype=np.float64).reshape(n, -1, 2)
        mask = np.ascontiguousarray(mask, dtype=np.bool_).reshape(n, -1)
        if nbv is None:
            nbv = np.zeros_like(nb)
        else:
            nbv = np.ascontiguousarray(nbv, dtype=np.float64).reshape(nb.shape)
        if self.solver == "exact":
            u_star = exact_body(s, d, cfg)
        else:
            u_star = sampling_body(s, d, cfg, self.rng)
        if self.line_search == "sampling":
            taus = draw_taus(self.rng, n, self.n_gamma)
        else:
            taus = np.zeros((n, 0))
        out = np.empty((n, 2))
        u_avd = np.zeros((n, 2))
        gamma = np.zeros(n)
        gamma_max = np.zeros(n)
        active = np.zeros(n, dtype=np.bool_)
        tracker_batch(
            s, d, nb, nbv, mask, u_star, self.alpha, self.r_th, float(cfg.horizon_dt),
            float(cfg.w_max), self._lim, taus, centre_flag(self.centre), self.head_on_tol,
            cone_cosine(self.head_on_cone_deg), escape_flag(self.escape), out, u_avd, gamma, gamma_max, active,
            activation_flag(self.activation), budget_flag(self.budget),
        )
        self.last = {"u_star": u_star, "u_avd": u_avd, "gamma": gamma,
                     "gamma_max": gamma_max, "active": active}
        return out

    def decode(self, obs) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(speed, d, nb, mask, nbv)`` from observations ``(..., D)`` (flattened to ``n``
        rows); ``nbv`` are the neighbours' body-frame relative velocities."""
        cfg = self.config
        o = np.asarray(obs, dtype=np.float64)
        if o.shape[-1] != self.obs_dim:
            raise ValueError(f"observations must have a last dimension of {self.obs_dim}, got {o.shape}")
        o = o.reshape(-1, self.obs_dim)
        P, V = cfg.obs_pos_scale, cfg.obs_vel_scale
        slots = neighbor_slots(o, self.k)
        return (o[:, SPEED] * V, o[:, TARGET_POS] * P, slots[:, :, REL_POS] * P, slots[:, :, MASK] > 0.5,
                slots[:, :, REL_VEL] * V)

    # ---------------------------------------------------------------------------- policy API
    def act_batch(self, obs) -> np.ndarray:
        """Normalised env actions ``(..., 2)`` (float64) for observations ``(..., D)``; each
        row uses only its own observation."""
        o = np.asarray(obs)
        u = self.command_body(*self.decode(o))
        return dyn.body_to_action(u, self.config).reshape(*o.shape[:-1], 2)

    __call__ = act_batch

    def act(self, observations: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """PettingZoo-style: ``{agent: obs}`` -> ``{agent: action}`` (float32) for the UAV
        agents (agents whose observation is not a UAV's, e.g. ``target``, are skipped)."""
        agents = [a for a, o in observations.items() if np.shape(o) == (self.obs_dim,) and a != "target"]
        if not agents:
            return {}
        acts = self.act_batch(np.stack([np.asarray(observations[a]) for a in agents]))
        return {a: acts[i].astype(np.float32) for i, a in enumerate(agents)}

    def act_state(self, pos, vel, tpos) -> np.ndarray:
        """The same policy fed the TRUE state instead of observations: ``pos``, ``vel``
        ``(E, N, 2)``, ``tpos`` ``(E, 2)``. Each UAV sees its ``K`` nearest others within
        ``sensing_range`` (as the observation would). Returns actions ``(E, N, 2)``."""
        cfg = self.config
        pos, vel, tpos = (np.asarray(x, dtype=np.float64) for x in (pos, vel, tpos))
        E, N = pos.shape[:2]
        s = dyn.speed_of(vel)
        d = dyn.to_body(tpos[:, None, :] - pos, vel)
        K = self.k
        nb = np.zeros((E, N, K, 2))
        mask = np.zeros((E, N, K), dtype=bool)
        if K > 0:
            rel = pos[:, None, :, :] - pos[:, :, None, :]  # [e, i, j] = y_j - y_i
            dist = np.sqrt((rel * rel).sum(-1))
            dist[:, np.arange(N), np.arange(N)] = np.inf
            order = np.argsort(dist, axis=-1, kind="stable")[..., :K]
            sel = np.take_along_axis(rel, order[..., None], axis=2)
            sd = np.take_along_axis(dist, order, axis=2)
            vb = np.broadcast_to(vel[:, :, None, :], sel.shape)
            nb = dyn.to_body(sel, vb)
            relv = vel[:, None, :, :] - vel[:, :, None, :]  # [e, i, j] = v_j - v_i
            nbv = dyn.to_body(np.take_along_axis(relv, order[..., None], axis=2), vb)
            mask = sd <= cfg.sensing_range
            nb = np.where(mask[..., None], nb, 0.0)
            nbv = np.where(mask[..., None], nbv, 0.0)
        else:
            nbv = nb
        u = self.command_body(s.reshape(-1), d.reshape(-1, 2), nb.reshape(E * N, K, 2),
                              mask.reshape(E * N, K), nbv.reshape(E * N, K, 2))
        return dyn.body_to_action(u, cfg).reshape(E, N, 2)
