"""Result tables and the cost-versus-separation plot, shared by ``uav-pursuit evaluate``
(:mod:`baselines.experiments`) and ``uav-pursuit compare`` (:mod:`training.compare`).

A *summary row* is :meth:`uav_pursuit_env.rollout.RolloutResult.summary` plus ``policy``
(its label), ``kind`` (``"tracker"`` or ``"learned"``) and ``alpha`` (the tracker's, else
``None``), and optionally ``cost_vs_ref`` and ``collision_episodes_excl_start``.

Units: tables and plots give the tracking cost (eq. 1, ∫|y − z|² dt, mean over UAVs) in
:data:`COST_UNIT`, km²·s (the raw m²·s divided by 1e6), and say so in every header; CSV and
JSON files keep the raw SI values (m²·s, m, s) under their field names.
"""

from __future__ import annotations

import csv
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

#: The unit of the tracking cost in tables and plots.
COST_UNIT = "km²·s"

#: What the table's columns mean (printed under its title).
TABLE_NOTE = (
    f"Tracking cost: ∫|y − z|² dt per UAV (eq. 1), mean over UAVs, in {COST_UNIT}; min separation: each "
    "episode's closest inter-UAV distance; collisions: UAV pairs closer than collision_distance, summed over "
    "steps; µs / decision: policy compute per UAV per step (batched over the suite). CSV/JSON files hold "
    "the raw SI values (m²·s)."
)

Column = tuple[str, Callable[[Mapping[str, Any]], str]]


def cost_in_unit(cost_m2s: float) -> float:
    """A tracking cost in m²·s, in :data:`COST_UNIT`."""
    return float(cost_m2s) / 1e6


def tracker_label(alpha: float) -> str:
    """The label of the scripted tracker at ``alpha`` in every table, plot and file name."""
    return f"tracker a={alpha:g}"


def _fmt(fmt: str, v: Any) -> str:
    return "–" if v is None else fmt.format(v)


def summary_columns(ref_label: str | None = None, excl_start: bool = False) -> list[Column]:
    """The columns of a summary table; ``ref_label`` adds the cost relative to that policy
    (the rows' ``cost_vs_ref``), ``excl_start`` the collision episodes that did not start
    in collision (``collision_episodes_excl_start``)."""
    cols: list[Column] = [
        ("policy", lambda r: str(r["policy"])),
        (
            f"tracking cost mean ± std [{COST_UNIT}]",
            lambda r: f"{cost_in_unit(r['tracking_cost_mean']):.2f} ± {cost_in_unit(r['tracking_cost_std']):.2f}",
        ),
    ]
    if ref_label is not None:
        cols.append((f"cost / {ref_label}", lambda r: _fmt("{:.3f}", r.get("cost_vs_ref"))))
    cols += [
        ("RMS distance [m]", lambda r: f"{r['rms_distance_mean']:.1f}"),
        ("min separation mean ± std [m]", lambda r: f"{r['min_separation_mean']:.1f} ± {r['min_separation_std']:.1f}"),
        ("min separation worst [m]", lambda r: f"{r['min_separation_worst']:.1f}"),
        ("collisions [pair-steps]", lambda r: str(r["collisions"])),
        ("episodes with a collision", lambda r: str(r["episodes_with_collision"])),
    ]
    if excl_start:
        cols.append(("… not starting in one", lambda r: _fmt("{}", r.get("collision_episodes_excl_start"))))
    cols += [
        ("episodes", lambda r: str(r["episodes"])),
        ("µs / decision", lambda r: f"{r['decision_time_us']:.2f}"),
    ]
    return cols


def markdown_table(rows: Sequence[Mapping[str, Any]], columns: Sequence[Column] | None = None) -> str:
    """A Markdown table of summary rows (default columns: :func:`summary_columns`)."""
    columns = summary_columns() if columns is None else columns
    head = "| " + " | ".join(h for h, _ in columns) + " |"
    sep = "|" + "|".join("---" if i == 0 else "---:" for i in range(len(columns))) + "|"
    body = ["| " + " | ".join(cell(r) for _, cell in columns) + " |" for r in rows]
    return "\n".join([head, sep, *body])


def write_csv(path: Path, rows: Sequence[Mapping[str, Any]], fieldnames: Sequence[str] | None = None) -> Path:
    """``rows`` as CSV; the columns are ``fieldnames`` (other keys left out) or the first row's."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(fieldnames or rows[0]), extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    return path


def plot_cost_vs_separation(rows: Sequence[Mapping[str, Any]], path: Path, title: str = "") -> Path:
    """Mean tracking cost against mean minimum separation: the tracker's alpha sweep as a
    curve, learned policies as points (the per-episode values are in the CSV files)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4.8))
    tr = sorted((r for r in rows if r["kind"] == "tracker"), key=lambda r: r["alpha"])
    if tr:
        xs = [r["min_separation_mean"] for r in tr]
        ys = [cost_in_unit(r["tracking_cost_mean"]) for r in tr]
        ax.plot(xs, ys, "-o", color="tab:blue", label="scripted tracker (alpha sweep)")
        for r, x, y in zip(tr, xs, ys):
            ax.annotate(f"a={r['alpha']:g}", (x, y), textcoords="offset points", xytext=(4, 4), fontsize=8)
    markers = "s^Dv<>P*X"
    colours = ["tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink"]
    for k, r in enumerate(r for r in rows if r["kind"] != "tracker"):
        ax.plot(
            r["min_separation_mean"],
            cost_in_unit(r["tracking_cost_mean"]),
            markers[k % len(markers)],
            color=colours[k % len(colours)],
            ms=9,
            label=f"{r['policy']}" + (f" ({r['collisions']} coll.)" if r["collisions"] else ""),
        )
    ax.set_xlabel("mean minimum separation [m]  → safer")
    ax.set_ylabel(f"mean tracking cost [{COST_UNIT}]  ↓ better")
    if title:
        ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
