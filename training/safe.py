"""Safe learning: a safety shield in the training loop and a Lagrangian collision cost.

:class:`SafeVecEnv` wraps the native VecEnv (:class:`uav_pursuit_env.envs.vector.UAVPursuitVecEnv`,
inside any ``VecNormalize``, so it sees raw observations and rewards):

* **shield** (``filter=`` an object with ``filter_actions(obs (n, D), actions (n, 2)) ->
  (actions (n, 2), changed (n,))``, e.g. :class:`ShieldFilter` around
  :class:`baselines.SafetyShield`): before every env step, each sub-env's action is
  replaced by the shielded action computed from that UAV's own current observation (the
  VecEnv's current observation row). Rows the shield leaves unchanged are passed on bit
  for bit. The fraction of changed actions is the *intervention rate*; with ``penalty > 0``
  each changed action costs ``penalty`` in that sub-env's reward. The learner's rollout
  buffer keeps the policy's own (nominal) action: the shield is part of the environment
  it learns in, and the deployed policy is nominal + shield (see
  :class:`training.policy.LearnedPolicy`).
* **Lagrangian** (``lagrange=`` a :class:`Lagrange`): every agent-step's reward gets
  ``-lambda * cost_t`` (wrapper-level: the env config is unchanged); after each rollout
  ``lambda <- max(0, lambda + lr (J_c - C))`` with ``J_c`` the mean episode cost of the
  episodes finished in that rollout (no finished episode: no update).

**Cost.** :func:`step_costs` is the one place the safety cost is defined: today the
collision pair-steps the core counts in the step (its ``collisions`` counter, pairs of
UAVs closer than ``collision_distance`` within the step), charged to every UAV of that
env, so the episode cost is the episode's ``episode_metrics["collisions"]``
(:func:`episode_cost`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnvWrapper

from uav_pursuit_env.sim.errors import ConfigError, InputError

__all__ = [
    "Lagrange",
    "SafeVecEnv",
    "ShieldFilter",
    "episode_cost",
    "find_safe_env",
    "make_shield",
    "parse_shield_options",
    "step_costs",
]


# ---------------------------------------------------------------------------------- cost
def episode_cost(metrics: dict) -> float:
    """The safety cost of a finished episode from its ``episode_metrics``."""
    return float(metrics["collisions"])


def step_costs(collisions_before: np.ndarray, collisions_after: np.ndarray, done_env: np.ndarray,
               infos: list[dict], per_env: int) -> np.ndarray:
    """Per-env safety cost of one step ``(n_envs,)``: the core's collision pair-steps added
    in the step (for an env that just finished and was reset, from its episode metrics)."""
    cost = (collisions_after - collisions_before).astype(np.float64)
    for e in np.flatnonzero(done_env):
        cost[e] = episode_cost(infos[e * per_env]["episode_metrics"]) - float(collisions_before[e])
    return cost


# ---------------------------------------------------------------------------------- shield
def parse_shield_options(items: list[str] | None) -> dict[str, Any]:
    """``["key=value", ...]`` -> options; values are read as YAML scalars (numbers, bools,
    strings). Raises :class:`ConfigError` on a malformed item."""
    import yaml

    out: dict[str, Any] = {}
    for item in items or ():
        key, sep, text = str(item).partition("=")
        key = key.strip()
        if not sep or not key:
            raise ConfigError(f"--shield-opt takes key=value, got {item!r}")
        try:
            val = yaml.safe_load(text)
        except yaml.YAMLError:
            val = text
        if isinstance(val, float) and math.isnan(val):
            raise ConfigError(f"--shield-opt {key}: NaN is not a valid value")
        out[key] = val
    return out


def _no_nominal(obs):  # the shield is only used through filter_body here
    raise InputError("this shield filters given actions only (filter_actions)")


def make_shield(name: str, config, options: dict[str, Any] | None = None, nominal=None):
    """A :class:`baselines.SafetyShield` with filter ``name`` (bad names or options raise
    :class:`ConfigError` / :class:`~uav_pursuit_env.sim.errors.UnknownConfigKeyError`)."""
    try:
        from baselines import SafetyShield
    except ImportError as exc:  # pragma: no cover - baselines is part of the repo
        raise ConfigError(f"the safety shield is not available: {exc}") from None
    return SafetyShield(nominal if nominal is not None else _no_nominal, config, filter=name, **dict(options or {}))


class ShieldFilter:
    """``filter_actions`` over :meth:`baselines.SafetyShield.filter_body` (normalised
    actions in, normalised actions out, unchanged rows bit for bit)."""

    def __init__(self, shield):
        self.shield = shield

    def filter_actions(self, obs: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        act, changed, _ = self.shield.filter_body(obs, actions)
        return np.asarray(act, dtype=np.float64), np.asarray(changed, dtype=bool)


# ---------------------------------------------------------------------------------- Lagrange
@dataclass
class Lagrange:
    """Dual ascent on the collision-cost weight: ``lam <- max(0, lam + lr (J_c - limit))``."""

    cost_limit: float
    lr: float = 0.05
    lam: float = 0.0

    def __post_init__(self) -> None:
        for name in ("cost_limit", "lr", "lam"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v < 0:
                raise ConfigError(f"lagrangian {name} must be a finite number >= 0, got {v!r}")
            setattr(self, name, float(v))

    def update(self, mean_cost: float) -> float:
        """One dual-ascent step from a rollout's mean episode cost; returns the new lambda."""
        if not math.isfinite(mean_cost):
            raise InputError(f"mean episode cost must be finite, got {mean_cost!r}")
        self.lam = max(0.0, self.lam + self.lr * (float(mean_cost) - self.cost_limit))
        return self.lam


# ---------------------------------------------------------------------------------- wrapper
class SafeVecEnv(VecEnvWrapper):
    """Shield and/or Lagrangian cost around the native VecEnv (see the module docstring)."""

    def __init__(self, venv, filter=None, penalty: float = 0.0, lagrange: Lagrange | None = None):
        super().__init__(venv)
        if filter is not None and not callable(getattr(filter, "filter_actions", None)):
            raise InputError(f"filter must have filter_actions(obs, actions), got {type(filter).__name__}")
        if isinstance(penalty, bool) or not math.isfinite(float(penalty)) or float(penalty) < 0:
            raise ConfigError(f"shield penalty must be a finite number >= 0, got {penalty!r}")
        self.filter = filter
        self.penalty = float(penalty)
        self.lagrange = lagrange
        core = getattr(venv, "core", None)
        if lagrange is not None and core is None:
            raise InputError("the Lagrangian cost needs the native VecEnv (its core's collision counter)")
        self.core = core
        self.per_env = int(getattr(venv, "per_env", 1))
        self._obs: np.ndarray | None = None
        self._changed = np.zeros(self.num_envs, dtype=bool)
        #: the actions of the last step as the env applies them (clipped to the box)
        self.last_actions: np.ndarray | None = None
        # since the last :meth:`pop_stats`
        self.n_actions = 0
        self.n_changed = 0
        self.finished_costs: list[float] = []

    def reset(self) -> np.ndarray:
        self._obs = self.venv.reset()
        return self._obs

    def step_async(self, actions: np.ndarray) -> None:
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != (self.num_envs, 2):
            raise InputError(f"actions must have shape ({self.num_envs}, 2), got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise InputError("actions must be finite (got NaN or inf)")
        if self.filter is not None:
            if self._obs is None:
                raise RuntimeError("step_async() before reset()")
            nominal = np.clip(a, -1.0, 1.0)  # what the env would apply (Box semantics)
            filtered, changed = self.filter.filter_actions(self._obs, nominal)
            changed = np.asarray(changed, dtype=bool).reshape(self.num_envs)
            a = a.copy()
            a[changed] = np.asarray(filtered, dtype=np.float64).reshape(self.num_envs, 2)[changed]
            self._changed = changed
            self.n_actions += self.num_envs
            self.n_changed += int(changed.sum())
        if self.core is not None:
            self._coll_before = self.core.collisions.copy()
        self.last_actions = np.clip(a, -1.0, 1.0)
        self.venv.step_async(a)

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        rewards = np.asarray(rewards, dtype=np.float32).copy()
        if self.filter is not None and self.penalty > 0:
            rewards -= np.float32(self.penalty) * self._changed.astype(np.float32)
        if self.lagrange is not None:
            done_env = np.asarray(dones).reshape(-1, self.per_env)[:, 0]
            cost = step_costs(self._coll_before, self.core.collisions, done_env, infos, self.per_env)
            for e in np.flatnonzero(done_env):
                self.finished_costs.append(episode_cost(infos[e * self.per_env]["episode_metrics"]))
            sub_cost = np.repeat(cost, self.per_env)
            if self.lagrange.lam > 0:
                rewards -= (self.lagrange.lam * sub_cost).astype(np.float32)
            for i in np.flatnonzero(sub_cost):
                infos[i]["safety_cost"] = float(sub_cost[i])
        self._obs = obs
        return obs, rewards, dones, infos

    # ------------------------------------------------------------------------------ stats
    def pop_stats(self) -> dict[str, float]:
        """Intervention rate and mean finished-episode cost since the last call (``nan``
        when undefined), and clear them."""
        rate = self.n_changed / self.n_actions if self.n_actions else math.nan
        cost = float(np.mean(self.finished_costs)) if self.finished_costs else math.nan
        self.n_actions = self.n_changed = 0
        self.finished_costs = []
        return {"intervention_rate": rate, "episode_cost": cost}

    def state(self) -> dict[str, Any]:
        """What a checkpoint keeps (the Lagrange multiplier)."""
        return {"lambda": self.lagrange.lam} if self.lagrange is not None else {}


def find_safe_env(env) -> SafeVecEnv | None:
    """The :class:`SafeVecEnv` in a chain of VecEnv wrappers, if any."""
    while env is not None:
        if isinstance(env, SafeVecEnv):
            return env
        env = getattr(env, "venv", None)
    return None


# ------------------------------------------------------------------------------ a run's safety section
def resolve_safety(args, env_cfg) -> dict[str, Any] | None:
    """The ``safety`` section of a new run's config from the flags (checked by building
    the shield), or ``None`` without --shield/--lagrangian."""
    opts = parse_shield_options(args.shield_opts)
    if args.shield is None and (opts or args.shield_penalty is not None):
        raise ConfigError("--shield-opt and --shield-penalty need --shield")
    lag_flags = [f for f, v in (("--cost-limit", args.cost_limit), ("--lagrange-lr", args.lagrange_lr),
                                ("--lagrange-init", args.lagrange_init)) if v is not None]
    if not args.lagrangian and lag_flags:
        raise ConfigError(f"{', '.join(lag_flags)} need(s) --lagrangian")
    if args.lagrangian and args.cost_limit is None:
        raise ConfigError("--lagrangian needs --cost-limit")
    if args.shield is None and not args.lagrangian:
        return None
    out: dict[str, Any] = {"shield": None, "shield_options": {}, "shield_penalty": 0.0, "lagrangian": None}
    if args.shield is not None:
        shield = make_shield(args.shield, env_cfg, opts)
        out.update(shield=args.shield, shield_options=plain(dict(shield.options)),
                   shield_penalty=float(args.shield_penalty or 0.0))
        if not math.isfinite(out["shield_penalty"]) or out["shield_penalty"] < 0:
            raise ConfigError(f"--shield-penalty must be a finite number >= 0, got {args.shield_penalty}")
    if args.lagrangian:
        lag = Lagrange(cost_limit=float(args.cost_limit),
                       lr=0.05 if args.lagrange_lr is None else float(args.lagrange_lr),
                       lam=0.0 if args.lagrange_init is None else float(args.lagrange_init))
        out["lagrangian"] = {"cost_limit": lag.cost_limit, "lr": lag.lr, "init": lag.lam}
    return out


def plain(v):
    """numpy scalars -> Python scalars (for YAML)."""
    if isinstance(v, dict):
        return {k: plain(x) for k, x in v.items()}
    if isinstance(v, np.generic):
        return v.item()
    return v


def safe_env(venv, env_cfg, safety: dict[str, Any]):
    """``venv`` in the :class:`training.safe.SafeVecEnv` described by a ``safety`` section."""
    filt, penalty, lag = safety_parts(env_cfg, safety)
    return SafeVecEnv(venv, filter=filt, penalty=penalty, lagrange=lag)


def safety_parts(env_cfg, safety: dict[str, Any]):
    """``(filter or None, shield penalty, Lagrange or None)`` of a ``safety`` section
    (:class:`ConfigError` if it is malformed)."""
    if not isinstance(safety, dict):
        raise ConfigError(f"the safety section must be a mapping, got {type(safety).__name__}")
    unknown = sorted(set(safety) - {"shield", "shield_options", "shield_penalty", "lagrangian"})
    if unknown:
        raise ConfigError(f"unknown key(s) {unknown} in the safety section")
    filt = None
    if safety.get("shield"):
        filt = ShieldFilter(make_shield(safety["shield"], env_cfg, safety.get("shield_options") or {}))
    lag = None
    if safety.get("lagrangian"):
        lg = safety["lagrangian"]
        if not isinstance(lg, dict) or "cost_limit" not in lg:
            raise ConfigError(f"the safety section's lagrangian must be a mapping with cost_limit, got {lg!r}")
        lag = Lagrange(cost_limit=lg["cost_limit"], lr=lg.get("lr", 0.05), lam=lg.get("init", 0.0))
    penalty = safety.get("shield_penalty") or 0.0
    if isinstance(penalty, bool) or not isinstance(penalty, int | float) or not math.isfinite(penalty) or penalty < 0:
        raise ConfigError(f"shield_penalty must be a finite number >= 0, got {penalty!r}")
    return filt, float(penalty), lag


