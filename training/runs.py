"""The run folder and its lifecycle, shared by both training routes (the SB3 route
:mod:`training.sb3` and the RLlib route :mod:`training.rllib`)::

    RUN_DIR/.uav-pursuit.json                 the folder's kind (train) and "complete"
    RUN_DIR/train.lock                        while a train process owns the folder (training.runlock)
    RUN_DIR/config.yaml                       resolved env config, hyperparameters, seed, command
    RUN_DIR/checkpoints/ckpt_<steps>.zip      every checkpoint_freq agent-steps and at the end
    RUN_DIR/checkpoints/vecnormalize_<steps>.pkl
    RUN_DIR/model.zip, vecnormalize.pkl       the final model
    RUN_DIR/train_info.json                   steps, wall time and throughput per segment
    RUN_DIR/checkpoints/rllib_<steps>/        RLlib runs: Algorithm checkpoints,
    RUN_DIR/rllib_model/, metrics.csv         the final one, and one metrics row per iteration

The lifecycle of one training segment, route-independent: a :class:`RunPlan` (resolved and
checked, nothing written), the folder checks (:func:`check_new_folder`, :func:`open_resume`),
then under the folder's lock (:func:`run_segment`): :func:`claim_folder`,
:func:`clear_folder` (``--overwrite``, corrupt checkpoints set aside, stale temporary files
of killed processes removed), :func:`write_config`, the route's ``learn`` (logging its
:class:`SegmentLog` in ``train_info.json``) and ``record``; :class:`Interrupts` turns Ctrl-C
and SIGTERM into a checkpoint and :class:`TrainingInterrupted` (exit 130, or 143 for
SIGTERM). A segment that fails (a full disk) is recorded ``failed`` with the error, not
left ``running`` for the next resume to call ``killed``. :func:`prune_checkpoints` keeps the
newest ``--keep-checkpoints`` checkpoints.

Every file is written by :mod:`uav_pursuit_env.evaluation.outputs` (atomic, strict JSON,
never through a link).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import re
import shutil
import signal
import socket
import sys
import threading
import time
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from uav_pursuit_env.evaluation import outputs
from uav_pursuit_env.evaluation.cli_args import check_out_dir, env_config_from_mapping
from uav_pursuit_env.sim.errors import InputError

from .runlock import LOCK_NAME, busy_error, lock_holder, now, run_lock

__all__ = ["LOCK_NAME", "busy_error", "lock_holder", "run_lock"]  # the lock, from training.runlock

CKPT_RE = re.compile(r"^ckpt_(\d+)\.zip$")
#: What a run folder holds (besides the lock); a new run refuses a folder with any of them
#: unless ``--overwrite``, which removes exactly these.
RUN_FILES = ("config.yaml", "config.json", "checkpoints", "model.zip", "vecnormalize.pkl", "train_info.json", "tb",
             "rllib_model", "metrics.csv")


def checkpoint_path(run_dir: Path, steps: int) -> Path:
    return Path(run_dir) / "checkpoints" / f"ckpt_{steps:012d}.zip"


def vecnormalize_path(model_path: Path) -> Path:
    """The VecNormalize statistics saved beside a model: ``vecnormalize_<steps>.pkl`` for a
    checkpoint ``ckpt_<steps>.zip``, else ``vecnormalize.pkl`` in the same folder."""
    model_path = Path(model_path)
    m = CKPT_RE.match(model_path.name)
    return model_path.with_name(f"vecnormalize_{m.group(1)}.pkl" if m else "vecnormalize.pkl")


def checkpoints(run_dir: Path) -> list[tuple[int, Path]]:
    """``(steps, path)`` of every checkpoint in ``run_dir/checkpoints``, newest first."""
    ck = Path(run_dir) / "checkpoints"
    if not ck.is_dir():
        return []
    found = [(int(m.group(1)), f) for f in ck.iterdir() if (m := CKPT_RE.match(f.name)) and f.is_file()]
    return sorted(found, reverse=True)


def latest_checkpoint(run_dir: Path) -> tuple[int, Path] | None:
    """``(steps, path)`` of the newest checkpoint in ``run_dir``, or ``None``."""
    found = checkpoints(run_dir)
    return found[0] if found else None


def saved_num_timesteps(model_zip: Path) -> int:
    """The step count stored inside an SB3 model zip (its ``data`` entry), without
    unpickling anything; :class:`InputError` if the zip is unreadable."""
    from uav_pursuit_env.sim.userdata import MAX_JSON_BYTES, parse_json

    try:
        with zipfile.ZipFile(model_zip) as z:
            if z.getinfo("data").file_size > MAX_JSON_BYTES:  # a zip bomb is not read
                raise ValueError(f"its data entry holds {z.getinfo('data').file_size} bytes")
            return int(parse_json(z.read("data").decode("utf-8", "replace"), "its data entry")["num_timesteps"])
    except (OSError, zipfile.BadZipFile, KeyError, ValueError, TypeError, InputError) as exc:
        raise InputError(f"{model_zip} is not a readable SB3 model ({type(exc).__name__}: {exc})") from None


def run_files(run_dir: Path) -> list[str]:
    """The :data:`RUN_FILES` present in ``run_dir``."""
    return [f for f in RUN_FILES if (Path(run_dir) / f).exists()]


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


# ------------------------------------------------------------------------------ writing
#: Every file of a run folder goes through the project's one writer (atomic, strict JSON,
#: never through a link): :mod:`uav_pursuit_env.evaluation.outputs`.
atomic_write = outputs.atomic_write
write_json = outputs.write_json
mark_complete = outputs.mark_complete
#: The folder kind of run folders (their :data:`~uav_pursuit_env.evaluation.outputs.MARKER`).
KIND = "train"


def is_run_folder(run_dir: Path) -> bool:
    """A folder without a marker that ``train`` adopts: a run folder of an earlier version
    (it holds a run's files), or one holding only a lock and temporary files."""
    rest = [p.name for p in Path(run_dir).iterdir() if p.name != LOCK_NAME and not outputs.is_temp_name(p.name)]
    return not rest or bool(run_files(run_dir))


# ------------------------------------------------------------------------------ RLlib runs
#: The RLModule id every UAV maps to (RLlib runs).
POLICY_ID = "shared"
#: The final model's folder in an RLlib run folder.
MODEL_DIR = "rllib_model"
METRICS_CSV = "metrics.csv"
STATE_NAME = "uav_state.json"
RLLIB_CKPT_RE = re.compile(r"^rllib_(\d+)$")
#: Where an Algorithm checkpoint keeps the shared RLModule.
MODULE_SUBDIR = Path("learner_group", "learner", "rl_module", POLICY_ID)


def rllib_checkpoint_dir(run_dir: Path, steps: int) -> Path:
    return Path(run_dir) / "checkpoints" / f"rllib_{int(steps):012d}"


def rllib_checkpoints(run_dir: Path) -> list[tuple[int, Path]]:
    """``(agent-steps, folder)`` of every RLlib checkpoint of ``run_dir``, newest first."""
    ck = Path(run_dir) / "checkpoints"
    if not ck.is_dir():
        return []
    found = [(int(m.group(1)), f) for f in ck.iterdir() if (m := RLLIB_CKPT_RE.match(f.name)) and f.is_dir()]
    return sorted(found, reverse=True)


def read_state(ckpt: Path) -> dict[str, int]:
    """An RLlib checkpoint's ``uav_state.json`` (``agent_steps``, ``env_steps``, ``iteration``)."""
    from uav_pursuit_env.sim.userdata import parse_file

    path = Path(ckpt) / STATE_NAME
    try:
        state = parse_file(path, STATE_NAME)  # under the input limits (a FIFO, a deep or huge file: refused)
        out = {k: int(state[k]) for k in ("agent_steps", "env_steps", "iteration")}
    except (InputError, ValueError, KeyError, TypeError) as exc:
        raise InputError(f"its {STATE_NAME} is missing or corrupt ({type(exc).__name__})") from None
    if min(out.values()) < 0:
        raise InputError(f"its {STATE_NAME} holds negative counts")
    return out


def trained_env_config(run_config: dict, name: str):
    """The env config a model named ``name`` was trained on, from its run's resolved config
    (``None`` if that has no env section); used by SB3 and RLlib policies alike."""
    env = run_config.get("env")
    if not env:
        return None
    return env_config_from_mapping(env, f"env config {name} was trained with")


# ------------------------------------------------------------------------------ the lifecycle
class TrainingInterrupted(KeyboardInterrupt):
    """Ctrl-C or SIGTERM during training, after the checkpoint and the segment were saved;
    ``signum`` says which (the command line exits 130 or 143)."""

    def __init__(self, message: str = "", signum: int = signal.SIGINT) -> None:
        super().__init__(message)
        self.signum = signum


def signal_name(signum) -> str:
    """``Ctrl-C`` for SIGINT, else the signal's name (``SIGTERM``)."""
    if signum == signal.SIGINT:
        return "Ctrl-C"
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


#: The signals a training segment stops on (each handled like Ctrl-C).
STOP_SIGNALS = tuple(s for s in (signal.SIGINT, getattr(signal, "SIGTERM", None)) if s is not None)


class Interrupts:
    """SIGINT and SIGTERM during a training segment (main thread only; elsewhere Python's
    default).

    While :meth:`arm`-ed and outside :meth:`saving`, the first signal raises
    ``KeyboardInterrupt`` (training stops at once). Any other (during a save, or after the
    first) is counted and noted on stderr, never raised, so a second Ctrl-C cannot
    interrupt the checkpoint being written. A signal during a periodic save stops training
    right after it (see :meth:`raise_if_pressed`). :attr:`signum` is the first signal."""

    def __init__(self) -> None:
        self.pressed = 0
        self.signum: int | None = None
        self.armed = False
        self.log: SegmentLog | None = None  # the segment being trained (set by the route's learn)
        self._saving = 0
        self._old: dict[int, Any] = {}

    def __enter__(self) -> Interrupts:
        if threading.current_thread() is threading.main_thread():
            for sig in STOP_SIGNALS:
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old = {}

    def _note(self, signum) -> None:
        self.pressed += 1
        if self.signum is None:
            self.signum = signum

    def _handle(self, signum, frame) -> None:
        self._note(signum)
        if self.armed and not self._saving:
            self.armed = False
            raise KeyboardInterrupt
        with contextlib.suppress(OSError):  # os.write: safe inside a signal handler
            os.write(2, f"note: {signal_name(signum)}: finishing the save in progress, then stopping; please wait\n"
                     .encode())

    def arm(self) -> None:
        self.armed = not self.pressed

    def disarm(self) -> None:
        self.armed = False

    @contextlib.contextmanager
    def saving(self):
        self._saving += 1
        try:
            yield
        finally:
            self._saving -= 1

    def raise_if_pressed(self) -> None:
        if self.pressed and self.armed:
            self.armed = False
            raise KeyboardInterrupt


@dataclass(frozen=True)
class RunPlan:
    """One training segment, resolved and checked; nothing is written while planning."""

    run_dir: Path
    env: Any  # UAVPursuitConfig
    hyperparams: dict[str, Any]
    seed: int
    resolved: dict[str, Any]  # what config.yaml / config.json hold
    command: str  # the command line of this segment
    resume: bool = False
    candidates: tuple[tuple[int, Path], ...] = ()  # resume: the checkpoints, newest first
    checkpoint: tuple[int, Path] | None = None  # resume: the one loaded (set by build_model)
    skipped: tuple[tuple[Path, str], ...] = ()  # resume: newer checkpoints that failed to load, and why
    overwrite: bool = False
    init_from: str | None = None  # a new run: the model whose weights it starts from
    keep_checkpoints: int | None = None  # --keep-checkpoints: the newest N are kept (None: all)

    @property
    def resumed(self) -> bool:
        return self.resume


@dataclass(frozen=True)
class Segment:
    """What one call of :func:`learn` did."""

    start_steps: int
    end_steps: int
    wall_time_s: float
    interrupted: bool
    log: Any = field(default=None, compare=False, repr=False)  # its SegmentLog


def check_new_folder(run_dir: Path, overwrite: bool, probe_lock: bool = True) -> None:
    """A new run's folder: absent or empty, or holding a run and ``overwrite``."""
    check_out_dir(run_dir, "run folder")
    outputs.check_out_kind(run_dir, KIND, adopt=is_run_folder)  # another command's folder: never, not even --overwrite
    if probe_lock and (holder := lock_holder(run_dir)) is not None:
        raise busy_error(run_dir, holder)
    if not run_dir.is_dir():
        return
    present = run_files(run_dir)
    others = sorted(f.name for f in run_dir.iterdir()
                    if f.name not in RUN_FILES and f.name not in (LOCK_NAME, outputs.MARKER)
                    and not outputs.is_temp_name(f.name))
    if present and not overwrite:
        raise InputError(
            f"{run_dir} already holds a run ({', '.join(present)}); use --resume {run_dir} to continue it, "
            "--overwrite to replace it, or another --out"
        )
    if others and not present:
        shown = ", ".join(others[:3]) + (", ..." if len(others) > 3 else "")
        raise InputError(f"{run_dir} is not empty and holds no run ({shown}); give a new or empty --out")


#: Flags that only a new run takes (``--resume`` keeps the run's own settings).
NEW_RUN_FLAGS = (
    ("--algo", "algo"), ("--hyperparams", "hyperparams"), ("--n-uavs", "n_uavs"), ("--evader", "evader"),
    ("--num-envs", "num_envs"), ("--seed", "seed"), ("--config", "config"), ("--set", "overrides"),
    ("--out", "out"), ("--overwrite", "overwrite"), ("--shield", "shield"), ("--shield-opt", "shield_opts"),
    ("--shield-penalty", "shield_penalty"), ("--lagrangian", "lagrangian"), ("--cost-limit", "cost_limit"),
    ("--lagrange-lr", "lagrange_lr"), ("--lagrange-init", "lagrange_init"), ("--init-from", "init_from"),
    ("--evaders", "evaders"), ("--bc-steps", "bc_steps"), ("--bc-alpha", "bc_alpha"), ("--bc-epochs", "bc_epochs"),
    ("--bc-teacher", "bc_teacher"),
)


def given(value: Any) -> bool:
    return value is not None and value is not False and value != []


def open_resume(args: argparse.Namespace, allowed: str = "--total-timesteps, --checkpoint-freq") -> tuple[Path, dict]:
    """The checks of every route's ``--resume`` (SB3 here, RLlib in :mod:`training.rllib`)
    before it reads the run: no new-run flag given, the folder exists and nobody trains in
    it; returns the folder and its resolved ``config.yaml``. ``allowed``: the route's flags
    that may change on a resume (besides ``--threads`` and ``--no-progress``)."""
    run_dir = Path(args.resume)
    fixed = [flag for flag, dest in NEW_RUN_FLAGS if given(getattr(args, dest, None))]
    if fixed:
        raise InputError(
            f"--resume continues {run_dir} with its saved settings; {', '.join(fixed)} cannot change them "
            f"(only {allowed}, --threads and --no-progress apply)"
        )
    if not run_dir.is_dir():
        raise InputError(f"cannot resume: run folder {run_dir} does not exist")
    try:
        outputs.check_out_kind(run_dir, KIND, adopt=is_run_folder)
    except InputError as exc:
        raise InputError(f"cannot resume: {exc}") from None
    if (holder := lock_holder(run_dir)) is not None:
        raise busy_error(run_dir, holder)
    try:
        return run_dir, read_run_config(run_dir / "config.yaml", require=("env", "hyperparams", "seed"))
    except InputError as exc:
        raise InputError(f"cannot resume: {exc}") from None


def write_config(plan: RunPlan) -> None:
    """The folder's marker (kind ``train``, ``"complete": false`` until the segment
    finishes), ``config.json`` (strict JSON: an unlimited ``sensing_range`` is ``null``)
    and ``config.yaml`` (which ``--resume`` reads back), atomically."""
    import yaml

    outputs.write_marker(plan.run_dir, KIND, complete=False, command=plan.command)
    resolved = dict(plan.resolved)
    if isinstance(resolved.get("env"), dict):
        resolved["env"] = env_config_from_mapping(resolved["env"], "env section").to_json_dict()
    write_json(plan.run_dir / "config.json", resolved)
    outputs.write_text(plan.run_dir / "config.yaml", yaml.safe_dump(plan.resolved, sort_keys=False))


def read_info(run_dir: Path) -> dict[str, Any]:

    path = Path(run_dir) / "train_info.json"
    if not path.exists():
        return {"segments": []}
    from uav_pursuit_env.sim.userdata import parse_file

    try:
        info = parse_file(path, "train_info.json")  # under the input limits (a FIFO, a deep or huge file: refused)
    except InputError as exc:
        raise InputError(f"cannot resume: {path} is unreadable ({exc}); move it away") from None
    if not isinstance(info, dict) or not isinstance(info.get("segments", []), list):
        raise InputError(f"cannot resume: {path} does not hold a segments list; move it away")
    info.setdefault("segments", [])
    return info


class SegmentLog:
    """This segment's record in ``train_info.json``: written when it starts (status
    ``running``), at every checkpoint and at the end (``finished`` or ``interrupted``).
    Earlier segments still ``running`` belonged to a killed process: they become ``killed``."""

    def __init__(self, plan: RunPlan, start_steps: int, asked_steps: int, expected_steps: int | None):
        self.path = plan.run_dir / "train_info.json"
        self.t0 = time.perf_counter()
        self.info = read_info(plan.run_dir)
        for s in self.info["segments"]:
            if isinstance(s, dict) and s.get("status") == "running":
                s["status"] = "killed"
        self.rec = {
            "start_steps": int(start_steps),
            "end_steps": int(start_steps),
            "asked_steps": int(asked_steps),
            "expected_steps": expected_steps,
            "wall_time_s": 0.0,
            "agent_steps_per_s": 0.0,
            "resumed": plan.resume,
            "command": plan.command,
            "status": "running",
            "interrupted": False,
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "started": now(),
        }
        self.info["segments"].append(self.rec)
        self.update(start_steps)

    @property
    def wall_time_s(self) -> float:
        return time.perf_counter() - self.t0

    def update(self, steps: int, status: str | None = None) -> None:
        import torch

        wall = self.wall_time_s
        self.rec.update(
            end_steps=int(steps),
            wall_time_s=round(wall, 2),
            agent_steps_per_s=round((steps - self.rec["start_steps"]) / max(wall, 1e-9), 1),
        )
        if status is not None:
            self.rec["status"] = status
            self.rec["interrupted"] = status == "interrupted"
        segs = [s for s in self.info["segments"] if isinstance(s, dict)]
        self.info["total_steps"] = int(steps)
        self.info["wall_time_s"] = round(sum(float(s.get("wall_time_s", 0.0)) for s in segs), 2)
        self.info["torch_threads"] = torch.get_num_threads()
        write_json(self.path, self.info)

    def fail(self, exc: BaseException) -> None:
        """Record the segment ``failed`` with the error (best effort: on a full disk this
        write may fail too, and the next resume then calls the segment ``killed``)."""
        if self.rec.get("status") != "running":
            return
        self.rec["error"] = " ".join(f"{type(exc).__name__}: {exc}".split())[:300]
        with contextlib.suppress(Exception):
            self.update(int(self.rec["end_steps"]), status="failed")


def remove_run(run_dir: Path) -> None:
    """``--overwrite``: remove the previous run's files (:data:`RUN_FILES`) and nothing else."""
    removed = []
    for name in RUN_FILES:
        p = run_dir / name
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        elif p.exists() or p.is_symlink():
            p.unlink()
        else:
            continue
        removed.append(name)
    if removed:
        print(f"note: --overwrite: removed the previous run's {', '.join(removed)} from {run_dir}", file=sys.stderr)


def report_finished(plan, steps: int) -> None:
    target = plan.hyperparams["n_timesteps"]
    print(f"{plan.run_dir} is finished: {steps} agent-steps trained (target {target}); nothing to do. "
          f"To train further, give --total-timesteps above {steps}.")


def check_not_behind(plan, steps: int, final: int | None) -> None:
    """A resume never replaces a final model by one retrained from an older checkpoint (the
    newer ones being corrupt): :class:`InputError`, nothing written."""
    if final is not None and steps < final:
        raise InputError(
            f"cannot resume {plan.run_dir}: the newest intact checkpoint holds {steps} agent-steps, fewer than the "
            f"final model ({final}); resuming would replace the final model with one retrained from {steps} "
            "(the newer checkpoints cannot be used, see the note above); nothing was changed"
        )


def note_skipped(plan) -> None:
    """Say which newer checkpoints a resume skips (unreadable or inconsistent ones)."""
    if plan.skipped:
        print(f"note: skipped {len(plan.skipped)} newer checkpoint(s) that cannot be used: "
              + "; ".join(f"{p.name} ({why})" for p, why in plan.skipped), file=sys.stderr)


def claim_folder(plan, newest) -> None:
    """Inside the run lock, before anything is written: a resume's checkpoint is still the
    newest (``newest(run_dir)``: the route's checkpoint list, newest first), a new run's
    folder is still new (or ``--overwrite``). Shared by the SB3 and RLlib routes."""
    if plan.resume:
        if newest(plan.run_dir)[:1] != list(plan.candidates[:1]):
            raise InputError(f"{plan.run_dir} changed while its checkpoint was loading; try again")
    else:
        check_new_folder(plan.run_dir, plan.overwrite, probe_lock=False)


def clear_folder(plan) -> None:
    """Inside the run lock, while saving is guarded: remove the run ``--overwrite`` replaces
    and set the skipped checkpoints aside (``*.corrupt``: out of the way of later resumes,
    kept for inspection)."""
    if plan.overwrite:
        remove_run(plan.run_dir)
    for p, _ in plan.skipped:
        os.replace(p, p.with_name(p.name + ".corrupt"))
    stale = outputs.remove_stale_temps(plan.run_dir, owned=True)  # we hold the lock: nobody else writes here
    if stale:
        print(f"note: removed {len(stale)} temporary file(s) left by a killed process: "
              + ", ".join(str(p.relative_to(plan.run_dir)) for p in stale[:3]) + (", ..." if len(stale) > 3 else ""),
              file=sys.stderr)


def prune_checkpoints(run_dir: Path, keep: int | None, newest: Callable[[Path], list[tuple[int, Path]]]) -> list[Path]:
    """Keep the ``keep`` newest checkpoints (``newest(run_dir)``: the route's checkpoint
    list, newest first) and remove the older ones with their companion files (``None``:
    keep all). Returns what was removed."""
    if keep is None:
        return []
    removed = []
    for _, path in newest(run_dir)[max(1, int(keep)):]:
        for p in companions(path):
            if p.exists() or p.is_symlink():
                outputs.remove(p)
                removed.append(p)
    return removed


def companions(ckpt: Path) -> list[Path]:
    """A checkpoint and the files saved with it (its VecNormalize stats and Lagrange state)."""
    ckpt = Path(ckpt)
    m = CKPT_RE.match(ckpt.name)
    if not m:
        return [ckpt]
    return [ckpt, vecnormalize_path(ckpt), ckpt.with_name(f"safe_{m.group(1)}.json")]


def run_segment(plan: RunPlan, command: str, newest: Callable[[Path], list[tuple[int, Path]]],
                learn: Callable[[Interrupts], Segment], record: Callable[[Segment], None],
                guard: Interrupts | None = None, prepare: Callable[[], None] | None = None) -> Segment:
    """One training segment under the folder's lock, for either route: claim the folder
    (:func:`claim_folder`), clear it (:func:`clear_folder`), ``prepare()``, write the config,
    ``learn(guard)``, ``record(segment)``. A segment that fails is recorded ``failed`` (with
    the error) in ``train_info.json``; after Ctrl-C or SIGTERM raises
    :class:`TrainingInterrupted` (the checkpoint is saved). A folder this call created is
    removed if it failed before writing anything."""
    created = not plan.run_dir.exists()
    guard = guard or Interrupts()
    try:
        with run_lock(plan.run_dir, command), guard:
            claim_folder(plan, newest)
            with guard.saving():
                clear_folder(plan)
                if prepare is not None:
                    prepare()
                write_config(plan)
            try:
                seg = learn(guard)
                with guard.saving():
                    record(seg)
            except Exception as exc:  # noqa: BLE001 - recorded, then re-raised as it was
                if guard.log is not None:
                    guard.log.fail(exc)
                raise
    except BaseException:
        if created:
            with contextlib.suppress(OSError):
                plan.run_dir.rmdir()  # only if still empty: a run that failed before writing
        raise
    if seg.interrupted or guard.pressed:
        how = "SIGTERM: " if guard.signum == getattr(signal, "SIGTERM", None) else ""
        raise TrainingInterrupted(f"{how}checkpoint saved; continue with --resume {plan.run_dir}",
                                  signum=guard.signum or signal.SIGINT)
    return seg


def with_keep_checkpoints(plan: RunPlan, args: argparse.Namespace) -> RunPlan:
    """``--keep-checkpoints`` of this segment, else the run's own (saved in its config):
    a run keeps its pruning across resumes."""
    keep = getattr(args, "keep_checkpoints", None)
    if keep is None:
        saved = plan.resolved.get("keep_checkpoints")
        keep = saved if isinstance(saved, int) and not isinstance(saved, bool) and saved >= 1 else None
    resolved = {**plan.resolved, "keep_checkpoints": keep} if keep is not None else plan.resolved
    return replace(plan, keep_checkpoints=keep, resolved=resolved)
