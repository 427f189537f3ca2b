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
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shlex
import sys
import time
from collections import deque
from pathlib import Path
from typing import Any

CKPT_RE = re.compile(r"^ckpt_(\d+)\.zip$")


# ---------------------------------------------------------------------------------- parser
def add_train_args(p: argparse.ArgumentParser) -> None:
    from uav_pursuit_env.cli import add_env_args

    p.add_argument(
        "--algo", choices=["ppo", "sac"], default=None, help="default: ppo (or the YAML's)"
    )
    p.add_argument(
        "--hyperparams",
        type=Path,
        default=None,
        metavar="YAML",
        help="rl-baselines3-zoo style file, e.g. training/configs/ppo_2uav.yaml",
    )
    p.add_argument("--n-uavs", type=int, default=None)
    p.add_argument("--evader", default=None, help="evader mode (default: the config's, worst_case)")
    p.add_argument(
        "--num-envs", type=int, default=None, help="scenario copies (sub-envs = num_envs * n_uavs)"
    )
    p.add_argument("--total-timesteps", type=float, default=None, help="agent-steps, e.g. 2e6")
    p.add_argument(
        "--checkpoint-freq", type=float, default=None, help="agent-steps between checkpoints"
    )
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
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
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


def latest_checkpoint(run_dir: Path) -> tuple[int, Path] | None:
    ck = Path(run_dir) / "checkpoints"
    found = [(int(m.group(1)), f) for f in ck.glob("ckpt_*.zip") if (m := CKPT_RE.match(f.name))]
    return max(found) if found else None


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
            if isinstance(env, VecNormalize):  # stats first, so a model never lacks them
                _atomic(self.dir / f"vecnormalize_{steps:012d}.pkl", lambda p: env.save(str(p)))
            _save_model(self.model, self.dir / f"ckpt_{steps:012d}.zip")
            self.last = steps

        def _on_step(self) -> bool:
            if self.num_timesteps - self.last >= self.freq:
                self.save_now()
            return True

    return EnvMetricsCallback(), AtomicCheckpoint(checkpoint_freq)


def _write_config(run_dir: Path, resolved: dict[str, Any]) -> None:
    import yaml

    from uav_pursuit_env.cli import prepare_out

    prepare_out(run_dir, **resolved)
    (run_dir / "config.yaml").write_text(yaml.safe_dump(resolved, sort_keys=False))


def _read_config(run_dir: Path) -> dict[str, Any]:
    import yaml

    f = run_dir / "config.yaml"
    if not f.exists():
        raise SystemExit(f"error: cannot resume: {f} not found (is {run_dir} a run folder?)")
    try:
        data = yaml.safe_load(f.read_text())
    except yaml.YAMLError as exc:
        raise SystemExit(f"error: cannot resume: {f} is not valid YAML: {exc}") from None
    if not isinstance(data, dict) or "env" not in data or "hyperparams" not in data:
        raise SystemExit(f"error: cannot resume: {f} lacks the env/hyperparams sections")
    return data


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


# ---------------------------------------------------------------------------------- main
def run(args: argparse.Namespace) -> Path:
    """Train (or resume) and return the run folder."""
    import torch

    from uav_pursuit_env import UAVPursuitConfig
    from uav_pursuit_env.cli import env_config_from_args

    from . import hyperparams as H

    torch.set_num_threads(max(1, int(args.threads)))
    from stable_baselines3 import PPO, SAC

    classes = {"ppo": PPO, "sac": SAC}

    if args.resume is not None:
        run_dir = Path(args.resume)
        if not run_dir.is_dir():
            raise SystemExit(f"error: cannot resume: run folder {run_dir} does not exist")
        resolved = _read_config(run_dir)
        hp = resolved["hyperparams"]
        env_cfg = UAVPursuitConfig.from_dict(resolved["env"])
        seed = int(resolved["seed"])
        if args.total_timesteps is not None:  # allowed: extend a finished run
            hp["n_timesteps"] = int(args.total_timesteps)
            resolved["hyperparams"] = hp
        ck = latest_checkpoint(run_dir)
        if ck is None:
            raise SystemExit(f"error: cannot resume: no checkpoint in {run_dir / 'checkpoints'}")
    else:
        file_data = H.load_yaml(args.hyperparams) if args.hyperparams else {}
        hp = H.resolve(args.algo, file_data)
        if args.num_envs is not None:
            hp["n_envs"] = int(args.num_envs)
        if args.total_timesteps is not None:
            hp["n_timesteps"] = int(args.total_timesteps)
        if args.checkpoint_freq is not None:
            hp["checkpoint_freq"] = int(args.checkpoint_freq)
        args._env_defaults = dict(hp.pop("env", None) or {})
        forced = {}
        if args.n_uavs is not None:
            forced["n_uavs"] = args.n_uavs
        if args.evader is not None:
            forced["evader"] = args.evader
        env_cfg = env_config_from_args(args, **forced)
        if env_cfg.agent_target:
            raise SystemExit(
                "error: evader='agent' needs a target policy; use training.adversarial"
            )
        seed = int(args.seed)
        run_dir = (
            args.out or Path("runs") / f"{hp['algo']}_{env_cfg.n_uavs}uav_{env_cfg.evader}_s{seed}"
        )
        run_dir = Path(run_dir)
        if latest_checkpoint(run_dir) is not None or (run_dir / "model.zip").exists():
            raise SystemExit(
                f"error: {run_dir} already holds a run; use --resume {run_dir} or another --out"
            )
        resolved = {
            "env": env_cfg.to_dict(),
            "hyperparams": hp,
            "seed": seed,
            "command": _command(args),
            "versions": _versions(),
        }
        ck = None
    run_dir.mkdir(parents=True, exist_ok=True)
    _write_config(run_dir, resolved)

    algo = hp["algo"]
    cls = classes[algo]
    venv = make_env(env_cfg, hp["n_envs"], seed, hp.get("normalize"), float(hp.get("gamma", 0.99)))
    total = int(hp["n_timesteps"])
    metrics_cb, ckpt_cb = _make_callbacks(run_dir, int(hp["checkpoint_freq"]), env_cfg.n_uavs)

    if ck is not None:
        steps, path = ck
        vn = run_dir / "checkpoints" / f"vecnormalize_{steps:012d}.pkl"
        if hp.get("normalize"):
            from stable_baselines3.common.vec_env import VecNormalize

            if not vn.exists():
                raise SystemExit(
                    f"error: cannot resume: {vn} (VecNormalize stats of {path.name}) is missing"
                )
            try:
                venv = VecNormalize.load(str(vn), venv.venv)
            except Exception as exc:  # noqa: BLE001 - any unpickling failure means corrupt
                raise SystemExit(
                    f"error: cannot resume: {vn} is corrupt ({type(exc).__name__}: {exc})"
                ) from None
        try:
            model = cls.load(str(path), env=venv, device="cpu")
        except Exception as exc:  # noqa: BLE001 - zip/pickle/torch errors all mean corrupt
            raise SystemExit(
                f"error: cannot resume: checkpoint {path} is corrupt or unreadable "
                f"({type(exc).__name__}: {exc})"
            ) from None
        model.set_random_seed(seed + model.num_timesteps)
        remaining = total - model.num_timesteps
        print(
            f"resuming {run_dir} from {path.name} at {model.num_timesteps} steps; "
            f"{max(0, remaining)} to go"
        )
    else:
        kw = H.algo_kwargs(hp)
        model = cls(
            hp.get("policy", "MlpPolicy"),
            venv,
            seed=seed,
            device="cpu",
            verbose=0,
            tensorboard_log=str(run_dir / "tb"),
            **kw,
        )
        remaining = total
    if model.tensorboard_log is None:
        model.tensorboard_log = str(run_dir / "tb")

    t0 = time.perf_counter()
    start_steps = model.num_timesteps
    interrupted = False
    if remaining > 0:
        try:
            model.learn(
                total_timesteps=remaining,
                callback=[metrics_cb, ckpt_cb],
                progress_bar=not args.no_progress,
                reset_num_timesteps=ck is None,
                tb_log_name=algo,
            )
        except KeyboardInterrupt:
            interrupted = True
            print("interrupted: saving a checkpoint", file=sys.stderr)
    wall = time.perf_counter() - t0
    ckpt_cb.save_now() if (
        ckpt_cb.model is not None and ckpt_cb.last != model.num_timesteps
    ) else None
    if not interrupted:
        _save_model(model, run_dir / "model.zip")
        from stable_baselines3.common.vec_env import VecNormalize

        if isinstance(venv, VecNormalize):
            _atomic(run_dir / "vecnormalize.pkl", lambda p: venv.save(str(p)))
    info_path = run_dir / "train_info.json"
    info = json.loads(info_path.read_text()) if info_path.exists() else {"segments": []}
    seg = {
        "start_steps": int(start_steps),
        "end_steps": int(model.num_timesteps),
        "wall_time_s": round(wall, 2),
        "agent_steps_per_s": round((model.num_timesteps - start_steps) / max(wall, 1e-9), 1),
        "resumed": ck is not None,
        "command": _command(args),
        "interrupted": interrupted,
    }
    info["segments"].append(seg)
    info["total_steps"] = int(model.num_timesteps)
    info["wall_time_s"] = round(sum(s["wall_time_s"] for s in info["segments"]), 2)
    info["torch_threads"] = torch.get_num_threads()
    info_path.write_text(json.dumps(info, indent=2) + "\n")
    print(
        f"{'stopped' if interrupted else 'done'}: {model.num_timesteps} agent-steps, "
        f"{wall:.1f} s this segment; run folder {run_dir}"
    )
    if interrupted:
        raise SystemExit(130)
    return run_dir


def _command(args: argparse.Namespace) -> str:
    """The command line that started this segment (set by ``main`` and ``training.cli``)."""
    prog, argv = getattr(args, "_argv", ("python -m training.train", sys.argv[1:]))
    return " ".join([prog, *(shlex.quote(str(a)) for a in argv)])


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
    p = argparse.ArgumentParser(
        prog="python -m training.train", description=__doc__.split("\n\n")[0]
    )
    add_train_args(p)
    args = p.parse_args(argv)
    args._argv = ("python -m training.train", list(sys.argv[1:] if argv is None else argv))
    run(args)
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
