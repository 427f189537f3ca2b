"""The certificates' simulation on the batched core: joint manoeuvres stepped by
:class:`~uav_pursuit_env.sim.core.UAVPursuitCore` itself (reused cores), the closed-form
straight-line future, and the initial states of seeds."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ...sim.config import UAVPursuitConfig, require_planar
from ...sim.core import UAVPursuitCore
from ...sim.errors import InputError

_MAX_UAV_ENVS = 1 << 20  # UAVs (summed over envs) per core in one batch: ~200 MB of buffers


def _sim_config(cfg: UAVPursuitConfig) -> UAVPursuitConfig:
    """The certificate's simulation config: the same UAV dynamics and collision test; no
    target dependence (stationary), no termination, no neighbour observations or separation
    reward (neither changes a UAV's motion)."""
    require_planar(cfg, "the avoidability certificate")
    return cfg.replace(
        evader="stationary", terminate_on_collision=False, k_neighbors=0, safety_distance=0.0, scenario="random"
    )


def closest_future_approach(pos: np.ndarray, vel: np.ndarray) -> np.ndarray:
    """Per pair ``(i < j)``, in ``numpy.triu_indices`` order, the closest approach over
    ``t >= 0`` if every UAV flies straight on from ``pos``, ``vel`` (…, N, 2): the minimum
    of ``|d + t w|`` with ``d``, ``w`` the pair's relative position and velocity. (…, P)."""
    n = pos.shape[-2]
    i, j = np.triu_indices(n, 1)
    d = pos[..., j, :] - pos[..., i, :]
    w = vel[..., j, :] - vel[..., i, :]
    ww = (w * w).sum(-1)
    dw = (d * w).sum(-1)
    safe = np.where(ww > 0.0, ww, 1.0)
    t = np.where(ww > 0.0, np.maximum(-dw / safe, 0.0), 0.0)
    m = d + t[..., None] * w
    return np.sqrt((m * m).sum(-1))


def _pair_distances(pos: np.ndarray) -> np.ndarray:
    n = pos.shape[-2]
    i, j = np.triu_indices(n, 1)
    d = pos[..., j, :] - pos[..., i, :]
    return np.sqrt((d * d).sum(-1))


_CORES: dict = {}
_CORE_CACHE_ENVS = 1 << 18  # envs kept in the cache of cores (all sizes), ~30 MB per UAV


def _core(sim_cfg: UAVPursuitConfig, n: int) -> UAVPursuitCore:
    """A core of at least ``n`` envs for ``sim_cfg`` (``n`` rounded up to a power of two, at
    least 64), reused between calls: building a core draws a generator per env, which costs
    more than the certificate's whole simulation. Every use resets it from a given state."""
    size = max(64, 1 << (int(n) - 1).bit_length())
    key = (sim_cfg, size)
    core = _CORES.get(key)
    if core is None:
        while _CORES and sum(c.E * c.N for c in _CORES.values()) + size * sim_cfg.n_uavs > _CORE_CACHE_ENVS * 8:
            _CORES.pop(next(iter(_CORES)))
        core = _CORES[key] = UAVPursuitCore(sim_cfg, num_envs=size)
    return core


def _simulate(sim_cfg, pos, vel, cmd, steps) -> np.ndarray:
    """Forever-minimum separation of ``B`` envs: UAV ``n`` of env ``b`` holds ``cmd[b, n]``
    for ``steps[b, n]`` steps, then flies straight. ``pos``/``vel`` (B, N, 2). Returns (B,).

    Envs are grouped by their longest phase, so each group's core is stepped only as long
    as its manoeuvres last; the straight-line future after that is the closed form."""
    B = pos.shape[0]
    out = np.empty(B)
    horizon = steps.max(axis=1)
    order = np.argsort(horizon, kind="stable")
    bounds = np.searchsorted(horizon[order], np.unique(horizon), side="left").tolist() + [B]
    per = max(1, _MAX_UAV_ENVS // pos.shape[1])

    def held(pad):  # step t: each UAV's command while its phase lasts (t < steps), then straight
        c, k = cmd[pad], steps[pad][..., None]
        return lambda t: np.where(k > t, c, 0.0)

    for g0, g1 in zip(bounds[:-1], bounds[1:]):
        for s in range(g0, g1, per):
            idx = order[s : min(g1, s + per)]
            out[idx] = _forever_min(sim_cfg, pos, vel, idx, int(horizon[idx[0]]), held)
    return out


def _simulate_sequences(sim_cfg, pos, vel, acts) -> np.ndarray:
    """Forever-minimum separation of ``B`` envs flying the joint action sequences ``acts``
    (B, T, N, 2), then straight (the closed form); ``pos``/``vel`` (B, N, 2). Returns (B,)."""
    B = pos.shape[0]
    out = np.empty(B)
    per = max(1, _MAX_UAV_ENVS // pos.shape[1])
    for s in range(0, B, per):
        idx = np.arange(s, min(B, s + per))
        out[idx] = _forever_min(sim_cfg, pos, vel, idx, acts.shape[1], lambda pad: lambda t: acts[pad, t])
    return out


def _forever_min(sim_cfg, pos, vel, idx, n_steps: int, actions) -> np.ndarray:
    """Forever-minimum separation of the envs ``idx`` of ``pos``/``vel`` (B, N, 2), run on a
    reused core (:func:`_core`; its spare envs copies of the first): ``n_steps`` steps of
    ``actions(pad)(t)`` (``pad`` the core's env -> start index), then the closed form of the
    straight-line future."""
    n = len(idx)
    core = _core(sim_cfg, n)
    pad = np.concatenate((idx, np.full(core.E - n, idx[0])))
    z = np.zeros((core.E, 2))
    core.reset(state={"uav_pos": pos[pad], "uav_vel": vel[pad], "target_pos": z, "target_vel": z})
    step = actions(pad)
    for t in range(n_steps):
        core.step(step(t))
    horizon_min = core.metrics()["min_separation"][:n]
    return np.minimum(horizon_min, closest_future_approach(core.pos[:n], core.vel[:n]).min(-1))


def _check_states(cfg: UAVPursuitConfig, states: dict) -> dict:
    """Validate a state dict (one state or a batch) as ``UAVPursuitCore.reset`` does."""
    if not isinstance(states, dict):
        raise InputError(f"state must be a dict, got {type(states).__name__}")
    try:
        pos = np.asarray(states.get("uav_pos", ()), dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError("state['uav_pos'] must be a numeric array") from None
    E = pos.shape[0] if pos.ndim == 3 else 1
    try:
        st = UAVPursuitCore(_sim_config(cfg), num_envs=E).check_state(states)
    except ValueError as exc:
        raise InputError(f"invalid state: {exc}") from None
    return {k: np.array(v) for k, v in st.items()}


def _initial_states(cfg: UAVPursuitConfig, seeds: Sequence[int | None]) -> dict:
    """The states ``reset(seed=s)`` of a standalone env gives (a fresh one for None)."""
    parts = []
    for s in seeds:
        core = UAVPursuitCore(cfg, num_envs=1, seed=None if s is None else int(s))
        parts.append({"uav_pos": core.pos.copy(), "uav_vel": core.vel.copy(),
                      "target_pos": core.tpos.copy(), "target_vel": core.tvel.copy()})
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
