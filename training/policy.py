"""A trained model as a batched policy for :func:`uav_pursuit_env.rollout.rollout`.

``LearnedPolicy(path)`` accepts a run folder or a pretrained folder (``model.zip`` with
``config.yaml`` and, if the run normalised observations, ``vecnormalize.pkl`` beside it),
a checkpoint zip (its ``vecnormalize_<steps>.pkl`` is picked up), or a pretrained name
(``ppo_2uav_worst_case`` → ``training/pretrained/ppo_2uav_worst_case``).
"""

from __future__ import annotations

import pickle
from pathlib import Path
from typing import Any

import numpy as np

from uav_pursuit_env.errors import InputError

from .algos import DEFAULT_ALGO, algo_class
from .runs import CKPT_RE, read_run_config, vecnormalize_path

PRETRAINED = Path(__file__).parent / "pretrained"


def resolve_model_path(path: str | Path) -> tuple[Path, Path | None, Path]:
    """``(model.zip, vecnormalize.pkl or None, folder holding config.yaml)``."""
    p = Path(path)
    if not p.exists() and (PRETRAINED / str(path)).exists():
        p = PRETRAINED / str(path)
    if p.is_dir():
        model, folder = p / "model.zip", p
    elif p.suffix == ".zip":
        model = p
        folder = p.parent.parent if CKPT_RE.match(p.name) else p.parent  # checkpoints/ckpt_<steps>.zip
    else:
        raise InputError(f"model not found: {path} (a run folder, a model .zip or a pretrained name)")
    if not model.exists():
        raise InputError(f"model not found: {model}")
    vn = vecnormalize_path(model)
    return model, (vn if vn.exists() else None), folder


class LearnedPolicy:
    """Deterministic SB3 policy mapping observations ``(..., D)`` to actions ``(..., 2)``."""

    def __init__(self, path: str | Path, name: str | None = None):
        model_path, vn_path, folder = resolve_model_path(path)
        self.path = model_path
        self.run_config: dict[str, Any] = {}
        if (folder / "config.yaml").exists():
            self.run_config = read_run_config(folder / "config.yaml")
        cls = algo_class(self.run_config.get("hyperparams", {}).get("algo", DEFAULT_ALGO))
        try:
            self.model = cls.load(str(model_path), device="cpu")
        except Exception as exc:  # noqa: BLE001 - zip/pickle/torch errors
            raise InputError(f"cannot load model {model_path}: {type(exc).__name__}: {exc}") from None
        self.obs_mean = self.obs_var = None
        self.clip_obs, self.epsilon = 10.0, 1e-8
        if vn_path is not None:
            try:
                with open(vn_path, "rb") as f:
                    vn = pickle.load(f)
            except Exception as exc:  # noqa: BLE001 - any unpickling failure means corrupt
                raise InputError(f"cannot load {vn_path}: {type(exc).__name__}: {exc}") from None
            if getattr(vn, "norm_obs", True):
                self.obs_mean = np.asarray(vn.obs_rms.mean, dtype=np.float64)
                self.obs_var = np.asarray(vn.obs_rms.var, dtype=np.float64)
                self.clip_obs, self.epsilon = float(vn.clip_obs), float(vn.epsilon)
        self.name = name or (folder.name if model_path.name == "model.zip" else model_path.stem)
        self.obs_dim = int(self.model.observation_space.shape[0])

    @property
    def env_config(self):
        """The env config the model was trained on (``None`` if unknown)."""
        from uav_pursuit_env import UAVPursuitConfig

        env = self.run_config.get("env")
        if not env:
            return None
        try:
            return UAVPursuitConfig.from_dict(env)
        except (TypeError, ValueError) as exc:
            raise InputError(f"{self.name}: the env config it was trained with is invalid here: {exc}") from exc

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        if self.obs_mean is None:
            return obs
        return np.clip(
            (obs - self.obs_mean) / np.sqrt(self.obs_var + self.epsilon),
            -self.clip_obs,
            self.clip_obs,
        )

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float64)
        if obs.shape[-1] != self.obs_dim:
            raise InputError(
                f"{self.name}: observations have {obs.shape[-1]} features, the model expects "
                f"{self.obs_dim} (trained with another n_uavs/k_neighbors?)"
            )
        flat = self.normalize(obs.reshape(-1, obs.shape[-1])).astype(np.float32)
        act, _ = self.model.predict(flat, deterministic=True)
        return np.asarray(act, dtype=np.float64).reshape(obs.shape[:-1] + (2,))
