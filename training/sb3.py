"""The SB3 route of ``uav-pursuit train``: a policy shared by all UAVs, trained with
Stable-Baselines3 (PPO or SAC) on the native batched VecEnv (:mod:`uav_pursuit_env.envs.vector`).

:func:`run` is :func:`plan_run` (resolve and check, nothing written), :func:`build_model`
(build or load the model, nothing written), then :func:`training.runs.run_segment`
(under the folder's lock: :func:`~training.runs.write_config`, :func:`learn`,
:func:`record`). The run folder, its lock, segments, interrupts and resume rules are
:mod:`training.runs` (shared with the RLlib route); the command's behaviour is documented
in :mod:`training.train`.

**Steps.** SB3 trains in whole rollouts (PPO ``n_steps`` x sub-envs, SAC ``train_freq`` x
sub-envs agent-steps), so a segment ends at the first whole rollout at or above the
target (:func:`expected_end`; a ``note:`` says so). **Checkpoints** are taken between
rollouts, after the update, every ``checkpoint_freq`` agent-steps, and at the end of a
segment; ``--keep-checkpoints N`` keeps the newest ``N``. **Resume** loads the newest intact
checkpoint (:func:`build_model` skips unreadable ones, with a note). SAC checkpoints hold
the networks but not the replay buffer: a resumed SAC run refills it.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections import deque
from dataclasses import replace
from pathlib import Path
from typing import Any

from uav_pursuit_env.evaluation.cli_args import MAX_SEED, env_config_from_args, env_config_from_mapping
from uav_pursuit_env.sim.errors import ConfigError, InputError

from . import hyperparams as H
from .algos import algo_class
from .runs import (
    Interrupts,
    RunPlan,
    Segment,
    SegmentLog,
    atomic_write,
    check_new_folder,
    check_not_behind,
    checkpoint_path,
    checkpoints,
    latest_checkpoint,
    mark_complete,
    note_skipped,
    open_resume,
    prune_checkpoints,
    read_info,
    report_finished,
    run_segment,
    saved_num_timesteps,
    vecnormalize_path,
    with_keep_checkpoints,
    write_json,
)
from .safe import resolve_safety, safe_env, safety_parts


def save_checkpoint(model, run_dir: Path) -> Path:
    """``checkpoints/ckpt_<model.num_timesteps>.zip`` and its VecNormalize stats, atomically
    (stats first, so a checkpoint never lacks them)."""
    from stable_baselines3.common.vec_env import VecNormalize

    steps = int(model.num_timesteps)
    ck = checkpoint_path(run_dir, steps)
    ck.parent.mkdir(parents=True, exist_ok=True)
    env = model.get_env()
    if isinstance(env, VecNormalize):
        atomic_write(vecnormalize_path(ck), lambda p: env.save(str(p)))
    _save_safe_state(env, ck)
    atomic_write(ck, lambda p: model.save(p), suffix=".zip")
    return ck


def safe_state_path(ckpt: Path) -> Path:
    """``safe_<steps>.json`` beside checkpoint ``ckpt_<steps>.zip`` (the Lagrange multiplier)."""
    return Path(ckpt).with_name(Path(ckpt).stem.replace("ckpt_", "safe_") + ".json")


def _save_safe_state(env, ck: Path) -> None:
    from .safe import find_safe_env

    safe = find_safe_env(env)
    if safe is not None and safe.state():
        write_json(safe_state_path(ck), safe.state())


def _make_callbacks(run_dir: Path, checkpoint_freq: int, n_uavs: int, guard: Interrupts, on_checkpoint):
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.logger import TensorBoardOutputFormat

    class EnvMetricsCallback(BaseCallback):
        """Logs the env's episode metrics (from ``infos[i]["episode_metrics"]``)."""

        def __init__(self):
            super().__init__()
            self.buf: deque = deque(maxlen=100)
            self.by_mode: dict[str, deque] = {}  # a mix of evader modes (training.mixed): per mode

        def _on_training_start(self) -> None:
            for fmt in self.logger.output_formats:
                if isinstance(fmt, TensorBoardOutputFormat):
                    fmt.writer.add_custom_scalars(
                        {
                            "UAV pursuit": {
                                "tracking cost (m^2 s)": ["Multiline", ["env/tracking_cost"]],
                                "RMS distance (m)": ["Multiline", ["env/rms_distance"]],
                                "min separation (m)": [
                                    "Multiline",
                                    ["env/min_separation_mean", "env/min_separation_worst"],
                                ],
                                "collisions per episode": ["Multiline", ["env/collisions"]],
                                "episode return": ["Multiline", ["rollout/ep_rew_mean"]],
                            }
                        }
                    )
                    fmt.writer.flush()

        def _on_step(self) -> bool:
            new = False
            for i, info in enumerate(self.locals.get("infos", ())):
                em = info.get("episode_metrics")
                if em is not None and i % n_uavs == 0:  # one record per env, not per UAV
                    self.buf.append(em)
                    if "evader" in info:
                        self.by_mode.setdefault(str(info["evader"]), deque(maxlen=100)).append(em)
                    new = True
            if new:
                import numpy as np

                b = self.buf
                self.logger.record("env/tracking_cost", float(np.mean([m["tracking_cost"] for m in b])))
                self.logger.record("env/rms_distance", float(np.mean([m["rms_distance"] for m in b])))
                ms = [m["min_separation"] for m in b]
                self.logger.record("env/min_separation_mean", float(np.mean(ms)))
                self.logger.record("env/min_separation_worst", float(np.min(ms)))
                self.logger.record("env/collisions", float(np.mean([m["collisions"] for m in b])))
                for mode, mb in self.by_mode.items():
                    self.logger.record(f"env/{mode}/tracking_cost", float(np.mean([m["tracking_cost"] for m in mb])))
                    self.logger.record(f"env/{mode}/min_separation_mean",
                                       float(np.mean([m["min_separation"] for m in mb])))
            return True

    class Checkpointer(BaseCallback):
        """A checkpoint between rollouts (after the update) every ``freq`` agent-steps
        (``0``: none); remembers the steps the model has been trained on."""

        def __init__(self, freq: int):
            super().__init__()
            self.freq = int(freq)
            self.last = 0
            self.trained_steps = 0

        def _on_training_start(self) -> None:
            self.last = self.trained_steps = int(self.model.num_timesteps)

        def _on_rollout_start(self) -> None:
            self.trained_steps = steps = int(self.model.num_timesteps)
            if self.freq > 0 and steps - self.last >= self.freq:
                with guard.saving():
                    save_checkpoint(self.model, run_dir)
                    self.last = steps
                    on_checkpoint(steps)
                guard.raise_if_pressed()

        def _on_step(self) -> bool:
            return True

        def _on_training_end(self) -> None:
            guard.disarm()  # from here on a Ctrl-C is deferred: the final save follows
            self.trained_steps = int(self.model.num_timesteps)

    class SafetyCallback(BaseCallback):
        """After each rollout: logs ``safety/intervention_rate``, ``safety/episode_cost`` and
        ``safety/lambda``, and takes the Lagrange multiplier's dual-ascent step."""

        def _on_rollout_end(self) -> None:
            from .safe import find_safe_env

            safe = find_safe_env(self.model.get_env())
            if safe is None:
                return
            st = safe.pop_stats()
            if safe.filter is not None and not math.isnan(st["intervention_rate"]):
                self.logger.record("safety/intervention_rate", st["intervention_rate"])
            if not math.isnan(st["episode_cost"]):
                self.logger.record("safety/episode_cost", st["episode_cost"])
            if safe.lagrange is not None:
                if not math.isnan(st["episode_cost"]):
                    safe.lagrange.update(st["episode_cost"])
                self.logger.record("safety/lambda", safe.lagrange.lam)

        def _on_step(self) -> bool:
            return True

    return EnvMetricsCallback(), Checkpointer(checkpoint_freq), SafetyCallback()


def make_env(env_cfg, n_envs: int, seed: int, normalize, gamma: float = 0.99, safety: dict | None = None,
             evaders=None):
    """The native VecEnv (with ``evaders``, a list of evader modes: a
    :class:`training.mixed.MixedVecEnv` of one per mode), in a
    :class:`training.safe.SafeVecEnv` if ``safety`` asks for a shield or a Lagrangian cost,
    then in VecNormalize if asked (``True`` or a kwargs dict)."""
    from stable_baselines3.common.vec_env import VecNormalize

    from uav_pursuit_env.envs.vector import UAVPursuitVecEnv

    if evaders:
        from .mixed import MixedVecEnv

        venv = MixedVecEnv(env_cfg, evaders, num_envs=n_envs, seed=seed)
    else:
        venv = UAVPursuitVecEnv(env_cfg, num_envs=n_envs, seed=seed)
    if safety:
        venv = safe_env(venv, env_cfg, safety)
    if normalize:
        kw = {"norm_obs": True, "norm_reward": True, "clip_obs": 10.0}
        if isinstance(normalize, dict):
            kw.update(normalize)
        kw.setdefault("gamma", gamma)  # reward scaling uses the algorithm's discount
        try:
            venv = VecNormalize(venv, **kw)
        except TypeError as exc:
            raise ConfigError(f"invalid normalize settings {normalize!r}: {exc}") from None
    return venv


def rollout_unit(model) -> tuple[int, str] | None:
    """The agent-steps SB3 adds per iteration of ``learn`` and how they arise, or ``None``
    if unknown (episode-based ``train_freq``)."""
    from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
    from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
    from stable_baselines3.common.type_aliases import TrainFrequencyUnit

    n = int(model.n_envs)
    if isinstance(model, OnPolicyAlgorithm):
        return int(model.n_steps) * n, f"n_steps {model.n_steps} x {n} sub-envs"
    if isinstance(model, OffPolicyAlgorithm):
        tf = model.train_freq
        if getattr(tf, "unit", None) == TrainFrequencyUnit.STEP:
            return int(tf.frequency) * n, f"train_freq {tf.frequency} x {n} sub-envs"
    return None


def expected_end(start: int, target: int, unit: int | None) -> int | None:
    """Where ``learn`` from ``start`` towards ``target`` stops: the first whole rollout at
    or above the target."""
    if target <= start:
        return start
    if not unit:
        return None
    return start + math.ceil((target - start) / unit) * unit


def plan_run(args: argparse.Namespace, command: str) -> RunPlan:
    """Resolve the run from the parsed flags (a new run, or ``--resume``) and check it."""
    if getattr(args, "num_env_runners", None) is not None:
        raise ConfigError("--num-env-runners applies to --algo rllib-ppo only")
    if getattr(args, "address", None) is not None:
        raise ConfigError("--address applies to --algo rllib-ppo only (SB3 trains in this process)")
    plan = _plan_resume(args, command) if args.resume is not None else _plan_new(args, command)
    return with_keep_checkpoints(plan, args)


def _check_counts(hp: dict[str, Any]) -> None:
    for key, low in (("n_envs", 1), ("n_timesteps", 1), ("checkpoint_freq", 0)):
        val = H._int(hp[key], key)
        if val < low:
            raise ConfigError(f"{key} must be >= {low}, got {hp[key]}")
        hp[key] = val


def check_train_memory(env_cfg, hp: dict[str, Any]) -> None:
    """Refuse a run whose estimated memory exceeds the limit
    (:func:`uav_pursuit_env.evaluation.resources.train_bytes`), before anything is built."""
    from uav_pursuit_env.evaluation.resources import check_memory, train_bytes

    try:
        need = train_bytes(env_cfg, hp)
    except (TypeError, ValueError, KeyError, AttributeError):  # malformed values: their own check reports them
        return
    subs = int(hp["n_envs"]) * env_cfg.n_uavs
    check_memory(need, f"train with --num-envs {hp['n_envs']} ({subs} sub-envs of {env_cfg.n_uavs} UAVs"
                       + (f", buffer_size {hp.get('buffer_size')}" if hp.get("algo") == "sac" else
                          f", n_steps {hp.get('n_steps')}") + ")",
                 "use fewer --num-envs (or a smaller n_steps / buffer_size / net_arch)")


def _plan_new(args: argparse.Namespace, command: str) -> RunPlan:
    hp = H.resolve(args.algo, H.load_yaml(args.hyperparams) if args.hyperparams else {})
    for key, val in (
        ("n_envs", args.num_envs),
        ("n_timesteps", args.total_timesteps),
        ("checkpoint_freq", args.checkpoint_freq),
    ):
        if val is not None:
            hp[key] = int(val)
    if getattr(args, "evaders", None) is not None:
        if args.evader is not None:
            raise ConfigError("--evader and --evaders exclude each other (one mode, or a mix)")
        hp["evaders"] = args.evaders
    _check_counts(hp)
    env_defaults = hp.pop("env", None) or {}
    if not isinstance(env_defaults, dict):
        raise ConfigError(f"the hyperparameter file's env section must be a mapping, got {type(env_defaults).__name__}")
    forced = {k: v for k, v in (("n_uavs", args.n_uavs), ("evader", args.evader)) if v is not None}
    if "evaders" in hp:  # a mix: the env config records its first mode
        hp["evaders"] = H.check_evaders(hp["evaders"], hp["n_envs"])
        forced["evader"] = hp["evaders"][0]
    env_cfg = env_config_from_args(args, defaults=env_defaults, forced=forced, forced_by="--n-uavs/--evader")
    if env_cfg.agent_target:
        raise ConfigError("evader='agent' needs a target policy; use training.adversarial")
    check_train_memory(env_cfg, hp)
    H.algo_kwargs(hp)  # unknown or malformed (out-of-range) hyperparameters fail now, not after writing
    seed = 0 if args.seed is None else int(args.seed)
    mode = "mixed" if len(hp.get("evaders") or ()) > 1 else env_cfg.evader
    run_dir = Path(args.out or Path("runs") / f"{hp['algo']}_{env_cfg.n_uavs}uav_{mode}_s{seed}")
    check_new_folder(run_dir, overwrite=args.overwrite)
    safety = resolve_safety(args, env_cfg)
    resolved = {
        "env": env_cfg.to_dict(),
        "hyperparams": hp,
        "seed": seed,
        "command": command,
        "versions": _versions(),
    }
    if safety is not None:
        resolved["safety"] = safety
    bc = _bc_settings(args, hp, safety)
    if bc is not None:
        resolved["bc"] = bc.to_dict()
    if args.init_from is not None:
        from .policy import resolve_model_path

        resolve_model_path(args.init_from)  # a missing model fails now
        resolved["init_from"] = str(args.init_from)
    return RunPlan(run_dir, env_cfg, hp, seed, resolved, command, overwrite=bool(args.overwrite),
                   init_from=args.init_from)


def _bc_settings(args: argparse.Namespace, hp: dict[str, Any], safety: dict[str, Any] | None = None):
    """The behaviour-cloning warm start of ``--bc-steps`` (``None`` without it)."""
    steps = getattr(args, "bc_steps", None)
    teacher = getattr(args, "bc_teacher", None)
    extra = [f for f, v in (("--bc-alpha", getattr(args, "bc_alpha", None)),
                            ("--bc-epochs", getattr(args, "bc_epochs", None)),
                            ("--bc-teacher", teacher)) if v is not None]
    if steps is None:
        if extra:
            raise ConfigError(f"{', '.join(extra)} need(s) --bc-steps")
        return None
    if hp["algo"] != "ppo":
        raise ConfigError(f"--bc-steps clones into a PPO policy; this run is {hp['algo']}")
    if teacher == "shielded" and (safety is None or safety.get("shield") is None):
        raise ConfigError("--bc-teacher shielded clones the commands the shield flies: give --shield")
    from .imitation import BCSettings

    return BCSettings(steps=int(steps), alpha=0.0 if args.bc_alpha is None else float(args.bc_alpha),
                      epochs=10 if args.bc_epochs is None else int(args.bc_epochs),
                      teacher=teacher or "tracker")


def _plan_resume(args: argparse.Namespace, command: str) -> RunPlan:
    run_dir, resolved = open_resume(args)
    cfg_path = run_dir / "config.yaml"
    saved = resolved["hyperparams"]
    try:
        if not isinstance(saved, dict):
            raise ConfigError(f"the hyperparams section must be a mapping, got {type(saved).__name__}")
        hp = H.resolve(saved.get("algo"), {k: v for k, v in saved.items() if k != "env"})
        if args.total_timesteps is not None:  # allowed: extend a finished run
            hp["n_timesteps"] = int(args.total_timesteps)
        if args.checkpoint_freq is not None:
            hp["checkpoint_freq"] = int(args.checkpoint_freq)
        _check_counts(hp)
        H.algo_kwargs(hp)
        env_cfg = env_config_from_mapping(resolved["env"], "env section")
        check_train_memory(env_cfg, hp)
        seed = resolved["seed"]
        if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= MAX_SEED:
            raise ConfigError(f"seed must be an integer in [0, {MAX_SEED}], got {seed!r}")
    except ConfigError as exc:
        raise ConfigError(f"cannot resume: {cfg_path}: {exc}") from None
    read_info(run_dir)  # a corrupt train_info.json fails now, not after training
    cands = tuple(checkpoints(run_dir))
    if not cands:
        raise InputError(f"cannot resume: no checkpoint in {run_dir / 'checkpoints'}")
    resolved = {**resolved, "hyperparams": hp}
    if resolved.get("safety") is not None:
        try:
            safety_parts(env_cfg, resolved["safety"])
        except ConfigError as exc:
            raise ConfigError(f"cannot resume: {cfg_path}: {exc}") from None
    return RunPlan(run_dir, env_cfg, hp, int(seed), resolved, command, resume=True, candidates=cands)


def _load_checkpoint(cls, steps: int, path: Path, venv, normalize: bool):
    """The model of checkpoint ``path`` on ``venv`` (the raw VecEnv), with its VecNormalize
    stats if ``normalize``; :class:`InputError` saying why it cannot be used."""
    from stable_baselines3.common.vec_env import VecNormalize

    inside = saved_num_timesteps(path)
    if inside != steps:
        raise InputError(f"it holds {inside} steps, not {steps}")
    env = venv
    if normalize:
        vn = vecnormalize_path(path)
        if not vn.is_file():
            raise InputError(f"its VecNormalize stats {vn.name} are missing")
        try:
            env = VecNormalize.load(str(vn), venv)
        except Exception as exc:  # noqa: BLE001 - any unpickling failure means corrupt
            raise InputError(f"its VecNormalize stats {vn.name} are corrupt ({type(exc).__name__})") from None
    try:
        return cls.load(str(path), env=env, device="cpu")
    except Exception as exc:  # noqa: BLE001 - zip/pickle/torch errors all mean corrupt
        raise InputError(f"it is corrupt or unreadable ({type(exc).__name__}: {str(exc)[:160]})") from None


def build_model(plan: RunPlan):
    """``(model, plan)``: a new SB3 model on a fresh VecEnv, or for a resume the newest
    intact checkpoint's (``plan.checkpoint`` and ``plan.skipped`` say which). Writes nothing."""
    from stable_baselines3.common.vec_env import VecNormalize

    hp = plan.hyperparams
    cls = algo_class(hp["algo"])
    venv = make_env(plan.env, hp["n_envs"], plan.seed, hp.get("normalize"), float(hp.get("gamma", 0.99)),
                    safety=plan.resolved.get("safety"), evaders=hp.get("evaders"))
    tb = str(plan.run_dir / "tb")
    if not plan.resume:
        kw = H.algo_kwargs(hp)
        policy = hp.get("policy", "MlpPolicy")
        try:
            model = cls(policy, venv, seed=plan.seed, device="cpu", verbose=0, tensorboard_log=tb, **kw)
        except (ValueError, TypeError, AssertionError, KeyError) as exc:
            raise ConfigError(f"invalid {hp['algo'].upper()} hyperparameters: {exc}") from None
        if plan.init_from is not None:
            _init_from(model, plan.init_from)
        if plan.resolved.get("bc"):
            from .imitation import BCSettings, clone

            bc = BCSettings(**plan.resolved["bc"])
            fit = clone(model, bc, seed=plan.seed)
            who = f"the tracker (alpha {bc.alpha:g})"
            if bc.teacher == "shielded":
                who = f"the shield around {who}, which changed {100 * fit['changed']:.1f} % of its commands,"
            print(f"behaviour cloning: {who} on {fit['samples']} "
                  f"agent-steps; action MSE {fit['action_mse']:.4f}, value MSE {fit['value_mse']:.4f}", flush=True)
        return model, plan
    raw = venv.venv if isinstance(venv, VecNormalize) else venv
    skipped: list[tuple[Path, str]] = []
    for steps, path in plan.candidates:
        try:
            model = _load_checkpoint(cls, steps, path, raw, bool(hp.get("normalize")))
        except InputError as exc:
            skipped.append((path, str(exc)))
            continue
        _restore_safe_state(model, path)
        model.set_random_seed((plan.seed + model.num_timesteps) % (MAX_SEED + 1))
        model.tensorboard_log = tb  # the saved path may be another folder's (a copied run)
        return model, replace(plan, checkpoint=(steps, path), skipped=tuple(skipped))
    why = "; ".join(f"{p.name}: {w}" for p, w in skipped)
    raise InputError(f"cannot resume: no intact checkpoint in {plan.run_dir / 'checkpoints'} ({why})")


def _restore_safe_state(model, ckpt: Path) -> None:
    """The Lagrange multiplier saved with checkpoint ``ckpt`` (``safe_<steps>.json``)."""

    from .safe import find_safe_env

    safe = find_safe_env(model.get_env())
    if safe is None or safe.lagrange is None:
        return
    path = safe_state_path(ckpt)
    from uav_pursuit_env.sim.userdata import parse_file

    try:
        lam = parse_file(path, path.name)["lambda"]  # under the input limits
    except (InputError, ValueError, KeyError, TypeError) as exc:
        raise InputError(f"its Lagrange state {path.name} is missing or corrupt ({type(exc).__name__})") from None
    if isinstance(lam, bool) or not isinstance(lam, int | float) or not math.isfinite(lam) or lam < 0:
        raise InputError(f"its Lagrange state {path.name} holds an invalid lambda {lam!r}")
    safe.lagrange.lam = float(lam)


def _init_from(model, source: str) -> None:
    """Copy ``source``'s policy weights (and its VecNormalize observation statistics) into
    the new ``model``; :class:`ConfigError` if the networks differ."""
    from stable_baselines3.common.vec_env import VecNormalize

    from .policy import LearnedPolicy

    src = LearnedPolicy(source)
    if type(src.model) is not type(model):
        raise ConfigError(
            f"--init-from {source}: a {type(src.model).__name__} model, this run is {type(model).__name__}"
        )
    try:
        model.policy.load_state_dict(src.model.policy.state_dict())
    except RuntimeError as exc:
        raise ConfigError(f"--init-from {source}: its network does not match this run's ({str(exc)[:200]})") from None
    env = model.get_env()
    if isinstance(env, VecNormalize) and src.obs_mean is not None:
        env.obs_rms.mean = src.obs_mean.copy()
        env.obs_rms.var = src.obs_var.copy()
        env.obs_rms.count = 1e6  # the source's statistics, not a fresh estimate


def learn(model, plan: RunPlan, progress: bool = True, guard: Interrupts | None = None,
          log: SegmentLog | None = None, callbacks: tuple = ()) -> Segment:
    """Train up to the plan's ``n_timesteps``, checkpointing; Ctrl-C stops after a checkpoint.
    ``callbacks``: further SB3 callbacks, run after this module's own (``tune`` reports with one)."""
    from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm

    guard = guard or Interrupts()
    hp = plan.hyperparams
    start, target = int(model.num_timesteps), int(hp["n_timesteps"])
    unit = rollout_unit(model)
    expected = expected_end(start, target, unit[0] if unit else None)
    if expected is not None and expected != max(start, target):
        print(f"note: {hp['algo'].upper()} trains in whole rollouts of {unit[0]} agent-steps ({unit[1]}): "
              f"--total-timesteps {target} trains to {expected}", file=sys.stderr)
    with guard.saving():
        log = log or SegmentLog(plan, start, target, expected)
    guard.log = log
    from .safe import find_safe_env

    safe = find_safe_env(model.get_env())

    def log_update(steps: int, status: str | None = None) -> None:
        if safe is not None and safe.lagrange is not None:
            log.rec["lambda"] = safe.lagrange.lam  # the multiplier saved with that checkpoint
        log.update(steps, status)
        prune_checkpoints(plan.run_dir, plan.keep_checkpoints, checkpoints)

    metrics_cb, ckpt_cb, safety_cb = _make_callbacks(plan.run_dir, int(hp["checkpoint_freq"]), plan.env.n_uavs, guard,
                                                     on_checkpoint=log_update)
    ckpt_cb.trained_steps = start
    print(f"training {plan.run_dir}: {start} -> {expected if expected is not None else target} agent-steps", flush=True)
    interrupted = bool(guard.pressed)
    if target > start and not interrupted:
        guard.arm()
        bar = _progress_callback(hp["algo"], start, expected if expected is not None else target, progress)
        try:
            model.learn(
                total_timesteps=target - start,
                callback=[metrics_cb, safety_cb, ckpt_cb, bar, *callbacks],
                progress_bar=False,
                reset_num_timesteps=not plan.resume,
                tb_log_name=hp["algo"],
            )
        except KeyboardInterrupt:
            interrupted = True
        finally:
            guard.disarm()
            if hasattr(bar, "bar"):
                bar.bar.close()  # also after Ctrl-C (close is idempotent)
    interrupted = interrupted or bool(guard.pressed)
    with guard.saving():
        if interrupted:
            print("interrupted: saving a checkpoint (further signals are ignored until it is written)",
                  file=sys.stderr, flush=True)
            if isinstance(model, OnPolicyAlgorithm):  # drop the unfinished rollout's steps
                model.num_timesteps = max(start, min(int(model.num_timesteps), int(ckpt_cb.trained_steps)))
        last = latest_checkpoint(plan.run_dir)
        if last is None or last[0] != int(model.num_timesteps):
            save_checkpoint(model, plan.run_dir)
        log_update(int(model.num_timesteps))
    return Segment(start, int(model.num_timesteps), log.wall_time_s, interrupted, log)


def _progress_callback(algo: str, start: int, end: int, enabled: bool):
    """The SB3 callback showing training in the project's one progress style, in agent-steps
    up to ``end``, where ``learn`` really stops (whole rollouts): the bar ends at 100 %."""
    from stable_baselines3.common.callbacks import BaseCallback

    from uav_pursuit_env.evaluation.progress import Progress

    class _Bar(BaseCallback):
        def _on_training_start(self) -> None:
            self.bar = Progress(end, algo, "agent-steps", enabled=enabled, initial=start)

        def _on_step(self) -> bool:
            self.bar.set(self.num_timesteps)
            return True

        def _on_training_end(self) -> None:
            self.bar.close()

    return _Bar()


def record(model, plan: RunPlan, seg: Segment, log: SegmentLog | None = None) -> None:
    """The final model (unless interrupted) and the segment's status in ``train_info.json``."""
    from stable_baselines3.common.vec_env import VecNormalize

    run_dir = plan.run_dir
    if not seg.interrupted:
        atomic_write(run_dir / "model.zip", lambda p: model.save(p), suffix=".zip")
        venv = model.get_env()
        if isinstance(venv, VecNormalize):
            atomic_write(run_dir / "vecnormalize.pkl", lambda p: venv.save(str(p)))
    log = log or seg.log
    if log is None:  # a Segment from elsewhere: append it now
        log = SegmentLog(plan, seg.start_steps, int(plan.hyperparams["n_timesteps"]), None)
    log.update(seg.end_steps, status="interrupted" if seg.interrupted else "finished")
    if not seg.interrupted:
        mark_complete(run_dir)
    print(
        f"{'stopped' if seg.interrupted else 'done'}: {seg.end_steps} agent-steps, "
        f"{seg.wall_time_s:.1f} s this segment; run folder {run_dir}"
    )


def final_steps(run_dir: Path) -> int | None:
    """The agent-steps of the run's final ``model.zip`` (``None``: no final model yet); an
    unreadable final model is an :class:`InputError` (it is never replaced unasked)."""
    path = Path(run_dir) / "model.zip"
    if not path.exists() and not path.is_symlink():
        return None
    try:
        return saved_num_timesteps(path)
    except InputError as exc:
        raise InputError(f"cannot resume: the final model is unreadable: {exc}; move it away to resume from the "
                         "checkpoints") from None


def run(args: argparse.Namespace, command: str, callbacks: tuple = ()) -> Path:
    """Train (or resume) an SB3 run and return the run folder; ``command`` is recorded with
    the run. ``callbacks``: further SB3 callbacks for :func:`learn`."""
    plan = plan_run(args, command)  # bad input fails here, before torch is even imported
    import torch

    torch.set_num_threads(max(1, int(args.threads)))
    final = final_steps(plan.run_dir) if plan.resume else None
    if final is not None and final >= int(plan.hyperparams["n_timesteps"]):
        report_finished(plan, final)  # decided by the final model itself, whatever the checkpoints hold
        return plan.run_dir
    model, plan = build_model(plan)
    if plan.resume:
        steps, used = plan.checkpoint
        note_skipped(plan)
        check_not_behind(plan, steps, final)
        print(f"resuming {plan.run_dir} from {used.name} at {steps} agent-steps")
    run_segment(plan, command, checkpoints,
                learn=lambda guard: learn(model, plan, progress=not args.no_progress, guard=guard,
                                          callbacks=tuple(callbacks)),
                record=lambda seg: record(model, plan, seg))
    return plan.run_dir


def _versions() -> dict[str, str]:
    import platform

    import stable_baselines3
    import torch

    return {
        "python": platform.python_version(),
        "stable_baselines3": str(stable_baselines3.__version__),
        "torch": str(torch.__version__),
    }


