"""Pool ``uav-pursuit safety-eval`` runs over consecutive seed blocks into one table.

Each ``--runs`` folder is a ``safety-eval`` output folder (its ``episodes.csv``: one row per
episode and configuration). Runs are grouped by ``--label`` (one label per run, e.g. the
nominal policy); the episodes of one label and configuration are pooled (a seed may appear
once). ``--reference`` folders (the unshielded tracker at ``alpha = 0.02``, say) give the
paired cost ratio and separation difference over the seeds both hold. Per label and
configuration the table gives: episodes; certified-avoidable episodes; collisions there with
the exact one-sided 95 % Clopper-Pearson upper bound; the mean tracking cost and minimum
separation with 95 % BCa intervals (all episodes); the paired cost ratio and separation
difference to the reference (95 % BCa); the intervention rate (UAV decisions the shield
changed).

A run made with ``safety-eval --certified-only`` rolled out only its certified-avoidable
episodes: it adds to the certified-avoidable count and the collisions there, and to nothing
else, so cost, separation, the paired figures and the intervention rate stay over runs that
rolled out every episode of their block (the "episodes" column counts those).

    python benchmarks/pool_safety_eval.py --runs A B --label ustar ustar --reference R --out pooled.md
"""

from __future__ import annotations

import argparse
import csv
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

if __package__ in (None, ""):  # run as a script from a checkout: the repo root holds the packages
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from uav_pursuit_env.evaluation.cli_args import HelpFormatter, out_file  # noqa: E402
from uav_pursuit_env.sim.errors import InputError  # noqa: E402


def read_episodes(folder: Path) -> list[dict]:
    """The rows of a run's ``episodes.csv``, each with ``"_full"``: whether the run rolled out
    every episode of its block (not ``--certified-only``)."""
    path = Path(folder) / "episodes.csv"
    if not path.is_file():
        raise InputError(f"{folder}: no episodes.csv (a safety-eval output folder is needed)")
    full = not _certified_only(Path(folder))
    with open(path, newline="") as f:
        return [{**r, "_full": full} for r in csv.DictReader(f)]


def _certified_only(folder: Path) -> bool:
    from uav_pursuit_env.sim.userdata import parse_json, read_user_text

    path = folder / "results.json"
    if not path.is_file():
        return False
    doc = parse_json(read_user_text(path, "results.json"), str(path))
    return bool(doc.get("certified_only", False)) if isinstance(doc, dict) else False


def pool(folders, labels) -> dict[tuple[str, str], dict[int, dict]]:
    """``{(label, config): {seed: episode}}``; a seed twice in one group is an error."""
    out: dict[tuple[str, str], dict[int, dict]] = defaultdict(dict)
    for folder, label in zip(folders, labels):
        for r in read_episodes(folder):
            key, seed = (label, r["config"]), int(r["seed"])
            if seed in out[key]:
                raise InputError(f"seed {seed} of {r['config']} appears twice under label {label!r}")
            out[key][seed] = r
    return out


def summarise(eps: dict[int, dict], ref: dict[int, dict] | None) -> dict:
    from uav_pursuit_env.evaluation.stats import bootstrap_mean, clopper_pearson_upper, paired_difference, paired_ratio

    every = sorted(eps)
    av = np.array([eps[s]["certificate"] == "avoidable" for s in every])
    coll_all = np.array([eps[s]["collided"] == "True" for s in every])
    k, n = int((coll_all & av).sum()), int(av.sum())
    seeds = [s for s in every if eps[s]["_full"]]  # blocks rolled out in full: cost, separation, interventions
    rows = [eps[s] for s in seeds]
    coll = np.array([r["collided"] == "True" for r in rows], dtype=bool)
    cost = np.array([float(r["tracking_cost"]) for r in rows])
    sep = np.array([float(r["min_separation"]) for r in rows])
    ch = [r["changed"] for r in rows]
    dec = np.array([int(r["decisions"]) for r in rows])
    res = {"episodes": len(seeds), "first_seed": seeds[0] if seeds else None,
           "last_seed": seeds[-1] if seeds else None, "all_first": every[0], "all_last": every[-1],
           "avoidable": n, "collisions": k, "upper95": clopper_pearson_upper(k, n) if n else None,
           "all_collisions": int(coll.sum()), "cost": bootstrap_mean(cost) if seeds else None,
           "sep": bootstrap_mean(sep) if seeds else None,
           "intervention": (sum(int(c) for c in ch) / dec.sum()) if seeds and all(
               c not in ("", None) for c in ch) else None}
    if ref:
        both = [s for s in seeds if s in ref and ref[s]["_full"]]  # pairs where both rolled out every episode
        if both:
            c0 = np.array([float(eps[s]["tracking_cost"]) for s in both])
            c1 = np.array([float(ref[s]["tracking_cost"]) for s in both])
            s0 = np.array([float(eps[s]["min_separation"]) for s in both])
            s1 = np.array([float(ref[s]["min_separation"]) for s in both])
            res.update(paired=len(both), ratio=paired_ratio(c0, c1), diff=paired_difference(s0, s1))
    return res


def _iv(iv, f="{:.3f}", scale=1.0) -> str:
    if iv is None:
        return "–"
    return f"{f.format(iv.estimate * scale)} [{f.format(iv.lo * scale)}, {f.format(iv.hi * scale)}]"


def table(summary: dict[tuple[str, str], dict]) -> str:
    from uav_pursuit_env.evaluation.results import COST_UNIT, cost_in_unit

    scale = cost_in_unit(1.0)
    head = ["nominal", "config", "episodes (seeds)", "certified avoidable (seeds)", "collisions there",
            "95 % upper bound", "all collision episodes", f"cost [{COST_UNIT}] [95 % CI]",
            "paired episodes", "cost / reference [95 % CI]", "min sep [m] [95 % CI]",
            "sep − reference [m] [95 % CI]", "intervention rate"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for (label, config), r in summary.items():
        ub = "–" if r["upper95"] is None else f"{100 * r['upper95']:.4f} %"
        ratio = _iv(r["ratio"]) if "ratio" in r else "–"
        diff = _iv(r["diff"], "{:+.1f}") if "diff" in r else "–"
        inter = "–" if r["intervention"] is None else f"{100 * r['intervention']:.2f} %"
        seeds = f"{r['episodes']} ({r['first_seed']}–{r['last_seed']})" if r["episodes"] else "0"
        avoidable = f"{r['avoidable']} ({r['all_first']}–{r['all_last']})"
        cells = [label, config, seeds, avoidable, f"**{r['collisions']}**", ub, str(r["all_collisions"]),
                 _iv(r["cost"], "{:.1f}", scale), str(r.get("paired", "–")), ratio, _iv(r["sep"], "{:.1f}"),
                 diff, inter]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def build_parser(prog: str | None = None) -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n\n")[0], formatter_class=HelpFormatter)
    ap.add_argument("--runs", nargs="+", type=Path, required=True, help="safety-eval output folders")
    ap.add_argument("--label", nargs="+", required=True, help="one label per run (runs with one label are pooled)")
    ap.add_argument("--reference", nargs="*", type=Path, default=[], help="reference runs (paired figures)")
    ap.add_argument("--out", type=out_file, default=None, help="write the table (markdown) here as well")
    return ap


def main(argv: list[str] | None = None, prog: str | None = None) -> int:
    from uav_pursuit_env.evaluation.cli_args import report_errors

    return report_errors(lambda: _main(argv, prog))


def _main(argv, prog) -> int:
    args = build_parser(prog).parse_args(argv)
    if len(args.label) != len(args.runs):
        raise InputError(f"--label needs one label per run: {len(args.runs)} runs, {len(args.label)} labels")
    groups = pool(args.runs, args.label)
    ref = pool(args.reference, ["ref"] * len(args.reference)) if args.reference else {}
    summary = {key: summarise(eps, ref.get(("ref", key[1]))) for key, eps in groups.items()}
    md = table(summary)
    if args.out is not None:
        from uav_pursuit_env.evaluation.outputs import write_text

        write_text(args.out, md)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
