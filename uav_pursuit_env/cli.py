"""``uav-pursuit``: the project's command line.

Subcommands are contributed by the three packages, each from a module whose import is
light (heavy imports happen inside the command):

* ``uav_pursuit_env.cli``: ``render``, ``bench``
* ``baselines.cli``: ``evaluate``, ``head-on``, ``sweep``
* ``training.cli``: ``train``, ``compare``

Every command that writes results writes them as CSV/JSON next to ``config.json``, the
resolved configuration that produced them.
"""

from __future__ import annotations

import argparse
import importlib
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

from .config import UAVPursuitConfig

PROVIDERS = ("uav_pursuit_env.cli", "baselines.cli", "training.cli")
REPO_ROOT = Path(__file__).resolve().parents[1]


# ---------------------------------------------------------------------------------- helpers
def parse_value(text: str) -> Any:
    """A ``--set`` value: JSON if it parses (numbers, true/false, null), else a string."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def add_env_args(p: argparse.ArgumentParser, **defaults: Any) -> None:
    """``--config FILE.json`` and repeated ``--set key=value`` env-config overrides."""
    p.add_argument("--config", type=Path, default=None, help="env config JSON file")
    p.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
        help="override an env config field, e.g. --set n_uavs=5 (repeatable)",
    )
    p.set_defaults(_env_defaults=defaults)


def env_config_from_args(args: argparse.Namespace, **forced: Any) -> UAVPursuitConfig:
    """Defaults of the command < ``--config`` file < ``--set`` < ``forced``."""
    data: dict[str, Any] = dict(getattr(args, "_env_defaults", {}) or {})
    if getattr(args, "config", None) is not None:
        if not args.config.exists():
            raise SystemExit(f"error: config file not found: {args.config}")
        data.update(json.loads(args.config.read_text()))
    for item in getattr(args, "overrides", []) or []:
        if "=" not in item:
            raise SystemExit(f"error: --set expects KEY=VALUE, got {item!r}")
        k, v = item.split("=", 1)
        data[k.strip()] = parse_value(v.strip())
    data.update(forced)
    try:
        return UAVPursuitConfig.from_dict(data)
    except (TypeError, ValueError) as exc:
        raise SystemExit(f"error: invalid env config: {exc}") from None


def prepare_out(path: str | Path, **resolved: Any) -> Path:
    """Create the output folder and write ``config.json`` with the resolved settings."""
    out = Path(path)
    out.mkdir(parents=True, exist_ok=True)
    blob = {k: (v.to_dict() if isinstance(v, UAVPursuitConfig) else v) for k, v in resolved.items()}
    (out / "config.json").write_text(json.dumps(blob, indent=2, sort_keys=True, default=str) + "\n")
    return out


# ---------------------------------------------------------------------------------- render
def _render(args: argparse.Namespace) -> int:
    import numpy as np

    from .render import plot_trajectories, save_animation
    from .rollout import episode_frames, rollout

    cfg = env_config_from_args(args)
    if args.policy == "tracker":
        from baselines import CollisionAvoidanceTracker

        tracker = CollisionAvoidanceTracker(cfg, alpha=args.alpha)
        policy = tracker.act_batch
    elif args.policy == "random":
        rng = np.random.default_rng(args.seed)
        policy = lambda o: rng.uniform(-1, 1, o.shape[:-1] + (2,))  # noqa: E731
    else:
        policy = lambda o: np.zeros(o.shape[:-1] + (2,))  # noqa: E731
    out = prepare_out(args.out, env=cfg, policy=args.policy, alpha=args.alpha, seed=args.seed)
    res = rollout(cfg, policy, [args.seed], record=True)
    save_animation(episode_frames(cfg, res, 0, every=args.every), out / f"episode.{args.format}", fps=args.fps)
    title = f"{args.policy}, seed {args.seed}"
    plot_trajectories(res.uav_pos[:, 0], res.target_pos[:, 0], out / "trajectory.png", title=title)
    (out / "metrics.json").write_text(json.dumps(res.summary(), indent=2) + "\n")
    print(json.dumps(res.summary(), indent=2))
    print(f"wrote {out}/episode.{args.format}, trajectory.png, metrics.json")
    return 0


def _bench(args: argparse.Namespace) -> int:
    script = REPO_ROOT / "benchmarks" / f"bench_{args.which}.py"
    if not script.exists():
        raise SystemExit(f"error: benchmark script not found: {script} (run from a source checkout)")
    return subprocess.call([sys.executable, str(script), *args.rest])


def add_subcommands(sub) -> None:
    p = sub.add_parser("render", help="roll out one episode and write a GIF/MP4 and a trajectory plot")
    add_env_args(p)
    p.add_argument("--policy", choices=["tracker", "zero", "random"], default="tracker")
    p.add_argument("--alpha", type=float, default=0.02, help="tracker's alpha")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--every", type=int, default=1, help="keep every n-th frame")
    p.add_argument("--fps", type=int, default=10)
    p.add_argument("--format", choices=["gif", "mp4"], default="gif")
    p.add_argument("--out", type=Path, default=Path("results/render"))
    p.set_defaults(func=_render)

    p = sub.add_parser("bench", help="run a benchmark script from benchmarks/")
    p.add_argument("which", choices=["env", "baseline", "train"])
    p.add_argument("rest", nargs=argparse.REMAINDER, help="arguments for the script")
    p.set_defaults(func=_bench)


# ---------------------------------------------------------------------------------- main
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="uav-pursuit", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in PROVIDERS:
        try:
            mod = importlib.import_module(name)
        except ImportError as exc:  # e.g. training extras not installed
            if name == __name__:
                raise
            print(f"note: {name} unavailable ({exc})", file=sys.stderr)
            continue
        mod.add_subcommands(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
