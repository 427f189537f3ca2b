"""Learned policies against the paper's scripted tracker on one fixed, seeded suite.

Usage (``uav-pursuit compare``)::

    uav-pursuit compare --suite random_2uav --alphas 0,0.01,0.02,0.05 \\
        --models ppo_2uav_worst_case,runs/my_run --out results/compare
    uav-pursuit compare --demo          # what `make demo` runs

A *suite* is ``training/suites/<name>.json`` (or any path): the env config overrides, the
seeds (episode ``k`` starts from ``default_rng(seeds[k])``) and the evader seed, so every
policy faces exactly the same scenarios (:mod:`uav_pursuit_env.rollout`). The suite
decides the env; a model trained for another team size is skipped with a note.

Writes to ``--out``: ``config.json`` (suite + policies), ``results.csv``, ``results.md``
(per policy: tracking cost mean ± std, RMS distance, minimum separation mean and worst,
collisions, compute time per UAV decision, and the cost relative to the tracker at the
reference alpha; the table and plot formats are :mod:`uav_pursuit_env.results`'s, costs in
km²·s), ``cost_vs_separation.png`` (the tracker's alpha sweep as a curve, learned
policies as points) and ``anim_<policy>.gif`` (the suite's first episode).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from uav_pursuit_env.cli_args import add_env_args, env_config_from_args, float_list, positive_int, prepare_out
from uav_pursuit_env.errors import InputError
from uav_pursuit_env.results import (
    TABLE_NOTE,
    markdown_table,
    plot_cost_vs_separation,
    summary_columns,
    tracker_label,
    write_csv,
)

SUITES = Path(__file__).parent / "suites"
DEMO_ALPHAS = (0.0, 0.01, 0.02, 0.05, 0.1)
DEMO_MODELS = ("ppo_2uav_worst_case", "ppo_5uav_worst_case")
DEMO_SUITES = ("random_2uav", "head_on", "random_5uav")
REF_ALPHA = 0.02


def load_suite(name_or_path: str | Path) -> dict[str, Any]:
    p = Path(name_or_path)
    if not p.exists():
        p = SUITES / f"{name_or_path}.json"
    if not p.exists():
        names = sorted(f.stem for f in SUITES.glob("*.json"))
        raise InputError(f"unknown suite {name_or_path!r}; bundled: {', '.join(names)}")
    try:
        suite = json.loads(p.read_text())
    except json.JSONDecodeError as exc:
        raise InputError(f"suite {p} is not valid JSON: {exc}") from None
    if not isinstance(suite, dict):
        raise InputError(f"suite {p} must hold a JSON object, got {type(suite).__name__}")
    seeds = suite.get("seeds")
    if not seeds:
        raise InputError(f"suite {p} has no seeds")
    if not isinstance(seeds, list) or not all(isinstance(s, int) and not isinstance(s, bool) for s in seeds):
        raise InputError(f"suite {p}: seeds must be a list of integers")
    if not isinstance(suite.get("env", {}), dict):
        raise InputError(f"suite {p}: env must be an object of config fields")
    suite.setdefault("name", p.stem)
    suite.setdefault("env", {})
    suite.setdefault("evader_seed", 0)
    return suite


@dataclass
class Entry:
    name: str
    kind: str  # "tracker" or "learned"
    alpha: float | None
    policy: Any
    source: str = ""


def add_compare_args(p: argparse.ArgumentParser) -> None:
    from baselines.commands import add_avoidance_args

    p.add_argument("--suite", default="random_2uav", help="suite name in training/suites or a JSON path")
    p.add_argument("--alphas", type=float_list(minimum=0.0, allow_empty=True), default=[0.0, 0.01, 0.02, 0.05],
                   help="tracker alphas, comma-separated ('' for none; default 0,0.01,0.02,0.05)")
    p.add_argument("--r-th", type=float, default=1000.0, help="tracker's activation radius (m)")
    p.add_argument(
        "--models",
        default="",
        help="learned models: run folders, zips or pretrained names, comma-separated",
    )
    p.add_argument("--episodes", type=positive_int, default=None, help="use only the suite's first N seeds")
    p.add_argument("--out", type=Path, default=None, help="default results/compare/<suite>")
    p.add_argument("--no-gif", action="store_true", help="skip the animations")
    p.add_argument("--gif-every", type=positive_int, default=2, help="keep every n-th frame in the GIFs")
    p.add_argument(
        "--demo",
        action="store_true",
        help="embedded default: shipped models vs the tracker on random_2uav, head_on, random_5uav",
    )
    p.add_argument("--threads", type=positive_int, default=1, help="torch threads (default 1)")
    add_avoidance_args(p)
    add_env_args(p)


def _tracker(cfg, alpha: float, r_th: float, **tracker_kw):
    from baselines import CollisionAvoidanceTracker

    return CollisionAvoidanceTracker(cfg, alpha=alpha, r_th=r_th, **tracker_kw).act_batch


def tracker_options(args: argparse.Namespace) -> dict[str, Any]:
    """The tracker's reading options (``--centre``, ``--escape``, ``--activation``,
    ``--budget``, ``--head-on-cone``) as constructor keywords."""
    return {"centre": args.centre, "escape": args.escape, "activation": args.activation, "budget": args.budget,
            "head_on_cone_deg": args.head_on_cone}


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)


def compare_suite(
    suite: dict,
    cfg,
    alphas,
    models,
    out: Path,
    r_th: float = 1000.0,
    gif: bool = True,
    gif_every: int = 2,
    episodes: int | None = None,
    progress: bool = True,
    tracker_kw: dict[str, Any] | None = None,
) -> list[dict[str, Any]]:
    """Run every policy on the suite; write the table, plot and GIFs; return the rows.
    ``tracker_kw`` (``centre``, ``escape``, ``activation``, ``budget``, ``head_on_cone_deg``)
    go to the tracker (default: its default reading)."""
    from uav_pursuit_env.rollout import episode_frames, rollout

    from .policy import LearnedPolicy

    seeds = list(suite["seeds"])[: episodes or None]
    tracker_kw = dict(tracker_kw or {})
    entries: list[Entry] = [Entry(tracker_label(a), "tracker", a, _tracker(cfg, a, r_th, **tracker_kw))
                            for a in alphas]
    skipped = []
    for m in models:
        lp = m if isinstance(m, LearnedPolicy) else LearnedPolicy(m)
        tcfg = lp.env_config
        if tcfg is not None and tcfg.n_uavs != cfg.n_uavs:
            skipped.append(f"{lp.name} (trained with {tcfg.n_uavs} UAVs, suite has {cfg.n_uavs})")
            continue
        entries.append(Entry(lp.name, "learned", None, lp, str(lp.path)))
    for s in skipped:
        print(f"note: skipping {s}", file=sys.stderr)
    if not entries:
        raise InputError("nothing to compare (no alphas and no matching models)")
    out = prepare_out(
        out,
        env=cfg,
        suite={k: v for k, v in suite.items() if k != "seeds"},
        seeds=seeds,
        alphas=list(alphas),
        r_th=r_th,
        tracker=tracker_kw,
        models=[e.source for e in entries if e.kind == "learned"],
        skipped=skipped,
    )
    start_hit = _starts_in_collision(cfg, seeds)
    rows: list[dict[str, Any]] = []
    for e in entries:
        t0 = time.perf_counter()
        res = rollout(
            cfg,
            e.policy,
            seeds,
            evader_seed=int(suite.get("evader_seed", 0)),
            record=gif,
            progress=progress,
            desc=e.name,
        )
        s = res.summary()
        s["collision_episodes_excl_start"] = int(np.sum((res.collisions > 0) & ~start_hit))
        rows.append(
            {
                "policy": e.name,
                "kind": e.kind,
                "alpha": e.alpha,
                **s,
                "wall_s": round(time.perf_counter() - t0, 2),
                "source": e.source,
            }
        )
        if gif:
            from uav_pursuit_env.render import save_animation

            frames = episode_frames(cfg, res, 0, every=max(1, gif_every))
            save_animation(frames, out / f"anim_{_safe(e.name)}.gif", fps=10)
    ref = next((r for r in rows if r["kind"] == "tracker" and r["alpha"] == REF_ALPHA), None)
    for r in rows:
        r["cost_vs_ref"] = (r["tracking_cost_mean"] / ref["tracking_cost_mean"]) if ref else None
    note = (
        (
            f"{int(start_hit.sum())} of {len(seeds)} episodes start with two UAVs closer than "
            f"collision_distance = {cfg.collision_distance:g} m (a collision no policy can avoid); "
            "the column '… not starting in one' leaves them out."
        )
        if start_hit.any()
        else ""
    )
    write_tables(rows, out, suite["name"], len(seeds), ref is not None, note)
    title = f"{suite['name']} ({len(seeds)} episodes)"
    plot_cost_vs_separation(rows, out / "cost_vs_separation.png", title)
    return rows


def _starts_in_collision(cfg, seeds) -> np.ndarray:
    """Episodes whose initial state already has a pair within ``collision_distance``."""
    from uav_pursuit_env.rollout import suite_initial_states

    p = suite_initial_states(cfg, seeds)["uav_pos"]  # (E, N, 2)
    d = np.linalg.norm(p[:, :, None] - p[:, None, :], axis=-1)
    d[:, np.arange(p.shape[1]), np.arange(p.shape[1])] = np.inf
    return d.min(axis=(1, 2)) < cfg.collision_distance


CSV_FIELDS = (
    "policy",
    "kind",
    "alpha",
    "episodes",
    "tracking_cost_mean",
    "tracking_cost_std",
    "cost_vs_ref",
    "rms_distance_mean",
    "rms_distance_std",
    "min_separation_mean",
    "min_separation_std",
    "min_separation_worst",
    "collisions",
    "episodes_with_collision",
    "collision_episodes_excl_start",
    "return_mean",
    "decision_time_us",
    "wall_s",
    "source",
)


def write_tables(rows, out: Path, suite_name: str, n: int, has_ref: bool, note: str = "") -> None:
    """``results.csv`` (raw SI values) and ``results.md`` (the shared summary table)."""
    write_csv(out / "results.csv", rows, CSV_FIELDS)
    ref = tracker_label(REF_ALPHA)
    md = [f"# {suite_name}: {n} episodes", "", TABLE_NOTE, "",
          markdown_table(rows, summary_columns(ref_label=ref, excl_start=True)), ""]
    if note:
        md += [note, ""]
    if not has_ref:
        md.append(f"(no {ref} in this run, so no relative cost)")
    (out / "results.md").write_text("\n".join(md) + "\n")


def run(args: argparse.Namespace) -> list[dict[str, Any]]:
    import torch

    from .policy import PRETRAINED, LearnedPolicy

    torch.set_num_threads(max(1, int(args.threads)))
    if args.demo:
        out_root = args.out or Path("results/compare_demo")
        models = [LearnedPolicy(m) for m in DEMO_MODELS if (PRETRAINED / m / "model.zip").exists()]
        missing = [m for m in DEMO_MODELS if not (PRETRAINED / m / "model.zip").exists()]
        if missing:
            print(f"note: pretrained model(s) not shipped: {', '.join(missing)}", file=sys.stderr)
        jobs = [(name, out_root / name) for name in DEMO_SUITES]
        alphas = list(DEMO_ALPHAS)
    else:
        models = [m.strip() for m in args.models.split(",") if m.strip()]
        alphas = list(args.alphas)
        jobs = [(args.suite, args.out)]
    all_rows = []
    for name, out in jobs:
        suite = load_suite(name)
        cfg = env_config_from_args(args, defaults=suite["env"])
        out = Path(out or Path("results/compare") / _safe(suite["name"]))
        t0 = time.perf_counter()
        rows = compare_suite(
            suite,
            cfg,
            alphas,
            models,
            out,
            r_th=args.r_th,
            gif=not args.no_gif,
            gif_every=args.gif_every,
            episodes=args.episodes,
            tracker_kw=tracker_options(args),
        )
        n = min(len(suite["seeds"]), args.episodes or len(suite["seeds"]))
        print(f"\n({suite['name']}: {n} episodes in {time.perf_counter() - t0:.1f} s)\n")
        print((out / "results.md").read_text())
        print(
            f"\nwrote {out}/results.md, results.csv, cost_vs_separation.png" + ("" if args.no_gif else ", anim_*.gif")
        )
        all_rows.extend({"suite": suite["name"], **r} for r in rows)
    if args.demo:
        parts = [(out / "results.md").read_text() for _, out in jobs]
        (out_root / "summary.md").write_text("\n".join(parts))
        print(f"wrote {out_root}/summary.md")
    return all_rows
