"""The built-in scenarios: initial-state generators ``(rng, cfg, n) -> state``.

Each is registered in :data:`uav_pursuit_env.registry.SCENARIOS` (how to add one: see
:mod:`uav_pursuit_env.registry`). Every random number comes from ``rng`` in a fixed
order, so a seed fixes the episode.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .errors import require
from .registry import register_scenario

if TYPE_CHECKING:  # pragma: no cover
    from .config import UAVPursuitConfig


def _state(cfg: UAVPursuitConfig, pos, phi, tpos) -> dict:
    """The state dict for UAVs at ``pos`` flying at ``init_speed`` along headings ``phi``;
    the target at ``tpos``, at rest."""
    vel = cfg.init_speed * np.stack((np.cos(phi), np.sin(phi)), axis=-1)
    return {"uav_pos": pos, "uav_vel": vel, "target_pos": tpos, "target_vel": np.zeros(tpos.shape)}


@register_scenario("random")
def random_spawn(rng: np.random.Generator, cfg: UAVPursuitConfig, n: int) -> dict:
    """[11]: UAVs uniform in ``±uav_spawn_half_width`` per axis with uniform headings at
    ``init_speed``; the target uniform in ``±target_spawn_half_width``, at rest."""
    N = cfg.n_uavs
    pos = rng.uniform(-cfg.uav_spawn_half_width, cfg.uav_spawn_half_width, (n, N, 2))
    phi = rng.uniform(0.0, 2 * np.pi, (n, N))
    tpos = rng.uniform(-cfg.target_spawn_half_width, cfg.target_spawn_half_width, (n, 2))
    return _state(cfg, pos, phi, tpos)


def _two_uavs(cfg: UAVPursuitConfig) -> None:
    require(cfg, cfg.n_uavs == 2, "n_uavs", "head_on needs 2")


@register_scenario("head_on", validate=_two_uavs)
def head_on(rng: np.random.Generator, cfg: UAVPursuitConfig, n: int) -> dict:
    """Paper Fig. 2: two UAVs ``head_on_distance`` apart on the x axis flying at each other
    at ``init_speed``, the target at rest midway (deterministic; needs ``n_uavs=2``)."""
    half = 0.5 * cfg.head_on_distance
    pos = np.broadcast_to(np.array([[-half, 0.0], [half, 0.0]]), (n, 2, 2)).copy()
    phi = np.broadcast_to(np.array([0.0, np.pi]), (n, 2)).copy()
    return _state(cfg, pos, phi, np.zeros((n, 2)))


@register_scenario("ring")
def ring(rng: np.random.Generator, cfg: UAVPursuitConfig, n: int) -> dict:
    """The UAVs evenly spaced on a circle of ``ring_radius`` around the target (at rest at
    the origin; uniform random rotation), each heading to the centre at ``init_speed``."""
    N = cfg.n_uavs
    ang = 2 * np.pi * np.arange(N) / N + rng.uniform(0.0, 2 * np.pi, (n, 1))
    pos = cfg.ring_radius * np.stack((np.cos(ang), np.sin(ang)), axis=-1)
    return _state(cfg, pos, ang + np.pi, np.zeros((n, 2)))


@register_scenario("swarm")
def swarm(rng: np.random.Generator, cfg: UAVPursuitConfig, n: int) -> dict:
    """A swarm whose area grows with N: UAVs uniform in a square of side ``sqrt(n_uavs) *
    swarm_spacing`` centred on the target (at rest at the origin), uniform headings at
    ``init_speed``."""
    N = cfg.n_uavs
    half = 0.5 * np.sqrt(N) * cfg.swarm_spacing
    pos = rng.uniform(-half, half, (n, N, 2))
    phi = rng.uniform(0.0, 2 * np.pi, (n, N))
    return _state(cfg, pos, phi, np.zeros((n, 2)))
