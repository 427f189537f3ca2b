"""The RLlib route of ``uav-pursuit train``: one policy shared by all UAVs, trained with
RLlib's PPO (new API stack) on the PettingZoo parallel env (its policy is loaded for
``compare`` and ``render`` by :mod:`training.rllib_policy`).

Usage (also ``uav-pursuit train --algo rllib-ppo``)::

    uav-pursuit train --algo rllib-ppo --n-uavs 2 --num-env-runners 2 --total-timesteps 2e6 --out runs/rl2
    uav-pursuit train --resume runs/rl2 --total-timesteps 4e6     # continue from the newest checkpoint
    uav-pursuit compare --models runs/rl2                         # its policy against the tracker

The route: :func:`uav_pursuit_env.envs.pettingzoo_env.parallel_env` in RLlib's
``ParallelPettingZooEnv`` (every UAV ends its episode at the same step, which is what the
wrapper assumes), ``PPOConfig().multi_agent(policies={"shared"}, ...)`` mapping every UAV to
the one RLModule ``shared``, ``num_env_runners`` sampling processes (each with
``num_envs_per_env_runner`` copies of the env, ``--num-envs``), one local learner in the
driver process. Ray is imported only here and only when needed, so ``import training``
works without it.

The run folder and its lifecycle are the SB3 route's (:mod:`training.runs`):
``config.yaml``/``config.json``, ``train.lock``, ``train_info.json``, and

* ``checkpoints/rllib_<agent-steps>/``: an RLlib Algorithm checkpoint (``algo.save_to_path``)
  with ``uav_state.json`` (the agent-steps, env-steps and iteration it holds) beside RLlib's
  own files; written to a temporary folder and renamed, so a kill never leaves a partial
  checkpoint under its real name;
* ``rllib_model/``: the final Algorithm checkpoint (its RLModule is
  ``rllib_model/learner_group/learner/rl_module/shared``, what :class:`RLlibPolicy` loads);
* ``metrics.csv``: one row per training iteration (steps, wall time, episode return and
  length, and the env's episode metrics averaged over the last 100 episodes).

Steps are agent-steps, as in the SB3 route: RLlib samples ``train_batch_size`` env-steps per
iteration (``n_uavs`` agent-steps each), so a run ends at the first whole iteration at or
above ``--total-timesteps``. ``--resume`` restores the newest intact checkpoint
(``Algorithm.restore_from_path``: weights, optimiser, connector and counter state, so the
iteration counter continues). A checkpoint whose ``uav_state.json`` or RLlib files are
missing or unreadable is skipped for the next older one, with a note.

Ctrl-C stops after the iteration in progress (RLlib's update is not interruptible
midway without losing its consistency), saves a checkpoint and exits 130.

**Security.** RLlib checkpoints hold Python pickles (``*.pkl``); loading one can run
arbitrary code. Resume and compare only runs you trust.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import io
import math
import os
import shutil
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from uav_pursuit_env.evaluation import outputs
from uav_pursuit_env.evaluation.cli_args import MAX_SEED, env_config_from_args, env_config_from_mapping
from uav_pursuit_env.sim.errors import ConfigError, InputError

from .algos import RLLIB_ALGOS
from .rllib_config import (
    DEFAULTS,
    algo_config,
    checked_config,
    resolve_hyperparams,
)
from .rllib_policy import ALGO, RLlibPolicy, is_rllib_model, quiet, require_rllib, resolve_rllib_path
from .runs import (
    METRICS_CSV,
    MODEL_DIR,
    MODULE_SUBDIR,
    NEW_RUN_FLAGS,
    POLICY_ID,
    STATE_NAME,
    Interrupts,
    RunPlan,
    Segment,
    SegmentLog,
    atomic_write,
    check_new_folder,
    check_not_behind,
    given,
    mark_complete,
    note_skipped,
    open_resume,
    prune_checkpoints,
    read_info,
    read_run_config,
    read_state,
    report_finished,
    rllib_checkpoints,
    run_segment,
    signal_name,
    with_keep_checkpoints,
    write_json,
)
from .runs import rllib_checkpoint_dir as checkpoint_dir

__all__ = ["ALGO", "DEFAULTS", "MODEL_DIR", "MODULE_SUBDIR", "NEW_RUN_FLAGS", "POLICY_ID", "STATE_NAME", "RLlibPolicy",
           "Trainer", "checkpoint_dir", "is_rllib_model", "learn", "plan_run", "read_state", "require_rllib",
           "resolve_hyperparams", "resolve_rllib_path", "rllib_checkpoints", "run"]
#: train flags of the SB3 route that this route does not take.
_UNSUPPORTED = (("--shield", "shield"), ("--shield-opt", "shield_opts"), ("--shield-penalty", "shield_penalty"),
                ("--lagrangian", "lagrangian"), ("--cost-limit", "cost_limit"), ("--lagrange-lr", "lagrange_lr"),
                ("--lagrange-init", "lagrange_init"), ("--init-from", "init_from"),
                ("--evaders", "evaders"), ("--bc-steps", "bc_steps"), ("--bc-alpha", "bc_alpha"),
                ("--bc-epochs", "bc_epochs"), ("--bc-teacher", "bc_teacher"))


# ------------------------------------------------------------------------------ dispatch
def wants_rllib(args: argparse.Namespace) -> bool:
    """Whether ``train`` with these flags is an RLlib run: ``--algo rllib-ppo``, a
    hyperparameter file saying ``algo: rllib-ppo``, or ``--resume`` of an RLlib run.
    Unreadable files answer ``False`` (the SB3 route then reports them)."""
    if args.resume is not None:
        try:
            saved = read_run_config(Path(args.resume) / "config.yaml").get("hyperparams")
        except (InputError, OSError):
            return False
        return isinstance(saved, dict) and str(saved.get("algo", "")).lower() in RLLIB_ALGOS
    if args.algo is not None:
        return str(args.algo).lower() in RLLIB_ALGOS
    if args.hyperparams:
        from .hyperparams import load_yaml

        try:
            return str(load_yaml(args.hyperparams).get("algo", "")).lower() in RLLIB_ALGOS
        except (InputError, OSError):
            return False
    return False


# ------------------------------------------------------------------------------ hyperparameters
# ------------------------------------------------------------------------------ checkpoints
def _save_dir(algo, dest: Path, state: dict[str, int]) -> None:
    """``algo.save_to_path`` into a temporary sibling, ``uav_state.json`` last, then rename."""
    dest = Path(dest)
    outputs.make_dirs(dest.parent)
    tmp = dest.with_name(f".{dest.name}.{os.getpid()}.tmp")
    old = dest.with_name(f".{dest.name}.{os.getpid()}.old")
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        with quiet():
            algo.save_to_path(str(tmp.resolve()))
        write_json(tmp / STATE_NAME, state)
        if dest.exists():
            os.replace(dest, old)
        os.replace(tmp, dest)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.rmtree(old, ignore_errors=True)


# ------------------------------------------------------------------------------ planning
def _versions() -> dict[str, str]:
    import platform

    import ray
    import torch

    return {"python": platform.python_version(), "ray": str(ray.__version__), "torch": str(torch.__version__)}


def plan_run(args: argparse.Namespace, command: str):
    """A :class:`training.train.RunPlan` for an RLlib run (new or ``--resume``), checked;
    nothing is written."""
    unsupported = [flag for flag, dest in _UNSUPPORTED if given(getattr(args, dest, None))]
    if unsupported:
        raise ConfigError(f"{', '.join(unsupported)}: not supported with --algo {ALGO} (the SB3 route's safe-learning "
                          "options)")
    require_rllib()
    from uav_pursuit_env.evaluation.backend import check_address

    check_address(getattr(args, "address", None))  # or RAY_ADDRESS: unreachable or malformed fails now
    plan = _plan_resume(args, command) if args.resume is not None else _plan_new(args, command)
    check_rllib_memory(plan.env, plan.hyperparams)
    return with_keep_checkpoints(plan, args)


#: Peak memory of one RLlib env runner process (Ray, torch, the env), with a margin.
RUNNER_BYTES = 600 * 2**20


def check_rllib_memory(env_cfg, hp: dict[str, Any]) -> None:
    """Refuse a run whose env runners and batches exceed the memory limit
    (:mod:`uav_pursuit_env.evaluation.resources`): each env runner is a process of about
    :data:`RUNNER_BYTES` holding ``n_envs`` envs; the driver holds a train batch."""
    from uav_pursuit_env.evaluation.resources import BASE_BYTES, check_memory, episode_bytes
    from uav_pursuit_env.sim.core import obs_dim

    runners = max(1, int(hp["num_env_runners"]))
    envs = int(hp["n_envs"]) * runners
    batch = int(hp["train_batch_size"]) * env_cfg.n_uavs * (obs_dim(env_cfg) + 8) * 4 * 4
    need = BASE_BYTES + RUNNER_BYTES * (runners + 1) + envs * episode_bytes(env_cfg) + batch
    check_memory(need, f"train --algo {ALGO} with {runners} env runner(s) of {hp['n_envs']} env(s) each",
                 "use fewer --num-env-runners / --num-envs (or a smaller train_batch_size)")


def _plan_new(args: argparse.Namespace, command: str):
    from .hyperparams import load_yaml

    file_data = load_yaml(args.hyperparams) if args.hyperparams else {}
    if args.algo is not None:
        file_data = {**file_data, "algo": args.algo}
    for key, val in (("n_envs", args.num_envs), ("n_timesteps", args.total_timesteps),
                     ("checkpoint_freq", args.checkpoint_freq),
                     ("num_env_runners", getattr(args, "num_env_runners", None))):
        if val is not None:
            file_data[key] = int(val)
    hp = resolve_hyperparams(file_data)
    env_defaults = hp.pop("env", None) or {}
    if not isinstance(env_defaults, dict):
        raise ConfigError(f"the hyperparameter file's env section must be a mapping, got {type(env_defaults).__name__}")
    forced = {k: v for k, v in (("n_uavs", args.n_uavs), ("evader", args.evader)) if v is not None}
    env_cfg = env_config_from_args(args, defaults=env_defaults, forced=forced, forced_by="--n-uavs/--evader")
    seed = 0 if args.seed is None else int(args.seed)
    checked_config(env_cfg, hp, seed)
    run_dir = Path(args.out or Path("runs") / f"{ALGO}_{env_cfg.n_uavs}uav_{env_cfg.evader}_s{seed}")
    check_new_folder(run_dir, overwrite=args.overwrite)
    resolved = {"env": env_cfg.to_dict(), "hyperparams": hp, "seed": seed, "command": command,
                "versions": _versions()}
    return RunPlan(run_dir, env_cfg, hp, seed, resolved, command, overwrite=bool(args.overwrite))


def _plan_resume(args: argparse.Namespace, command: str):
    run_dir, resolved = open_resume(args, "--total-timesteps, --checkpoint-freq, --num-env-runners")
    cfg_path = run_dir / "config.yaml"
    try:
        saved = resolved["hyperparams"]
        if not isinstance(saved, dict):
            raise ConfigError(f"the hyperparams section must be a mapping, got {type(saved).__name__}")
        data = dict(saved)
        for key, val in (("n_timesteps", args.total_timesteps), ("checkpoint_freq", args.checkpoint_freq),
                         ("num_env_runners", getattr(args, "num_env_runners", None))):
            if val is not None:
                data[key] = int(val)
        hp = resolve_hyperparams(data)
        hp.pop("env", None)
        env_cfg = env_config_from_mapping(resolved["env"], "env section")
        seed = resolved["seed"]
        if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= MAX_SEED:
            raise ConfigError(f"seed must be an integer in [0, {MAX_SEED}], got {seed!r}")
        checked_config(env_cfg, hp, seed)
    except ConfigError as exc:
        raise ConfigError(f"cannot resume: {cfg_path}: {exc}") from None
    read_info(run_dir)
    cands = tuple(rllib_checkpoints(run_dir))
    if not cands:
        raise InputError(f"cannot resume: no RLlib checkpoint in {run_dir / 'checkpoints'}")
    resolved = {**resolved, "hyperparams": hp}
    return RunPlan(run_dir, env_cfg, hp, int(seed), resolved, command, resume=True, candidates=cands)


# ------------------------------------------------------------------------------ Ray
@contextlib.contextmanager
def ray_session(num_cpus: int, address: str | None = None):
    """A local Ray (loopback, no dashboard) for the block, unless one is already running
    (then it is used and left running). With ``address`` (``--address``): that cluster,
    connected as the ``--backend ray`` commands do (:func:`uav_pursuit_env.evaluation.backend.ray_backend`:
    a checked address, one numba/BLAS thread per worker process, a clear error if it cannot
    be reached)."""
    import ray

    if ray.is_initialized():
        yield
        return
    address = address or os.environ.get("RAY_ADDRESS", "").strip() or None  # what ray.init itself would use
    if address is not None:
        from uav_pursuit_env.evaluation.backend import ray_backend

        with ray_backend(address):
            yield
        return
    with quiet():
        ray.init(num_cpus=num_cpus, include_dashboard=False, log_to_driver=False, _node_ip_address="127.0.0.1",
                 configure_logging=True, logging_level="ERROR")
    try:
        yield
    finally:
        ray.shutdown()


class Trainer:
    """A built RLlib Algorithm and its agent-step count."""

    def __init__(self, plan, algo, state: dict[str, int]):
        self.plan, self.algo = plan, algo
        self.agent_steps, self.env_steps, self.iteration = state["agent_steps"], state["env_steps"], state["iteration"]

    def state(self) -> dict[str, int]:
        return {"agent_steps": self.agent_steps, "env_steps": self.env_steps, "iteration": self.iteration}

    def save_checkpoint(self) -> Path:
        dest = checkpoint_dir(self.plan.run_dir, self.agent_steps)
        _save_dir(self.algo, dest, self.state())
        return dest

    def stop(self) -> None:
        with quiet(), contextlib.suppress(Exception):
            self.algo.stop()


def sampling_seed(plan) -> int:
    """The seed the env runners start from: the run's seed, or for a resume the seed plus
    the agent-steps of the checkpoint it resumes from (so a resumed segment does not replay
    the episodes of the run's first segment; SB3 resumes do the same)."""
    if not plan.resume:
        return int(plan.seed)
    return (int(plan.seed) + int(_newest_readable(plan.candidates) or 0)) % (MAX_SEED + 1)


def sync_env_runners(algo, timeout_s: float = 120.0) -> None:
    """Push the learner's weights to every env runner and wait for it. (In Ray 2.60
    ``restore_from_path`` sends them fire-and-forget, and the remote env runners were seen
    to sample the next iteration with their initial weights; tests/test_rllib.py checks.)"""
    algo.env_runner_group.sync_weights(from_worker_or_learner_group=algo.learner_group, inference_only=True,
                                       timeout_seconds=timeout_s)


def build(plan):
    """``(Trainer, plan)``: a new Algorithm, or for a resume the newest intact checkpoint's
    (``plan.checkpoint``, ``plan.skipped``). Ray must be running. Writes nothing."""
    with quiet():
        cfg = algo_config(plan.env, plan.hyperparams, sampling_seed(plan))
        algo = cfg.build_algo()
    if not plan.resume:
        return Trainer(plan, algo, {"agent_steps": 0, "env_steps": 0, "iteration": 0}), plan
    skipped: list[tuple[Path, str]] = []
    for steps, path in plan.candidates:
        try:
            state = read_state(path)
            if state["agent_steps"] != steps:
                raise InputError(f"it holds {state['agent_steps']} agent-steps, not {steps}")
            if not (path / "rllib_checkpoint.json").is_file() or not (path / MODULE_SUBDIR).is_dir():
                raise InputError("its RLlib files are missing")
            with quiet():
                algo.restore_from_path(str(path.resolve()))
                sync_env_runners(algo)
        except InputError as exc:
            skipped.append((path, str(exc)))
            continue
        except Exception as exc:  # noqa: BLE001 - unpickling/torch errors all mean corrupt
            skipped.append((path, f"it is corrupt or unreadable ({type(exc).__name__}: {str(exc)[:160]})"))
            continue
        return Trainer(plan, algo, state), replace(plan, checkpoint=(steps, path), skipped=tuple(skipped))
    with quiet(), contextlib.suppress(Exception):
        algo.stop()
    why = "; ".join(f"{p.name}: {w}" for p, w in skipped)
    raise InputError(f"cannot resume: no intact checkpoint in {plan.run_dir / 'checkpoints'} ({why})")


# ------------------------------------------------------------------------------ training
METRIC_FIELDS = ("iteration", "agent_steps", "env_steps", "wall_time_s", "agent_steps_per_s", "episode_return_mean",
                 "episode_len_mean", "episodes", "tracking_cost", "rms_distance", "min_separation", "collisions")


def _metrics_row(result: dict[str, Any], tr: Trainer, wall: float, dt: float, d_steps: int) -> dict[str, Any]:
    er = result.get("env_runners", {}) or {}

    def num(key):
        v = er.get(key)
        return None if v is None or (isinstance(v, float) and math.isnan(v)) else round(float(v), 6)

    return {"iteration": tr.iteration, "agent_steps": tr.agent_steps, "env_steps": tr.env_steps,
            "wall_time_s": round(wall, 3), "agent_steps_per_s": round(d_steps / max(dt, 1e-9), 1),
            "episode_return_mean": num("episode_return_mean"), "episode_len_mean": num("episode_len_mean"),
            "episodes": num("num_episodes_lifetime"), "tracking_cost": num("tracking_cost"),
            "rms_distance": num("rms_distance"), "min_separation": num("min_separation"),
            "collisions": num("collisions")}


class _TensorBoard:
    """TensorBoard logs of the RLlib route, as the SB3 route writes them: ``RUN/tb/rllib_ppo_<k>``
    (a new ``k`` per training segment), one scalar per ``metrics.csv`` column and iteration,
    against agent-steps. Without the ``tensorboard`` package nothing is written."""

    def __init__(self, run_dir: Path):
        self.writer = None
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:  # pragma: no cover - tensorboard comes with the train extra
            return
        root = run_dir / "tb"
        k = 1
        while (root / f"{ALGO.replace('-', '_')}_{k}").exists():
            k += 1
        self.writer = SummaryWriter(str(root / f"{ALGO.replace('-', '_')}_{k}"))

    def write(self, row: dict[str, Any], step: int) -> None:
        if self.writer is None:
            return
        for key, value in row.items():
            if key not in ("iteration", "agent_steps") and isinstance(value, int | float):
                self.writer.add_scalar(f"rllib/{key}", float(value), step)
        self.writer.flush()

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


def _append_metrics(run_dir: Path, row: dict[str, Any]) -> None:
    path = run_dir / METRICS_CSV
    buf = io.StringIO(newline="")
    w = csv.DictWriter(buf, fieldnames=METRIC_FIELDS)
    if not path.is_file():
        w.writeheader()
    w.writerow({k: ("" if row.get(k) is None else outputs.csv_cell(row[k])) for k in METRIC_FIELDS})
    outputs.append_text(path, buf.getvalue())


def _trim_metrics(run_dir: Path, iteration: int) -> None:
    """Drop the ``metrics.csv`` rows after ``iteration`` (written by a killed process after
    the checkpoint a resume restores), so the file holds each iteration once."""
    path = run_dir / METRICS_CSV
    if not path.is_file():
        return
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    keep = [r for r in rows if str(r.get("iteration", "")).isdigit() and int(r["iteration"]) <= iteration]
    if len(keep) == len(rows):
        return

    def write(p: Path) -> None:
        with open(p, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=METRIC_FIELDS, extrasaction="ignore")
            w.writeheader()
            w.writerows(keep)

    atomic_write(path, write)
    print(f"note: {METRICS_CSV}: dropped {len(rows) - len(keep)} row(s) after iteration {iteration} "
          "(trained after the checkpoint resumed from)", file=sys.stderr)


class IterationInterrupts(Interrupts):
    """Ctrl-C and SIGTERM are never raised mid-iteration: they stop the loop after the
    current one."""

    def _handle(self, signum, frame) -> None:
        self._note(signum)
        with contextlib.suppress(OSError):
            os.write(2, f"note: {signal_name(signum)}: stopping after the current iteration, then saving a "
                        "checkpoint\n".encode())


def learn(tr: Trainer, plan, progress: bool, guard):
    """Iterate to the plan's ``n_timesteps`` agent-steps, checkpointing; returns a
    :class:`training.train.Segment`."""
    hp = plan.hyperparams
    start, target, freq = tr.agent_steps, int(hp["n_timesteps"]), int(hp["checkpoint_freq"])
    unit = int(hp["train_batch_size"]) * plan.env.n_uavs
    expected = start if target <= start else start + math.ceil((target - start) / unit) * unit
    if expected != max(start, target):
        print(f"note: {ALGO} trains in whole iterations of about {unit} agent-steps (train_batch_size "
              f"{hp['train_batch_size']} x {plan.env.n_uavs} UAVs): --total-timesteps {target} trains to about "
              f"{expected}", file=sys.stderr)
    log = SegmentLog(plan, start, target, expected)
    guard.log = log
    log.rec.update(iteration_start=tr.iteration, num_env_runners=int(hp["num_env_runners"]),
                   sampling_seed=sampling_seed(plan))
    print(f"training {plan.run_dir}: {start} -> {expected} agent-steps (iteration {tr.iteration}, "
          f"{hp['num_env_runners']} env runner(s))", flush=True)
    from uav_pursuit_env.evaluation.progress import Progress

    bar = Progress(max(target, start), ALGO, "agent-steps", enabled=progress and target > start, initial=start)
    tb = _TensorBoard(plan.run_dir)
    last_ckpt = start
    try:
        while tr.agent_steps < target and not guard.pressed:
            t0 = time.perf_counter()
            with quiet():
                result = tr.algo.train()
            dt = time.perf_counter() - t0
            env_steps = int(result.get("num_env_steps_sampled_lifetime") or 0)
            before = tr.agent_steps
            # agent-steps: every UAV acts at every env-step
            tr.env_steps, tr.agent_steps = env_steps, env_steps * plan.env.n_uavs
            tr.iteration = int(tr.algo.iteration)
            if tr.agent_steps <= before:
                raise RuntimeError(f"RLlib sampled no steps in iteration {tr.iteration}")
            with guard.saving():
                row = _metrics_row(result, tr, log.wall_time_s, dt, tr.agent_steps - before)
                _append_metrics(plan.run_dir, row)
                tb.write(row, tr.agent_steps)
                if freq > 0 and tr.agent_steps - last_ckpt >= freq and tr.agent_steps < target:
                    tr.save_checkpoint()
                    last_ckpt = tr.agent_steps
                    log.update(tr.agent_steps)
                    prune_checkpoints(plan.run_dir, plan.keep_checkpoints, rllib_checkpoints)
            bar.set(tr.agent_steps)
    finally:
        bar.close()
        tb.close()
    interrupted = bool(guard.pressed)
    with guard.saving():
        if interrupted:
            print("interrupted: saving a checkpoint", file=sys.stderr, flush=True)
        last = rllib_checkpoints(plan.run_dir)
        if not last or last[0][0] != tr.agent_steps:
            tr.save_checkpoint()
        log.rec["iteration_end"] = tr.iteration
        log.update(tr.agent_steps)
        prune_checkpoints(plan.run_dir, plan.keep_checkpoints, rllib_checkpoints)
    return Segment(start, tr.agent_steps, log.wall_time_s, interrupted, log)


def record(tr: Trainer, plan, seg) -> None:
    """The final model (unless interrupted) and the segment's status in ``train_info.json``."""
    if not seg.interrupted:
        _save_dir(tr.algo, plan.run_dir / MODEL_DIR, tr.state())
    seg.log.update(seg.end_steps, status="interrupted" if seg.interrupted else "finished")
    if not seg.interrupted:
        mark_complete(plan.run_dir)
    print(f"{'stopped' if seg.interrupted else 'done'}: {seg.end_steps} agent-steps (iteration {tr.iteration}), "
          f"{seg.wall_time_s:.1f} s this segment; run folder {plan.run_dir}")


def final_steps(run_dir: Path) -> int | None:
    """The agent-steps of the run's final model ``rllib_model/`` (``None``: none yet)."""
    path = Path(run_dir) / MODEL_DIR
    if not path.exists() and not path.is_symlink():
        return None
    try:
        return read_state(path)["agent_steps"]
    except InputError as exc:
        raise InputError(f"cannot resume: the final model {path} is unreadable ({exc}); move it away to resume "
                         "from the checkpoints") from None


def _newest_readable(candidates) -> int | None:
    """The agent-steps of the newest checkpoint whose ``uav_state.json`` is readable and
    matches its name (checked without Ray; :func:`build` checks the rest)."""
    for steps, path in candidates:
        with contextlib.suppress(InputError):
            if read_state(path)["agent_steps"] == steps:
                return steps
    return None


def run(args: argparse.Namespace, command: str) -> Path:
    """``train`` for an RLlib run: plan (nothing written), start Ray, build or restore the
    Algorithm (nothing written), then under the folder's lock: config, iterations,
    checkpoints, final model."""
    plan = plan_run(args, command)  # bad input fails here, before torch is imported
    import torch

    torch.set_num_threads(max(1, int(args.threads)))
    hp = plan.hyperparams
    final = final_steps(plan.run_dir) if plan.resume else None
    if final is not None and final >= int(hp["n_timesteps"]):
        report_finished(plan, final)  # decided by the final model itself, whatever the checkpoints hold
        return plan.run_dir
    with ray_session(max(2, os.cpu_count() or 1, int(hp["num_env_runners"])), getattr(args, "address", None)):
        tr, plan = build(plan)
        try:
            if plan.resume:
                steps, used = plan.checkpoint
                note_skipped(plan)
                check_not_behind(plan, steps, final)
                print(f"resuming {plan.run_dir} from {used.name} at {steps} agent-steps (iteration {tr.iteration})")
            run_segment(plan, command, rllib_checkpoints,
                        learn=lambda guard: learn(tr, plan, progress=not args.no_progress, guard=guard),
                        record=lambda seg: record(tr, plan, seg), guard=IterationInterrupts(),
                        prepare=(lambda: _trim_metrics(plan.run_dir, tr.iteration)) if plan.resume else None)
        finally:
            tr.stop()
    return plan.run_dir

