"""uav_pursuit_env: a batched PettingZoo environment of fixed-wing UAVs tracking an
evading ground vehicle (see :mod:`uav_pursuit_env.env` for the doc page).

Importing this package registers ``uav_pursuit/UAVPursuit-v0`` in PettingZoo's AEC and
parallel registries, so ``pettingzoo.make("parallel", "uav_pursuit/UAVPursuit-v0")``
works.
"""

from __future__ import annotations

from . import uav_pursuit_v0
from .config import EVADER_MODES, SCENARIOS, UAVPursuitConfig
from .core import UAVPursuitCore
from .env import UAVPursuitParallelEnv, env, parallel_env, raw_env
from .gym_env import register_gymnasium

ENV_ID = "uav_pursuit/UAVPursuit-v0"


def _register() -> None:
    from pettingzoo import aec_registry, parallel_registry, register

    if ENV_ID not in parallel_registry:
        register("parallel", ENV_ID, entry_point="uav_pursuit_env.env:parallel_env")
    if ENV_ID not in aec_registry:
        register("aec", ENV_ID, entry_point="uav_pursuit_env.env:env")


_register()
register_gymnasium()  # Gymnasium ids: uav_pursuit/UAVTrack-v0, ... (gym_env.py)

__all__ = [
    "ENV_ID",
    "EVADER_MODES",
    "SCENARIOS",
    "UAVPursuitConfig",
    "UAVPursuitCore",
    "UAVPursuitParallelEnv",
    "env",
    "parallel_env",
    "raw_env",
    "uav_pursuit_v0",
]
