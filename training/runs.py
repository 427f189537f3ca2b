"""The layout of a run folder, read and written by ``train``, ``compare`` and ``export``::

    RUN_DIR/config.yaml                       resolved env config, hyperparameters, seed, command
    RUN_DIR/checkpoints/ckpt_<steps>.zip      every checkpoint_freq agent-steps
    RUN_DIR/checkpoints/vecnormalize_<steps>.pkl
    RUN_DIR/model.zip, vecnormalize.pkl       the final model
    RUN_DIR/train_info.json                   wall time and throughput per segment
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from uav_pursuit_env.errors import InputError

CKPT_RE = re.compile(r"^ckpt_(\d+)\.zip$")


def checkpoint_path(run_dir: Path, steps: int) -> Path:
    return Path(run_dir) / "checkpoints" / f"ckpt_{steps:012d}.zip"


def vecnormalize_path(model_path: Path) -> Path:
    """The VecNormalize statistics saved beside a model: ``vecnormalize_<steps>.pkl`` for a
    checkpoint ``ckpt_<steps>.zip``, else ``vecnormalize.pkl`` in the same folder."""
    model_path = Path(model_path)
    m = CKPT_RE.match(model_path.name)
    return model_path.with_name(f"vecnormalize_{m.group(1)}.pkl" if m else "vecnormalize.pkl")


def latest_checkpoint(run_dir: Path) -> tuple[int, Path] | None:
    """``(steps, path)`` of the newest checkpoint in ``run_dir``, or ``None``."""
    ck = Path(run_dir) / "checkpoints"
    found = [(int(m.group(1)), f) for f in ck.glob("ckpt_*.zip") if (m := CKPT_RE.match(f.name))]
    return max(found) if found else None


def read_run_config(path: Path, require: tuple[str, ...] = ()) -> dict[str, Any]:
    """A run's ``config.yaml`` as a dict holding the ``require``-d sections."""
    from .hyperparams import read_mapping

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path} not found (is {path.parent} a run folder?)")
    data = read_mapping(path)
    missing = [k for k in require if k not in data]
    if missing:
        raise InputError(f"{path} lacks the {'/'.join(missing)} section(s)")
    return data
