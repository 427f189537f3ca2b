"""Train a policy shared by all UAVs with Stable-Baselines3 on the native batched VecEnv.

Usage (also ``uav-pursuit train``)::

    python -m training.train --n-uavs 2 --total-timesteps 2e6 --seed 0 --out runs/ppo_2uav
    python -m training.train --hyperparams training/configs/ppo_5uav.yaml --out runs/ppo_5uav
    python -m training.train --resume runs/ppo_2uav          # continue a killed run

Order of precedence: algorithm defaults (:mod:`training.hyperparams`) < the
``--hyperparams`` YAML < explicit command-line flags; for the env config: the YAML's
``env:`` section < ``--config`` < ``--set`` < ``--n-uavs``/``--evader``.

The run folder holds:

* ``config.yaml`` / ``config.json``: the resolved env config, hyperparameters, seed and
  the command line (``--resume`` reads ``config.yaml`` back);
* ``tb/``: TensorBoard logs; besides SB3's own scalars, ``env/tracking_cost``,
  ``env/rms_distance``, ``env/min_separation_mean|worst`` and ``env/collisions`` (mean over
  the last 100 finished episodes), grouped in a custom-scalars layout;
* ``checkpoints/ckpt_<steps>.zip`` every ``checkpoint_freq`` agent-steps, with
  ``vecnormalize_<steps>.pkl`` beside each (written atomically: a killed run loses at most
  one interval and never leaves a half-written checkpoint as the latest);
* ``model.zip`` (+ ``vecnormalize.pkl``) and ``train_info.json`` (wall time, steps/s) at
  the end.

SAC checkpoints hold the networks but not the replay buffer: a resumed SAC run refills it.

:func:`run` is four steps: :func:`plan_run` resolves and checks everything (a bad flag,
file, hyperparameter or checkpoint fails here or in :func:`build_model`, with nothing
written), then :func:`build_model`, :func:`learn` and :func:`record`. Ctrl-C during
``learn`` saves a checkpoint, records the segment and raises :class:`TrainingInterrupted`
(a ``KeyboardInterrupt``: the command exits 130).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from uav_pursuit_env.cli_args import (
    add_env_args,
    command_line,
    env_config_from_args,
    positive_int,
    prepare_out,
    report_errors,
)
from uav_pursuit_env.errors import ConfigError, InputError

from . import hyperparams as H
from .algos import ALGOS, algo_class
from .runs import checkpoint_path, latest_checkpoint, read_run_config, vecnormalize_path

PROG = "python -m training.train"

__all__ = ["RunPlan", "TrainingInterrupted", "build_model", "latest_checkpoint", "learn", "plan_run", "record", "run"]


class TrainingInterrupted(KeyboardInterrupt):
    """Ctrl-C during training, after the checkpoint and the segment were saved."""


# ---------------------------------------------------------------------------------- parser
def add_train_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--algo", choices=list(ALGOS), default=None, help="default: ppo (or the YAML's)")
    p.add_argument(
        "--hyperparams",
        type=Path,
        default=None,
        metavar="YAML",
        help="rl-baselines3-zoo style file, e.g. training/configs/ppo_2uav.yaml",
    )
    p.add_argument("--n-uavs", type=positive_int, default=None)
    p.add_argument("--evader", default=None, help="evader mode (default: the config's, worst_case)")
    p.add_argument("--num-envs", type=positive_int, default=None, help="scenario copies (sub-envs = num_envs * n_uavs)")
    p.add_argument("--total-timesteps", type=float, default=None, help="agent-steps, e.g. 2e6")
    p.add_argument("--checkpoint-freq", type=float, default=None, help="agent-steps between checkpoints")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="run folder (default runs/<algo>_<N>uav_<evader>_s<seed>)",
    )
    p.add_argument(
        "--resume",
        type=Path,
        default=None,
        metavar="RUN_DIR",
        help="continue RUN_DIR from its last checkpoint with its saved config",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--threads", type=positive_int, default=1, help="torch threads (default 1)")
    add_env_args(p)


# ---------------------------------------------------------------------------------- helpers
def _atomic(path: Path, write) -> None:
    tmp = path.with_name(path.name + ".tmp")
    write(tmp)
    os.replace(tmp, path)


def _save_model(model, path: Path) -> None:
    # SB3 appends ".zip" to a path without it; give the tmp file a .zip suffix explicitly
    tmp = path.with_name(path.stem + ".tmp.zip")
    model.save(tmp)
    os.replace(tmp, path)


def _make_callbacks(run_dir: Path, checkpoint_freq: int, n_uavs: int):
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.logger import TensorBoardOutputFormat
    from stable_baselines3.common.vec_env import VecNormalize

    class EnvMetricsCallback(BaseCallback):
        """Logs the env's episode metrics (from ``infos[i]["episode_metrics"]``)."""

        def __init__(self):
            super().__init__()
            self.buf: deque = deque(maxlen=100)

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
                    new = True
            if new:
                import numpy as np

                b = self.buf
                self.logger.record(
                    "env/tracking_cost", float(np.mean([m["tracking_cost"] for m in b]))
                )
                self.logger.record(
                    "env/rms_distance", float(np.mean([m["rms_distance"] for m in b]))
                )
                ms = [m["min_separation"] for m in b]
                self.logger.record("env/min_separation_mean", float(np.mean(ms)))
                self.logger.record("env/min_separation_worst", float(np.min(ms)))
                self.logger.record("env/collisions", float(np.mean([m["collisions"] for m in b])))
            return True

    class AtomicCheckpoint(BaseCallback):
        """Model (+ VecNormalize stats) every ``freq`` agent-steps, written atomically."""

        def __init__(self, freq: int):
            super().__init__()
            self.freq = max(1, int(freq))
            self.last = 0
            self.dir = run_dir / "checkpoints"

        def _on_training_start(self) -> None:
            self.dir.mkdir(parents=True, exist_ok=True)
            self.last = self.num_timesteps

        def save_now(self) -> None:
            steps = self.num_timesteps
            env = self.model.get_env()
            ckpt = checkpoint_path(run_dir, steps)
            if isinstance(env, VecNormalize):  # stats first, so a model never lacks them
                _atomic(vecnormalize_path(ckpt), lambda p: env.save(str(p)))
            _save_model(self.model, ckpt)
            self.last = steps

        def _on_step(self) -> bool:
            if self.num_timesteps - self.last >= self.freq:
                self.save_now()
            return True

    return EnvMetricsCallback(), AtomicCheckpoint(checkpoint_freq)


def make_env(env_cfg, n_envs: int, seed: int, normalize, gamma: float = 0.99):
    """The native VecEnv, wrapped in VecNormalize if asked (``True`` or a kwargs dict)."""
    from stable_baselines3.common.vec_env import VecNormalize

    from uav_pursuit_env.vector import UAVPursuitVecEnv

    venv = UAVPursuitVecEnv(env_cfg, num_envs=n_envs, seed=seed)
    if normalize:
        kw = {"norm_obs": True, "norm_reward": True, "clip_obs": 10.0}
        if isinstance(normalize, dict):
            kw.update(normalize)
        kw.setdefault("gamma", gamma)  # reward scaling uses the algorithm's discount
        venv = VecNormalize(venv, **kw)
    return venv


# ---------------------------------------------------------------------------------- steps
@dataclass(frozen=True)
class RunPlan:
    """One training segment, resolved and checked; nothing is written while planning."""

    run_dir: Path
    env: Any  # UAVPursuitConfig
    hyperparams: dict[str, Any]
    seed: int
    resolved: dict[str, Any]  # what config.yaml / config.json hold
    command: str  # the command line of this segment
    checkpoint: tuple[int, Path] | None = None  # (steps, path) to resume from; None: a new run

    @property
    def resumed(self) -> bool:
        return self.checkpoint is not None


@dataclass(frozen=True)
class Segment:
    """What one call of :func:`learn` did."""

    start_steps: int
    end_steps: int
    wall_time_s: float
    interrupted: bool


def plan_run(args: argparse.Namespace, command: str) -> RunPlan:
    """Resolve the run from the parsed flags (a new run, or ``--resume``) and check it."""
    return _plan_resume(args, command) if args.resume is not None else _plan_new(args, command)


def _plan_new(args: argparse.Namespace, command: str) -> RunPlan:
    hp = H.resolve(args.algo, H.load_yaml(args.hyperparams) if args.hyperparams else {})
    for key, val in (
        ("n_envs", args.num_envs),
        ("n_timesteps", args.total_timesteps),
        ("checkpoint_freq", args.checkpoint_freq),
    ):
        if val is not None:
            hp[key] = int(val)
    _check_counts(hp)
    forced = {k: v for k, v in (("n_uavs", args.n_uavs), ("evader", args.evader)) if v is not None}
    env_cfg = env_config_from_args(args, defaults=hp.pop("env", None), forced=forced)
    if env_cfg.agent_target:
        raise ConfigError("evader='agent' needs a target policy; use training.adversarial")
    H.algo_kwargs(hp)  # unknown or malformed hyperparameters fail now, not after writing
    seed = int(args.seed)
    run_dir = Path(args.out or Path("runs") / f"{hp['algo']}_{env_cfg.n_uavs}uav_{env_cfg.evader}_s{seed}")
    if latest_checkpoint(run_dir) is not None or (run_dir / "model.zip").exists():
        raise InputError(f"{run_dir} already holds a run; use --resume {run_dir} or another --out")
    resolved = {
        "env": env_cfg.to_dict(),
        "hyperparams": hp,
        "seed": seed,
        "command": command,
        "versions": _versions(),
    }
    return RunPlan(run_dir, env_cfg, hp, seed, resolved, command)


def _plan_resume(args: argparse.Namespace, command: str) -> RunPlan:
    from uav_pursuit_env import UAVPursuitConfig

    run_dir = Path(args.resume)
    if not run_dir.is_dir():
        raise InputError(f"cannot resume: run folder {run_dir} does not exist")
    try:
        resolved = read_run_config(run_dir / "config.yaml", require=("env", "hyperparams", "seed"))
    except InputError as exc:
        raise InputError(f"cannot resume: {exc}") from None
    hp = dict(resolved["hyperparams"])
    if args.total_timesteps is not None:  # allowed: extend a finished run
        hp["n_timesteps"] = int(args.total_timesteps)
    _check_counts(hp)
    try:
        env_cfg = UAVPursuitConfig.from_dict(resolved["env"])
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"cannot resume: the env config in {run_dir / 'config.yaml'} is invalid: {exc}") from exc
    ck = latest_checkpoint(run_dir)
    if ck is None:
        raise InputError(f"cannot resume: no checkpoint in {run_dir / 'checkpoints'}")
    vn = vecnormalize_path(ck[1])
    if hp.get("normalize") and not vn.exists():
        raise InputError(f"cannot resume: {vn} (VecNormalize stats of {ck[1].name}) is missing")
    resolved = {**resolved, "hyperparams": hp}
    return RunPlan(run_dir, env_cfg, hp, int(resolved["seed"]), resolved, command, ck)


def _check_counts(hp: dict[str, Any]) -> None:
    for key in ("n_envs", "n_timesteps", "checkpoint_freq"):
        if int(hp[key]) < 1:
            raise ConfigError(f"{key} must be >= 1, got {hp[key]}")


def build_model(plan: RunPlan):
    """The SB3 model on a fresh VecEnv: new, or loaded from the plan's checkpoint."""
    from stable_baselines3.common.vec_env import VecNormalize

    hp = plan.hyperparams
    cls = algo_class(hp["algo"])
    venv = make_env(plan.env, hp["n_envs"], plan.seed, hp.get("normalize"), float(hp.get("gamma", 0.99)))
    tb = str(plan.run_dir / "tb")
    if plan.checkpoint is None:
        kw = H.algo_kwargs(hp)
        policy = hp.get("policy", "MlpPolicy")
        return cls(policy, venv, seed=plan.seed, device="cpu", verbose=0, tensorboard_log=tb, **kw)
    _, path = plan.checkpoint
    if hp.get("normalize"):
        vn = vecnormalize_path(path)
        try:
            venv = VecNormalize.load(str(vn), venv.venv)
        except Exception as exc:  # noqa: BLE001 - any unpickling failure means corrupt
            raise InputError(f"cannot resume: {vn} is corrupt ({type(exc).__name__}: {exc})") from None
    try:
        model = cls.load(str(path), env=venv, device="cpu")
    except Exception as exc:  # noqa: BLE001 - zip/pickle/torch errors all mean corrupt
        raise InputError(
            f"cannot resume: checkpoint {path} is corrupt or unreadable ({type(exc).__name__}: {exc})"
        ) from None
    model.set_random_seed(plan.seed + model.num_timesteps)
    if model.tensorboard_log is None:
        model.tensorboard_log = tb
    return model


def write_config(plan: RunPlan) -> None:
    """``config.json`` and ``config.yaml`` (which ``--resume`` reads back)."""
    import yaml

    prepare_out(plan.run_dir, **plan.resolved)
    (plan.run_dir / "config.yaml").write_text(yaml.safe_dump(plan.resolved, sort_keys=False))


def learn(model, plan: RunPlan, progress: bool = True) -> Segment:
    """Train up to the plan's ``n_timesteps``, checkpointing; Ctrl-C stops after a checkpoint."""
    hp = plan.hyperparams
    metrics_cb, ckpt_cb = _make_callbacks(plan.run_dir, int(hp["checkpoint_freq"]), plan.env.n_uavs)
    remaining = int(hp["n_timesteps"]) - model.num_timesteps
    if plan.resumed:
        print(
            f"resuming {plan.run_dir} from {plan.checkpoint[1].name} at {model.num_timesteps} steps; "
            f"{max(0, remaining)} to go"
        )
    t0 = time.perf_counter()
    start_steps = model.num_timesteps
    interrupted = False
    if remaining > 0:
        try:
            model.learn(
                total_timesteps=remaining,
                callback=[metrics_cb, ckpt_cb],
                progress_bar=progress,
                reset_num_timesteps=not plan.resumed,
                tb_log_name=hp["algo"],
            )
        except KeyboardInterrupt:
            interrupted = True
            print("interrupted: saving a checkpoint", file=sys.stderr)
    wall = time.perf_counter() - t0
    if ckpt_cb.model is not None and ckpt_cb.last != model.num_timesteps:
        ckpt_cb.save_now()
    return Segment(int(start_steps), int(model.num_timesteps), wall, interrupted)


def record(model, plan: RunPlan, seg: Segment) -> None:
    """The final model (unless interrupted) and the segment in ``train_info.json``."""
    import torch
    from stable_baselines3.common.vec_env import VecNormalize

    run_dir = plan.run_dir
    if not seg.interrupted:
        _save_model(model, run_dir / "model.zip")
        venv = model.get_env()
        if isinstance(venv, VecNormalize):
            _atomic(run_dir / "vecnormalize.pkl", lambda p: venv.save(str(p)))
    info_path = run_dir / "train_info.json"
    info = json.loads(info_path.read_text()) if info_path.exists() else {"segments": []}
    info["segments"].append(
        {
            "start_steps": seg.start_steps,
            "end_steps": seg.end_steps,
            "wall_time_s": round(seg.wall_time_s, 2),
            "agent_steps_per_s": round((seg.end_steps - seg.start_steps) / max(seg.wall_time_s, 1e-9), 1),
            "resumed": plan.resumed,
            "command": plan.command,
            "interrupted": seg.interrupted,
        }
    )
    info["total_steps"] = seg.end_steps
    info["wall_time_s"] = round(sum(s["wall_time_s"] for s in info["segments"]), 2)
    info["torch_threads"] = torch.get_num_threads()
    info_path.write_text(json.dumps(info, indent=2) + "\n")
    print(
        f"{'stopped' if seg.interrupted else 'done'}: {seg.end_steps} agent-steps, "
        f"{seg.wall_time_s:.1f} s this segment; run folder {run_dir}"
    )


def run(args: argparse.Namespace, command: str) -> Path:
    """Train (or resume) and return the run folder; ``command`` is recorded with the run."""
    import torch

    torch.set_num_threads(max(1, int(args.threads)))
    plan = plan_run(args, command)
    model = build_model(plan)
    write_config(plan)
    seg = learn(model, plan, progress=not args.no_progress)
    record(model, plan, seg)
    if seg.interrupted:
        raise TrainingInterrupted(f"checkpoint saved; continue with --resume {plan.run_dir}")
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


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    add_train_args(p)
    args = p.parse_args(argv)

    def train() -> int:
        run(args, command=command_line(PROG, argv))
        return 0

    return report_errors(train)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
