"""Train a policy shared by all UAVs with Stable-Baselines3 on the native batched VecEnv.

This module is the command: its flags, and the router to the route that trains (the SB3
route :mod:`training.sb3`, or :mod:`training.rllib` for ``--algo rllib-ppo``); the run
folder and its lifecycle are :mod:`training.runs`, shared by both routes.

Usage (also ``uav-pursuit train``)::

    python -m training.train --n-uavs 2 --total-timesteps 2e6 --seed 0 --out runs/ppo_2uav
    python -m training.train --hyperparams ppo_5uav --out runs/ppo_5uav   # a bundled file by name
    python -m training.train --resume runs/ppo_2uav                       # continue a killed run
    python -m training.train --resume runs/ppo_2uav --total-timesteps 4e6 # train a finished run further

Order of precedence: algorithm defaults (:mod:`training.hyperparams`) < the
``--hyperparams`` file (a path, or a bundled name: ``ppo_2uav``, ``ppo_5uav``, ``sac_2uav``)
< explicit command-line flags; for the env config: the file's ``env:`` section <
``--config`` < ``--set`` < ``--n-uavs``/``--evader`` (a ``note:`` line says when a flag
replaces a ``--set`` value).

The run folder (:mod:`training.runs`) holds:

* ``config.yaml`` / ``config.json``: the resolved env config, hyperparameters, seed and
  the command line (``--resume`` reads ``config.yaml`` back);
* ``tb/``: TensorBoard logs; besides SB3's own scalars, ``env/tracking_cost``,
  ``env/rms_distance``, ``env/min_separation_mean|worst`` and ``env/collisions`` (mean over
  the last 100 finished episodes), grouped in a custom-scalars layout;
* ``checkpoints/ckpt_<steps>.zip`` with ``vecnormalize_<steps>.pkl`` beside it;
* ``model.zip`` (+ ``vecnormalize.pkl``) at the end, and ``train_info.json``.

**One process per run folder.** ``train`` holds the folder's ``train.lock`` while it runs;
a second ``train`` (new or ``--resume``) on the same folder fails with a one-line error
naming the owner (pid, host, start time). A lock left by a killed process is taken over
with a note. A new run needs a new or empty folder: one that holds a run is an error unless
``--overwrite`` (which removes that run's files, :data:`training.runs.RUN_FILES`, and
nothing else) or ``--resume``.

**Nothing is written before everything is checked**: the flags, the files, the
hyperparameters and env config (by building the model), and for ``--resume`` the
checkpoint and its VecNormalize stats (by loading them). Only then is the folder created.

**Steps.** ``--total-timesteps`` counts agent-steps (steps of the ``num_envs * n_uavs``
sub-envs). SB3 trains in whole rollouts, PPO ``n_steps`` x sub-envs and SAC ``train_freq``
x sub-envs agent-steps, so a run ends at the first whole rollout at or above the target: a
``note:`` line says so when the target is not a multiple, and ``train_info.json`` records
both (``asked_steps``, ``end_steps``).

**Checkpoints** are taken between rollouts, after the update, once ``--checkpoint-freq``
agent-steps have passed since the last (``0``: no periodic checkpoints), and always at the
end of a segment and on Ctrl-C, so ``--resume`` works. A checkpoint's name is the step
count stored in it. Every file is written to a temporary name and renamed, so a kill never
leaves a half-written file as the latest; a temporary file left by a killed process is
removed by the next run of the folder. ``--keep-checkpoints N`` keeps the newest ``N``
checkpoints (default: all).

**Resume** loads the newest intact checkpoint: one that cannot be loaded (a corrupt zip, a
missing or corrupt VecNormalize file, a step count that differs from its name) is skipped
for the next older one, and a ``note:`` says which one was used and which were skipped
(those are renamed ``*.corrupt`` once the run continues). A finished run (its final
``model.zip`` at or above the target) is reported as finished and left as it is (exit
status 0), whatever its checkpoints hold; a larger ``--total-timesteps`` trains the extra
steps, and is refused if the newest intact checkpoint is older than the final model (the
final model is never replaced by one retrained from fewer steps). Only
``--total-timesteps``, ``--checkpoint-freq``, ``--keep-checkpoints``, ``--threads`` and
``--no-progress`` apply to a resume; the run's other settings are fixed and giving them is an error. SAC
checkpoints hold the networks but not the replay buffer: a resumed SAC run refills it.

**Ctrl-C** (and SIGTERM, exit status 143) stops training, saves a checkpoint (the steps of the unfinished PPO rollout
are dropped: the checkpoint holds the steps the model was trained on), records the segment
and exits with status 130. While a file is being saved Ctrl-C is deferred, and presses
after the first only print a note, so a double Ctrl-C neither corrupts a checkpoint nor
prints a traceback.

**train_info.json** records each segment (steps, wall time, throughput, command, status)
when it starts, at every checkpoint and when it ends; after a SIGKILL it keeps the killed
segment up to its last checkpoint, and the next ``--resume`` marks it ``killed``; a
segment that failed (a full disk: the error names the file) is marked ``failed``. The
folder's marker ``.uav-pursuit.json`` says ``"complete": true`` once a segment finished.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from uav_pursuit_env.evaluation.cli_args import (
    HelpFormatter,
    add_env_args,
    command_line,
    exit_status,
    finite_float,
    nonneg_int,
    out_dir,
    positive_int,
    report_errors,
    seed_int,
    step_count,
)

from . import hyperparams as H
from .algos import TRAIN_ALGOS
from .runs import RunPlan, TrainingInterrupted, latest_checkpoint, write_config

#: The SB3 route's steps, importable from here too (loaded on first use: SB3 is heavy).
_SB3_NAMES = ("build_model", "learn", "plan_run", "record")


def __getattr__(name: str):
    if name in _SB3_NAMES:
        from . import sb3

        return getattr(sb3, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

PROG = "python -m training.train"


__all__ = ["RunPlan", "TrainingInterrupted", "add_train_args", "latest_checkpoint", "main", "run", "write_config"]


EPILOG = (
    "One train process owns a run folder (train.lock); a folder holding a run needs --resume or "
    "--overwrite. --resume loads the newest intact checkpoint (corrupt ones are skipped, with a note) "
    "and says so when the run is already finished. SB3 trains whole rollouts, so the steps trained can "
    "exceed --total-timesteps (a note says by how much). Ctrl-C saves a checkpoint and exits 130. "
    "SIGTERM likewise, exit 143. Every hyperparameter is checked against its range (docs/limits.md) and a run "
    "whose estimated memory exceeds the limit (8 GiB, UAV_PURSUIT_MEMORY_LIMIT) is refused, before the run "
    "folder exists. Security: checkpoints and vecnormalize files are pickles; resume only runs you trust."
)


def add_train_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--algo", choices=list(TRAIN_ALGOS), default=None,
                   help="algorithm (default: the file's, else ppo); rllib-ppo: RLlib's PPO (training.rllib)")
    p.add_argument(
        "--hyperparams",
        default=None,
        metavar="NAME|YAML",
        help=f"rl-baselines3-zoo style file: a bundled name ({', '.join(H.bundled_names())}) or a path",
    )
    p.add_argument("--n-uavs", type=positive_int, default=None, help="team size (default: the env config's)")
    p.add_argument("--evader", default=None, help="evader mode (default: the env config's, worst_case)")
    p.add_argument("--evaders", default=None, metavar="MODE[,MODE...]",
                   help="train on a mix of evader modes, the scenario copies split evenly between them "
                        "(training.mixed), e.g. worst_case,random_heading; the hyperparameter 'evaders'")
    p.add_argument("--num-envs", type=positive_int, default=None,
                   help="scenario copies; sub-envs = num_envs * n_uavs (default: the file's, else 16)")
    p.add_argument("--total-timesteps", type=step_count(1), default=None, metavar="STEPS",
                   help="agent-steps to train, e.g. 2e6 (default: the file's); SB3 rounds up to whole rollouts")
    p.add_argument("--checkpoint-freq", type=step_count(0), default=None, metavar="STEPS",
                   help="agent-steps between checkpoints; 0: only at the end and on Ctrl-C (default: the file's)")
    p.add_argument("--keep-checkpoints", type=positive_int, default=None, metavar="N",
                   help="keep the newest N checkpoints, removing older ones (default: keep all)")
    p.add_argument("--seed", type=seed_int, default=None, help="seed of the run (default: 0)")
    p.add_argument("--out", type=out_dir, default=None,
                   help="run folder, new or empty (default: runs/<algo>_<N>uav_<evader>_s<seed>)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the run already in --out (its config, checkpoints, model and logs)")
    p.add_argument("--resume", type=Path, default=None, metavar="RUN_DIR",
                   help="continue RUN_DIR from its newest intact checkpoint, with its saved settings")
    p.add_argument("--num-env-runners", type=nonneg_int, default=None, metavar="N",
                   help="--algo rllib-ppo: RLlib sampling processes (default: the file's, else 2)")
    p.add_argument("--address", default=None, metavar="ADDR",
                   help="--algo rllib-ppo: run on this Ray cluster (auto, HOST:PORT, ray://...; "
                        "docs/cluster.md); default: a private local Ray")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--threads", type=positive_int, default=1, help="torch threads")
    g = p.add_argument_group("safe learning (training.safe)")
    g.add_argument("--shield", default=None, metavar="FILTER",
                   help="train with baselines.SafetyShield in the loop (a registered filter: reciprocal, "
                        "gatekeeper, cbf, orca, paper, vo); "
                        "the run's policy is then loaded shielded")
    g.add_argument("--shield-opt", action="append", default=[], metavar="KEY=VALUE", dest="shield_opts",
                   help="a shield option (repeatable), e.g. margin=5")
    g.add_argument("--shield-penalty", type=finite_float(0.0), default=None, metavar="P",
                   help="reward penalty per shielded (changed) action (default 0)")
    g.add_argument("--lagrangian", action="store_true",
                   help="add -lambda * collision cost per agent-step, lambda adapted by dual ascent")
    g.add_argument("--cost-limit", type=finite_float(0.0), default=None, metavar="C",
                   help="--lagrangian: the mean episode cost (collision pair-steps) to hold")
    g.add_argument("--lagrange-lr", type=finite_float(0.0), default=None, metavar="LR",
                   help="--lagrangian: dual step (default 0.05)")
    g.add_argument("--lagrange-init", type=finite_float(0.0), default=None, metavar="L0",
                   help="--lagrangian: initial lambda (default 0)")
    g.add_argument("--init-from", default=None, metavar="MODEL",
                   help="a new run starts from this model's weights and VecNormalize stats "
                        "(a run folder, a model .zip or a pretrained name; same algo and network)")
    b = p.add_argument_group("behaviour cloning warm start (training.imitation)")
    b.add_argument("--bc-steps", type=step_count(1), default=None, metavar="STEPS",
                   help="a new PPO run first clones the tracker (at --bc-alpha) from STEPS agent-steps of its "
                        "demonstrations on the run's env, then trains")
    b.add_argument("--bc-alpha", type=finite_float(0.0), default=None, metavar="A",
                   help="--bc-steps: the demonstrating tracker's alpha (default 0: u*)")
    b.add_argument("--bc-epochs", type=positive_int, default=None, metavar="E",
                   help="--bc-steps: passes over the demonstrations (default 10)")
    b.add_argument("--bc-teacher", choices=("tracker", "shielded"), default=None,
                   help="--bc-steps: fit the tracker's command ('tracker', default) or the command the run's "
                        "shield flies around it ('shielded'; needs --shield)")
    add_env_args(p)


def run(args: argparse.Namespace, command: str, callbacks: tuple = ()) -> Path:
    """Train (or resume) and return the run folder; ``command`` is recorded with the run.
    An RLlib run (``--algo rllib-ppo``, :func:`training.rllib.wants_rllib`) goes to
    :func:`training.rllib.run` (which takes no SB3 callbacks), every other to
    :func:`training.sb3.run` (``callbacks``: further SB3 callbacks)."""
    from . import rllib, sb3

    if rllib.wants_rllib(args):
        return rllib.run(args, command)
    return sb3.run(args, command, callbacks)


def main(argv: list[str] | None = None) -> int:
    entry = argv is None
    argv = list(sys.argv[1:] if argv is None else argv)
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0], epilog=EPILOG,
                                formatter_class=HelpFormatter)
    add_train_args(p)
    args = p.parse_args(argv)

    def train() -> int:
        run(args, command=command_line(PROG, argv))
        return 0

    return exit_status(report_errors(train), entry)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
