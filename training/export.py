"""Copy a finished run's final model into ``training/pretrained/<name>/``.

    python -m training.export runs/ppo_2uav NAME [--note TEXT]

Copies ``model.zip``, ``vecnormalize.pkl`` (if any), ``config.yaml``/``config.json`` and
``train_info.json``, and writes ``TRAINING.md`` with the exact command, seed, wall time
and throughput, so the shipped model can be reproduced with this repo's ``train``, and
updates the model's entries in ``training/pretrained/SHA256SUMS`` (which loading checks).
Checkpoints and TensorBoard logs stay in the run folder.
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

from uav_pursuit_env.cli_args import report_errors
from uav_pursuit_env.errors import InputError

from .policy import PRETRAINED, is_pretrained_name, write_manifest
from .runs import read_run_config


def export(run_dir: Path, name: str, note: str = "") -> Path:
    run_dir = Path(run_dir)
    if not (run_dir / "model.zip").exists():
        raise InputError(f"{run_dir} has no final model.zip (unfinished run?)")
    cfg = read_run_config(run_dir / "config.yaml", require=("env", "hyperparams", "seed", "command"))
    if not (run_dir / "train_info.json").is_file():
        raise InputError(f"{run_dir} has no train_info.json")
    if not is_pretrained_name(name):
        raise InputError(f"the export name must be a plain folder name (letters, digits, _ . -), got {name!r}")
    dest = PRETRAINED / name
    dest.mkdir(parents=True, exist_ok=True)
    for f in ("model.zip", "vecnormalize.pkl", "config.yaml", "config.json", "train_info.json"):
        if (run_dir / f).exists():
            shutil.copy2(run_dir / f, dest / f)
    info = json.loads((run_dir / "train_info.json").read_text())
    hp = cfg["hyperparams"]
    env_changes = {k: v for k, v in cfg["env"].items() if _default(k) != v}
    lines = [
        f"# {name}",
        "",
        f"Trained by this repo's `train` command ({hp['algo'].upper()}, seed {cfg['seed']}).",
        "",
        "```",
        cfg["command"],
        "```",
        "",
        f"- agent-steps: {info['total_steps']:,}",
        f"- wall time: {info['wall_time_s']:.0f} s ({info['wall_time_s'] / 60:.1f} min) on this "
        f"machine (2 shared cores, torch threads = {info.get('torch_threads', 1)})",
        f"- segments: {json.dumps(info['segments'])}",
        f"- env fields differing from the defaults: `{json.dumps(env_changes)}`",
        f"- versions: `{json.dumps(cfg.get('versions', {}))}`",
        "",
        "The resolved env config and hyperparameters are in `config.yaml`.",
    ]
    if note:
        lines += ["", note]
    (dest / "TRAINING.md").write_text("\n".join(lines) + "\n")
    write_manifest([name])
    return dest


def _default(key: str):
    from uav_pursuit_env import UAVPursuitConfig

    return UAVPursuitConfig().to_dict().get(key)


def main(argv: list[str] | None = None) -> int:
    doc = __doc__.split("\n\n")[0]
    p = argparse.ArgumentParser(prog="python -m training.export", description=doc)
    p.add_argument("run_dir", type=Path)
    p.add_argument("name")
    p.add_argument("--note", default="")
    a = p.parse_args(argv)
    return report_errors(lambda: print(f"exported to {export(a.run_dir, a.name, a.note)}"))


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
