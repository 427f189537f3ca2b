"""``uav-pursuit render``: one episode of a policy as a GIF/MP4, a trajectory plot and its
metrics. It sits on the top floor because its default policy, the scripted tracker, comes
from :mod:`baselines`."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from uav_pursuit_env.cli_args import add_env_args, env_config_from_args, positive_int, prepare_out
from uav_pursuit_env.errors import InputError

POLICIES = ("tracker", "zero", "random")


def make_policy(name: str, cfg, alpha: float, seed: int):
    """A batched policy ``obs (..., D) -> actions (..., 2)`` by name (one of :data:`POLICIES`)."""
    import numpy as np

    if name == "tracker":
        from baselines import CollisionAvoidanceTracker

        return CollisionAvoidanceTracker(cfg, alpha=alpha).act_batch
    if name == "random":
        rng = np.random.default_rng(seed)
        return lambda o: rng.uniform(-1, 1, o.shape[:-1] + (2,))
    if name == "zero":
        return lambda o: np.zeros(o.shape[:-1] + (2,))
    raise InputError(f"unknown policy {name!r}; one of {POLICIES}")


def _render(args: argparse.Namespace, argv: list[str]) -> int:
    from uav_pursuit_env.render import plot_trajectories, save_animation
    from uav_pursuit_env.rollout import episode_frames, rollout

    cfg = env_config_from_args(args)
    policy = make_policy(args.policy, cfg, args.alpha, args.seed)
    out = prepare_out(args.out, env=cfg, policy=args.policy, alpha=args.alpha, seed=args.seed)
    res = rollout(cfg, policy, [args.seed], record=True)
    save_animation(episode_frames(cfg, res, 0, every=args.every), out / f"episode.{args.format}", fps=args.fps)
    title = f"{args.policy}, seed {args.seed}"
    plot_trajectories(res.uav_pos[:, 0], res.target_pos[:, 0], out / "trajectory.png", title=title)
    (out / "metrics.json").write_text(json.dumps(res.summary(), indent=2) + "\n")
    print(json.dumps(res.summary(), indent=2))
    print(f"wrote {out}/episode.{args.format}, trajectory.png, metrics.json")
    return 0


def add_subcommands(sub) -> None:
    p = sub.add_parser("render", help="roll out one episode and write a GIF/MP4 and a trajectory plot")
    add_env_args(p)
    p.add_argument("--policy", choices=POLICIES, default="tracker")
    p.add_argument("--alpha", type=float, default=0.02, help="tracker's alpha")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--every", type=positive_int, default=1, help="keep every n-th frame")
    p.add_argument("--fps", type=positive_int, default=10)
    p.add_argument("--format", choices=["gif", "mp4"], default="gif")
    p.add_argument("--out", type=Path, default=Path("results/render"))
    p.set_defaults(func=_render)
