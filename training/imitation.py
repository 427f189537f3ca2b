"""Behaviour cloning of the scripted tracker (or of the shield around it) as a warm start for PPO.

``uav-pursuit train --bc-steps N [--bc-alpha A] [--bc-epochs E] [--bc-teacher T]`` runs,
before the first PPO update of a new run, the paper's tracker
(:class:`baselines.CollisionAvoidanceTracker` at ``alpha = A``, default 0: the
tracking-optimal ``u*``) as the demonstrator for ``N`` agent-steps on the run's own training
env (the same VecEnv stack: a mix of evader modes, the shield, VecNormalize), then fits the
policy to it by supervised learning (:func:`clone`):

* the Gaussian policy's mean action to the teacher's action, by mean squared error. The
  teacher (``T``) is ``tracker`` (default): the tracker's command, clipped to the action box;
  or ``shielded``: the command the run's shield (``train --shield``) actually flies around
  the tracker, i.e. the tracker's command where the shield accepts it and the shield's
  replacement where it does not (the run must have a shield);
* the value network to the demonstrations' discounted returns of the normalised rewards
  (``gamma`` of the run; an episode's return stops at its end), by mean squared error, so
  PPO's first advantages are not those of an untrained critic.

The demonstrator acts on the raw observations (``VecNormalize.get_original_obs``); the
policy is fitted on the same observations normalised with the statistics at the end of the
demonstrations. The policy's ``log_std`` is left as it was. PPO then trains from the cloned
policy as usual (its first ``learn`` resets the env). The demonstrations are seeded by the run's env (they are the first
episodes of the run's seeds), and the minibatches by ``seed``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from uav_pursuit_env.sim.errors import ConfigError

__all__ = ["BC_TEACHERS", "BCSettings", "clone", "demonstrate"]

BC_TEACHERS = ("tracker", "shielded")
"""What the policy is fitted to: the tracker's command, or the command the shield flies."""


@dataclass(frozen=True)
class BCSettings:
    """``steps`` agent-steps of demonstrations by the tracker at ``alpha``, fitted for
    ``epochs`` passes in minibatches of ``batch_size``, fitted to ``teacher`` (one of
    :data:`BC_TEACHERS`)."""

    steps: int
    alpha: float = 0.0
    epochs: int = 10
    batch_size: int = 4096
    lr: float = 1e-3
    teacher: str = "tracker"

    def __post_init__(self) -> None:
        for name, low in (("steps", 1), ("epochs", 1), ("batch_size", 2)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                raise ConfigError(f"behaviour cloning {name} must be a whole number >= {low}, got {v!r}")
        for name in ("alpha", "lr"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v < 0:
                raise ConfigError(f"behaviour cloning {name} must be a finite number >= 0, got {v!r}")
        if self.lr == 0:
            raise ConfigError("behaviour cloning lr must be > 0")
        if self.teacher not in BC_TEACHERS:
            raise ConfigError(f"behaviour cloning teacher must be one of {', '.join(BC_TEACHERS)}, "
                              f"got {self.teacher!r}")

    def to_dict(self) -> dict:
        return {"steps": self.steps, "alpha": float(self.alpha), "epochs": self.epochs,
                "batch_size": self.batch_size, "lr": float(self.lr), "teacher": self.teacher}


def demonstrate(env, expert, steps: int, gamma: float, flown: bool = False):
    """Run ``expert`` (raw observations ``(n, D)`` -> actions ``(n, 2)``) on the VecEnv stack
    ``env`` (VecNormalize outermost, or none) for at least ``steps`` agent-steps; returns the
    raw observations, the actions and the discounted returns of the (normalised, if ``env``
    normalises) rewards, one row per agent-step. The actions are the expert's, or with
    ``flown`` the ones the stack's shield (:class:`training.safe.SafeVecEnv`) applied."""
    from stable_baselines3.common.vec_env import VecNormalize

    from .safe import find_safe_env

    safe = find_safe_env(env) if flown else None
    if flown and (safe is None or safe.filter is None):
        raise ConfigError("behaviour cloning of the shielded tracker needs a shield in the run's env (--shield)")
    norm = env if isinstance(env, VecNormalize) else None
    n = env.num_envs
    T = max(1, math.ceil(steps / n))
    obs = env.reset()
    raw_obs, acts, rews, dones = [], [], [], []
    for _ in range(T):
        raw = norm.get_original_obs() if norm is not None else obs
        a = np.clip(np.asarray(expert(raw), dtype=np.float64).reshape(n, -1), -1.0, 1.0)
        obs, _, done, _ = env.step(a)
        if safe is not None:
            a = safe.last_actions
        r = norm.get_original_reward() if norm is not None else _
        raw_obs.append(np.asarray(raw, dtype=np.float32).copy())
        acts.append(a.astype(np.float32))
        rews.append(np.asarray(r, dtype=np.float64).copy())
        dones.append(np.asarray(done, dtype=bool).copy())
    rews_a = np.stack(rews)
    if norm is not None and norm.norm_reward:  # scale as PPO will see the rewards
        rews_a = rews_a / np.sqrt(norm.ret_rms.var + norm.epsilon)
    ret = np.zeros_like(rews_a)
    acc = np.zeros(n)
    for t in range(T - 1, -1, -1):
        acc = rews_a[t] + gamma * acc * (~dones[t])
        ret[t] = acc
    return np.concatenate(raw_obs), np.concatenate(acts), ret.reshape(-1).astype(np.float32)


def clone(model, settings: BCSettings, seed: int = 0) -> dict:
    """Fit ``model`` (an SB3 PPO on its training env) to the teacher's demonstrations; returns
    the final mean squared errors (``action_mse``, ``value_mse``), the sample count and, for
    the ``shielded`` teacher, the share of demonstrated actions the shield changed
    (``changed``)."""
    import torch
    from stable_baselines3.common.vec_env import VecNormalize

    from baselines import CollisionAvoidanceTracker

    env = model.get_env()
    cfg = getattr(env.unwrapped, "config", None)
    if cfg is None:
        raise ConfigError("behaviour cloning needs the native VecEnv (its env config)")
    tracker = CollisionAvoidanceTracker(cfg, alpha=float(settings.alpha))
    flown = settings.teacher == "shielded"
    raw, act, ret = demonstrate(env, tracker.act_batch, settings.steps, float(model.gamma), flown=flown)
    obs = env.normalize_obs(raw) if isinstance(env, VecNormalize) else raw
    policy = model.policy
    dev = policy.device
    o_t = torch.as_tensor(np.asarray(obs, dtype=np.float32), device=dev)
    a_t = torch.as_tensor(act, device=dev)
    r_t = torch.as_tensor(ret, device=dev)
    params = [p for name, p in policy.named_parameters() if name != "log_std"]
    opt = torch.optim.Adam(params, lr=float(settings.lr))
    gen = torch.Generator().manual_seed(int(seed))
    m = len(o_t)
    policy.set_training_mode(True)
    a_loss = v_loss = float("nan")
    for _ in range(settings.epochs):
        perm = torch.randperm(m, generator=gen)
        for k in range(0, m, settings.batch_size):
            idx = perm[k:k + settings.batch_size]
            mean = policy.get_distribution(o_t[idx]).distribution.mean
            value = policy.predict_values(o_t[idx]).reshape(-1)
            la = torch.mean((mean - a_t[idx]) ** 2)
            lv = torch.mean((value - r_t[idx]) ** 2)
            opt.zero_grad()
            (la + 0.5 * lv).backward()
            opt.step()
            a_loss, v_loss = la.item(), lv.item()
    policy.set_training_mode(False)
    from .safe import find_safe_env

    safe = find_safe_env(env)
    changed = safe.pop_stats()["intervention_rate"] if safe is not None else math.nan
    out = {"action_mse": a_loss, "value_mse": v_loss, "samples": int(m)}
    if flown:
        out["changed"] = float(changed)
    return out
