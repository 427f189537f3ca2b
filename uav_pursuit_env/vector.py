"""Native Stable-Baselines3 ``VecEnv`` over the batched core.

Every (env, UAV) pair is one SB3 sub-env, so one policy is shared by all UAVs (parameter
sharing): ``num_envs`` copies of the scenario give ``num_envs * n_uavs`` sub-envs, laid
out env-major (sub-env ``e * N + i`` is UAV ``i`` of env ``e``). All UAVs of an env end
their episode together; finished envs are reset automatically (by mask) and, as SB3
expects, their sub-envs' infos carry ``terminal_observation`` and
``TimeLimit.truncated``, plus ``episode_metrics`` (the core's episode metrics; see
:meth:`uav_pursuit_env.core.UAVPursuitCore.metrics`). SuperSuit's
``pettingzoo_env_to_vec_env_v1`` route does not fill the first two.

With ``evader="agent"`` pass ``target_policy``: a callable mapping the target
observations ``(num_envs, 2 + 4N)`` to actions ``(num_envs, 2)``.

Bad actions (wrong shape, NaN/inf) raise ``ValueError`` before anything changes.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from .config import UAVPursuitConfig, resolve_config
from .core import UAVPursuitCore
from .observation import action_space, observation_space


class UAVPursuitVecEnv(VecEnv):
    """SB3 VecEnv with ``num_envs * n_uavs`` sub-envs sharing one policy."""

    def __init__(
        self,
        config: UAVPursuitConfig | dict | None = None,
        num_envs: int = 16,
        seed: int | None = None,
        target_policy: Callable[[np.ndarray], np.ndarray] | None = None,
        **overrides: Any,
    ):
        self.config = cfg = resolve_config(config, **overrides)
        if cfg.agent_target and target_policy is None:
            raise ValueError("evader='agent' needs a target_policy(obs) -> actions callable")
        self.target_policy = target_policy
        self.core = UAVPursuitCore(cfg, num_envs=num_envs, seed=seed)
        self.n_envs, self.n_uavs = self.core.E, self.core.N
        self.render_mode = None
        super().__init__(
            self.n_envs * self.n_uavs,
            observation_space(cfg),
            action_space(),
        )
        self._actions: np.ndarray | None = None
        self._obs = self.core.observe().reshape(self.num_envs, -1)
        self.episode_returns = np.zeros(self.num_envs)
        self.episode_lengths = np.zeros(self.n_envs, dtype=np.int64)

    # ------------------------------------------------------------------------------ SB3 API
    def reset(self) -> np.ndarray:
        if self._seeds[0] is not None:
            self.core.seed(self._seeds[0])
        self._reset_seeds()
        self._reset_options()
        obs = self.core.reset()
        self.episode_returns[:] = 0.0
        self.episode_lengths[:] = 0
        self._obs = obs.reshape(self.num_envs, -1)
        return self._obs.copy()

    def step_async(self, actions: np.ndarray) -> None:
        a = np.asarray(actions, dtype=np.float64)
        if a.shape not in ((self.num_envs, 2), (self.n_envs, self.n_uavs, 2)):
            raise ValueError(f"actions must have shape ({self.num_envs}, 2), got {a.shape}")
        a = a.reshape(self.n_envs, self.n_uavs, 2)
        self.core.check_actions(a)
        self._actions = a

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async()")
        ta = self.target_policy(self.core.target_observe()) if self.config.agent_target else None
        res = self.core.step(self._actions, ta)
        self._actions = None
        rewards = res.rewards.reshape(-1).astype(np.float32)
        self.episode_returns += rewards
        self.episode_lengths += 1
        done_env = res.terminated | res.truncated
        dones = np.repeat(done_env, self.n_uavs)
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        obs = res.obs
        if done_env.any():
            metrics = self.core.metrics()
            term_obs = obs[done_env].copy()
            idx = np.flatnonzero(done_env)
            obs = self.core.reset(mask=done_env)
            for k, e in enumerate(idx):
                em = {
                    "tracking_cost": float(metrics["tracking_cost"][e].mean()),
                    "rms_distance": float(metrics["rms_distance"][e].mean()),
                    "min_separation": float(metrics["min_separation"][e]),
                    "collisions": int(metrics["collisions"][e]),
                    "clip_total": float(metrics["clip_total"][e].mean()),
                }
                trunc = bool(res.truncated[e] and not res.terminated[e])
                for i in range(self.n_uavs):
                    s = e * self.n_uavs + i
                    infos[s]["terminal_observation"] = term_obs[k, i]
                    infos[s]["TimeLimit.truncated"] = trunc
                    infos[s]["episode_metrics"] = em
                    infos[s]["episode"] = {
                        "r": float(self.episode_returns[s]),
                        "l": int(self.episode_lengths[e]),
                    }
                    self.episode_returns[s] = 0.0
                self.episode_lengths[e] = 0
        self._obs = obs.reshape(self.num_envs, -1)  # a fresh array every step
        return self._obs, rewards, dones, infos

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Reseed the core's generator now (all sub-envs share it); returns the seeds."""
        self.core.seed(seed)
        return [seed] * self.num_envs

    def close(self) -> None:
        pass

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None] * self.num_envs

    # attributes: the whole batch is one object, so every sub-env reports the same
    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        n = len(list(self._get_indices(indices)))
        return [getattr(self, attr_name)] * n

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs):
        n = len(list(self._get_indices(indices)))
        out = getattr(self, method_name)(*method_args, **method_kwargs)
        return [out] * n

    def env_is_wrapped(self, wrapper_class, indices: VecEnvIndices = None) -> list[bool]:
        return [False] * len(list(self._get_indices(indices)))
