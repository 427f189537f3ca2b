"""Multi-objective tuning of the scripted tracker (``uav-pursuit tune-tracker``).

An Optuna study with the NSGA-II sampler searches the tracker's parameters (``alpha``,
``r_th``, ``head_on_cone_deg`` and the readings of the avoidance: ``centre``, ``escape``,
``activation``, ``budget``; :mod:`baselines.avoidance`) and, optionally, a safety shield
around it (:class:`baselines.shield.SafetyShield`: ``shield`` = ``none`` or a filter, and
``shield_margin``, sampled only when a shield is on). Three objectives, each measured on a
seeded **training** suite with the project's batched rollout
(:func:`uav_pursuit_env.evaluation.rollout.rollout`):

* the mean tracking cost (eq. 1, m²·s; minimised);
* the mean of the episodes' minimum inter-UAV separation (m; maximised);
* the number of episodes with a collision (minimised).

The trials of the Pareto front (non-dominated on those three) and the paper's default
(:data:`DEFAULT_PARAMS`: ``alpha = 0.02``, ``r_th = 1000`` m, the default reading, no
shield) are then run on a **held-out** suite (other seeds) and summarised with the tables'
statistics (:func:`uav_pursuit_env.evaluation.results.add_statistics`: 95 % BCa intervals of the
mean cost and mean minimum separation, the paired cost ratio and separation difference
against the default on the same seeds, and the collision episodes split by the suite's
avoidability certificates).

Determinism and parallelism
    Trials are asked and told in **generations** of ``population`` trials (the NSGA-II
    population): the whole generation is sampled in the main process (in trial order),
    its episodes are evaluated in parallel (``n_jobs`` local processes, or Ray tasks with
    ``backend="ray"``), and the results are told in trial order. The sampler therefore
    sees the same history whatever the number of workers or the backend, so the same
    ``seed`` gives the same trials (and, the episodes being deterministic, the same
    table) locally with any ``n_jobs`` and on Ray. Ray Tune's ``OptunaSearch`` was not
    used: with concurrent trials its suggestions depend on which trial finishes first.
    The default is enqueued as trial 0 when it lies inside the searched ranges, so the
    front is never worse than the default on the training suite.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from uav_pursuit_env.evaluation.splits import refuse_test_suite
from uav_pursuit_env.sim.config import MAX_LENGTH, UAVPursuitConfig
from uav_pursuit_env.sim.errors import ConfigError, InputError

from .avoidance import (
    ACTIVATIONS,
    BUDGETS,
    CENTRES,
    DEFAULT_ACTIVATION,
    DEFAULT_BUDGET,
    DEFAULT_CENTRE,
    DEFAULT_ESCAPE,
    ESCAPES,
)

#: Shield choices of the search (``"paper"``, the tracker's own avoidance, is left out).
SHIELDS = ("none", "reciprocal", "gatekeeper", "cbf", "orca")
#: The objectives: (name, direction), in the order Optuna stores them.
OBJECTIVES = (("tracking_cost", "minimize"), ("min_separation", "maximize"), ("collision_episodes", "minimize"))
BACKENDS = ("local", "ray")
DEFAULT_POPULATION = 10


@dataclass(frozen=True)
class Param:
    """One searchable parameter: a float in ``[lo, hi]`` (``domain`` bounds what a range may
    be) or a categorical over ``choices``."""

    name: str
    kind: str  # "float" or "categorical"
    default: Any
    lo: float = 0.0
    hi: float = 0.0
    domain: tuple[float, float, bool] = (0.0, math.inf, False)  # (min, max, max exclusive)
    choices: tuple[str, ...] = ()
    help: str = ""


PARAMS: dict[str, Param] = {p.name: p for p in (
    Param("alpha", "float", 0.02, 0.0, 0.2, (0.0, 1e9, False), help="J_th = (1 + alpha) J_worst(u*)"),
    Param("r_th", "float", 1000.0, 200.0, 3000.0, (0.0, MAX_LENGTH, False), help="activation radius, m"),
    Param("head_on_cone_deg", "float", 0.0, 0.0, 60.0, (0.0, 90.0, True), help="turn-right cone, degrees"),
    Param("centre", "categorical", DEFAULT_CENTRE, choices=CENTRES, help="centre of eq. 19's control set"),
    Param("escape", "categorical", DEFAULT_ESCAPE, choices=ESCAPES, help="escape vector r of eq. 19"),
    Param("activation", "categorical", DEFAULT_ACTIVATION, choices=ACTIVATIONS, help="d <= r_th or d < r_th"),
    Param("budget", "categorical", DEFAULT_BUDGET, choices=BUDGETS, help="Problem 1's cost"),
    Param("shield", "categorical", "none", choices=SHIELDS, help="safety shield around the tracker"),
    Param("shield_margin", "float", None, 0.0, 100.0, (0.0, 1e6, False),
          help="the shield's margin, m (sampled only with a shield; default: the filter's)"),
)}
#: The paper's tracker: alpha = 0.02, r_th = 1000 m, the default reading, no shield.
DEFAULT_PARAMS: dict[str, Any] = {name: p.default for name, p in PARAMS.items() if name != "shield_margin"}
TRACKER_KEYS = ("alpha", "r_th", "head_on_cone_deg", "centre", "escape", "activation", "budget")


@dataclass
class SearchSpace:
    """The searched parameters: float ranges and categorical choices; the others stay at
    their defaults (:data:`DEFAULT_PARAMS`)."""

    floats: dict[str, tuple[float, float]]
    categoricals: dict[str, tuple[str, ...]]

    @property
    def names(self) -> list[str]:
        return [n for n in PARAMS if n in self.floats or n in self.categoricals]

    def to_dict(self) -> dict[str, Any]:
        return {n: (list(self.floats[n]) if n in self.floats else list(self.categoricals[n])) for n in self.names}

    def contains(self, params: Mapping[str, Any]) -> bool:
        """Whether every searched value of ``params`` lies in its range / choices."""
        for n, (lo, hi) in self.floats.items():
            if n in params and not lo <= params[n] <= hi:
                return False
        return all(params.get(n, PARAMS[n].default) in c for n, c in self.categoricals.items())


def search_space(names: Sequence[str] | None = None, ranges: Mapping[str, tuple[float, float]] | None = None,
                 choices: Mapping[str, Sequence[str]] | None = None) -> SearchSpace:
    """The search space of ``names`` (default: every parameter of :data:`PARAMS`) with
    ``ranges`` (float ``name -> (lo, hi)``) and ``choices`` (categorical ``name -> values``)
    replacing the defaults. Unknown names, a range of a categorical (or choices of a float),
    ``lo >= hi``, a range outside the parameter's domain, unknown or repeated choices, or a
    range/choice for a parameter not searched raise :class:`ConfigError`."""
    names = list(PARAMS) if names is None else list(names)
    ranges, choices = dict(ranges or {}), dict(choices or {})
    if not names:
        raise ConfigError("no parameter to search")
    for what, given in (("parameter", names), ("range", list(ranges)), ("choices", list(choices))):
        unknown = [n for n in given if n not in PARAMS]
        if unknown:
            raise ConfigError(f"unknown {what} name(s) {unknown}; known: {', '.join(PARAMS)}")
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ConfigError(f"parameter(s) {dup} named more than once")
    for n in [*ranges, *choices]:
        if n not in names:
            raise ConfigError(f"{n} has a range/choices but is not searched (add it to the parameters)")
    if "shield_margin" in names and "shield" not in names:
        raise ConfigError("shield_margin is searched only with shield (it is sampled when a shield is on)")
    floats, cats = {}, {}
    for n in names:
        p = PARAMS[n]
        if p.kind == "float":
            if n in choices:
                raise ConfigError(f"{n} is a number: give it a range, not choices")
            lo, hi = ranges.get(n, (p.lo, p.hi))
            if not all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in (lo, hi)):
                raise ConfigError(f"the range of {n} must be two finite numbers, got {lo!r}:{hi!r}")
            if not lo < hi:
                raise ConfigError(f"the range of {n} must have lo < hi, got {lo}:{hi}")
            dmin, dmax, open_ = p.domain
            if lo < dmin or (hi >= dmax if open_ else hi > dmax):
                raise ConfigError(f"the range of {n} must lie in [{dmin}, {dmax}{')' if open_ else ']'}, got {lo}:{hi}")
            floats[n] = (float(lo), float(hi))
        else:
            if n in ranges:
                raise ConfigError(f"{n} is categorical: give it choices, not a range")
            c = tuple(choices.get(n, p.choices))
            bad = [v for v in c if v not in p.choices]
            if bad or not c:
                raise ConfigError(f"choices of {n} must be among {list(p.choices)}, got {list(c)}")
            if len(set(c)) != len(c):
                raise ConfigError(f"choices of {n} repeat a value: {list(c)}")
            cats[n] = c
    return SearchSpace(floats, cats)


def suggest(trial, space: SearchSpace) -> dict[str, Any]:
    """Sample a trial's parameters (define-by-run; ``shield_margin`` only with a shield)."""
    out = {}
    for n in space.names:
        if n == "shield_margin":
            continue
        if n in space.floats:
            out[n] = trial.suggest_float(n, *space.floats[n])
        else:
            out[n] = trial.suggest_categorical(n, list(space.categoricals[n]))
    if "shield_margin" in space.floats and out.get("shield", "none") != "none":
        out["shield_margin"] = trial.suggest_float("shield_margin", *space.floats["shield_margin"])
    return out


def resolved(params: Mapping[str, Any]) -> dict[str, Any]:
    """``params`` completed with the defaults (a shield's margin: the filter's default)."""
    from .shield import SafetyShield

    out = {**DEFAULT_PARAMS, **params}
    if out["shield"] == "none":
        out["shield_margin"] = None
    elif out.get("shield_margin") is None:
        out["shield_margin"] = float(SafetyShield.defaults(out["shield"])["margin"])
    return out


def policy(cfg: UAVPursuitConfig, params: Mapping[str, Any]):
    """The batched policy of a parameter set: the tracker, shielded if ``shield`` is on."""
    from .shield import SafetyShield
    from .tracker import CollisionAvoidanceTracker

    p = resolved(params)
    tracker = CollisionAvoidanceTracker(cfg, **{k: p[k] for k in TRACKER_KEYS})
    if p["shield"] == "none":
        return tracker.act_batch
    return SafetyShield(tracker, cfg, filter=p["shield"], margin=p["shield_margin"]).act_batch


def evaluate_params(cfg_dict: dict, params: dict, seeds: list[int]) -> dict[str, Any]:
    """Run one parameter set over ``seeds``; per-episode arrays (a picklable job)."""
    from uav_pursuit_env.evaluation.rollout import rollout

    cfg = UAVPursuitConfig.from_dict(cfg_dict)
    t0 = time.perf_counter()
    res = rollout(cfg, policy(cfg, params), seeds)
    return {"tracking_cost": res.tracking_cost, "min_separation": res.min_separation,
            "collisions": res.collisions, "rms_distance": res.rms_distance,
            "decision_time_us": 1e6 * float(res.decision_time), "wall_s": time.perf_counter() - t0}


def objectives(ep: Mapping[str, np.ndarray]) -> tuple[float, float, float]:
    """The three objective values of an evaluation (:data:`OBJECTIVES`)."""
    return (float(np.mean(ep["tracking_cost"])), float(np.mean(ep["min_separation"])),
            float(np.sum(np.asarray(ep["collisions"]) > 0)))


# ------------------------------------------------------------------------------ executors
class _Runner:
    """Map jobs ``(cfg_dict, params, seeds)`` to evaluations, in order."""

    def __init__(self, backend: str, n_jobs: int, address: str | None = None):
        self.backend, self.n_jobs = backend, n_jobs
        self._pool = None
        self._ray_started = False
        if backend == "ray":
            import ray

            if not ray.is_initialized():
                address = address or os.environ.get("RAY_ADDRESS", "").strip() or None  # what ray.init would use
                if address:  # the cluster's workers must have uav-pursuit installed
                    ray.init(address=address, log_to_driver=False)
                else:  # a local Ray: its workers import this checkout
                    root = str(Path(__file__).resolve().parents[1])
                    path = os.pathsep.join(filter(None, [root, os.environ.get("PYTHONPATH")]))
                    ray.init(num_cpus=n_jobs, runtime_env={"env_vars": {"PYTHONPATH": path}}, include_dashboard=False,
                             log_to_driver=False)
                self._ray_started = True
            self._remote = ray.remote(num_cpus=1)(evaluate_params)
        elif n_jobs > 1:
            from uav_pursuit_env.evaluation.backend import worker_pool

            self._pool_cm = worker_pool(n_jobs)  # terminated at once on Ctrl-C / SIGTERM (close)
            self._pool = self._pool_cm.__enter__()

    def map(self, jobs: list[tuple]) -> list[dict]:
        if self.backend == "ray":
            import ray

            return ray.get([self._remote.remote(*j) for j in jobs])
        if self._pool is not None:
            return self._pool.starmap(evaluate_params, jobs)
        return [evaluate_params(*j) for j in jobs]

    def close(self) -> None:
        """Release the workers: waited for after a normal end, terminated at once when called
        while an exception (Ctrl-C, SIGTERM) is propagating."""
        if self._pool is not None:
            exc = sys.exc_info()[1]
            pool, cm = self._pool, self._pool_cm
            self._pool = None
            if exc is not None:
                with contextlib.suppress(BaseException):
                    cm.__exit__(type(exc), exc, exc.__traceback__)
                pool.terminate()
                pool.join()
            else:
                cm.__exit__(None, None, None)
        if self._ray_started:
            import ray

            ray.shutdown()


# ------------------------------------------------------------------------------ the study
def dominates(a: Sequence[float], b: Sequence[float]) -> bool:
    """Whether objective vector ``a`` Pareto-dominates ``b`` (:data:`OBJECTIVES`' directions)."""
    sa = [x if d == "minimize" else -x for x, (_, d) in zip(a, OBJECTIVES)]
    sb = [x if d == "minimize" else -x for x, (_, d) in zip(b, OBJECTIVES)]
    return all(x <= y for x, y in zip(sa, sb)) and any(x < y for x, y in zip(sa, sb))


def pareto_indices(values: Sequence[Sequence[float]]) -> list[int]:
    """Indices of the non-dominated vectors of ``values``."""
    return [i for i, v in enumerate(values) if not any(dominates(w, v) for j, w in enumerate(values) if j != i)]


def run_study(cfg: UAVPursuitConfig, train_seeds: Sequence[int], space: SearchSpace, n_trials: int, seed: int,
              population: int = DEFAULT_POPULATION, n_jobs: int = 1, backend: str = "local",
              address: str | None = None, enqueue_default: bool = True,
              log: Callable[[str], None] | None = None) -> tuple[list[dict[str, Any]], Any, _Runner]:
    """The NSGA-II study, generation by generation (module docstring). Returns the trial
    rows (trial number, parameters, objectives, raw figures), the study and the runner
    (to evaluate the front; the caller closes it)."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    sampler = optuna.samplers.NSGAIISampler(seed=seed, population_size=population)
    study = optuna.create_study(directions=[d for _, d in OBJECTIVES], sampler=sampler,
                                study_name=f"tune-tracker-seed{seed}")
    if enqueue_default:
        start = {n: v for n, v in DEFAULT_PARAMS.items() if n in space.names}
        if space.contains(start):
            study.enqueue_trial(start)
    runner = None
    rows: list[dict[str, Any]] = []
    cfg_dict = cfg.to_dict()
    seeds = list(train_seeds)
    t0 = time.perf_counter()
    try:
        runner = _Runner(backend, n_jobs, address)  # inside: an interrupt from here on closes its workers
        while len(rows) < n_trials:
            k = min(population, n_trials - len(rows))
            trials = [study.ask() for _ in range(k)]
            params = [suggest(t, space) for t in trials]
            evals = runner.map([(cfg_dict, p, seeds) for p in params])
            for t, p, ev in zip(trials, params, evals):
                vals = objectives(ev)
                study.tell(t, list(vals))
                rows.append({"trial": t.number, **resolved(p), **dict(zip([n for n, _ in OBJECTIVES], vals)),
                             "collisions": int(np.sum(ev["collisions"])),
                             "rms_distance": float(np.mean(ev["rms_distance"])),
                             "decision_time_us": ev["decision_time_us"], "wall_s": round(ev["wall_s"], 3)})
            if log is not None:
                log(f"tune-tracker: {len(rows)}/{n_trials} trials in {time.perf_counter() - t0:.1f} s")
    except BaseException:
        if runner is not None:
            runner.close()
        raise
    front = set(pareto_indices([[r[n] for n, _ in OBJECTIVES] for r in rows]))
    for i, r in enumerate(rows):
        r["pareto"] = i in front
    return rows, study, runner


def _label(row: Mapping[str, Any]) -> str:
    return f"trial {row['trial']}"


DEFAULT_LABEL = "default (paper)"


def heldout_rows(cfg: UAVPursuitConfig, seeds: Sequence[int], candidates: Sequence[Mapping[str, Any]],
                 runner: _Runner, classes: Sequence[str] | None = None) -> list[dict[str, Any]]:
    """The ``candidates`` (parameter rows with a ``policy`` label; one labelled
    :data:`DEFAULT_LABEL`) on the held-out ``seeds``: summary rows with the tables'
    statistics, paired against the default."""
    from uav_pursuit_env.evaluation.results import add_statistics

    evals = runner.map([(cfg.to_dict(), {n: c[n] for n in PARAMS if n in c}, list(seeds)) for c in candidates])

    class _Res:
        def __init__(self, ev):
            self.tracking_cost, self.min_separation, self.collisions = (
                np.asarray(ev["tracking_cost"]), np.asarray(ev["min_separation"]), np.asarray(ev["collisions"]))

    rows, results = [], []
    for c, ev in zip(candidates, evals):
        hit = np.asarray(ev["collisions"]) > 0
        rows.append({"policy": c["policy"], "episodes": len(seeds),
                     "min_separation_worst": float(np.min(ev["min_separation"])),
                     "collisions": int(np.sum(ev["collisions"])), "episodes_with_collision": int(np.sum(hit)),
                     "rms_distance_mean": float(np.mean(ev["rms_distance"])),
                     "decision_time_us": ev["decision_time_us"]})
        results.append(_Res(ev))
    add_statistics(rows, results, DEFAULT_LABEL, classes)
    return rows


def recommend(front: Sequence[Mapping[str, Any]]) -> Mapping[str, Any] | None:
    """The recommended front row: among those that meet the bar against the default on the
    held-out suite (``heldout_meets_bar``: paired cost-ratio upper bound < 1, separation-
    difference lower bound > 0, no collision in a certified-avoidable episode), the one
    with the fewest held-out collision episodes, then the lowest held-out cost. ``None``
    if no row meets it (the default stays the recommendation)."""
    ok = [r for r in front if r.get("heldout_meets_bar")]
    if not ok:
        return None
    return min(ok, key=lambda r: (r["heldout_episodes_with_collision"], r["heldout_tracking_cost_mean"]))


# ------------------------------------------------------------------------------ outputs
PARAM_FIELDS = tuple(PARAMS)
TRIAL_FIELDS = ("trial", *PARAM_FIELDS, *(n for n, _ in OBJECTIVES), "collisions", "rms_distance",
                "decision_time_us", "wall_s", "pareto")
HELDOUT_KEYS = ("tracking_cost_mean", "tracking_cost_mean_lo", "tracking_cost_mean_hi", "min_separation_mean",
                "min_separation_mean_lo", "min_separation_mean_hi", "min_separation_worst", "episodes_with_collision",
                "collisions", "collision_episodes_avoidable", "collision_episodes_not_certified", "cost_vs_ref",
                "cost_vs_ref_lo", "cost_vs_ref_hi", "separation_vs_ref", "separation_vs_ref_lo",
                "separation_vs_ref_hi", "meets_bar", "decision_time_us")
FRONT_FIELDS = ("trial", "kind", *PARAM_FIELDS, "train_tracking_cost", "train_min_separation",
                "train_collision_episodes", *(f"heldout_{k}" for k in HELDOUT_KEYS), "recommended")


def front_table(rows: Sequence[Mapping[str, Any]], default_train: Mapping[str, Any], held: Sequence[Mapping[str, Any]]
                ) -> list[dict[str, Any]]:
    """The Pareto-front rows (then the default's) with training and held-out figures."""
    front = [r for r in rows if r["pareto"]]
    out = []
    for r, h in zip([*front, default_train], held):
        out.append({
            "trial": r["trial"], "kind": "front" if r is not default_train else "default",
            **{n: r.get(n) for n in PARAM_FIELDS},
            "train_tracking_cost": r["tracking_cost"], "train_min_separation": r["min_separation"],
            "train_collision_episodes": r["collision_episodes"],
            **{f"heldout_{k}": h.get(k) for k in HELDOUT_KEYS},
        })
    best = recommend([o for o in out if o["kind"] == "front"])
    for o in out:
        o["recommended"] = o is best
    return out


def plot_front(rows: Sequence[Mapping[str, Any]], front: Sequence[Mapping[str, Any]], path: Path, title: str,
               train_name: str, heldout_name: str) -> Path:
    """Cost against mean minimum separation: the training suite (every trial, the front
    coloured by collision episodes) and the held-out suite (the front with 95 % BCa
    intervals); the paper's default is the black star in both."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from uav_pursuit_env.evaluation.results import COST_UNIT, cost_in_unit

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(12.5, 5.0))
    fr = [r for r in rows if r["pareto"]]
    other = [r for r in rows if not r["pareto"]]
    a1.scatter([cost_in_unit(r["tracking_cost"]) for r in other], [r["min_separation"] for r in other],
               s=14, c="0.75", label=f"dominated trials ({len(other)})")
    ncol = max([r["collision_episodes"] for r in rows] + [1])
    sc = a1.scatter([cost_in_unit(r["tracking_cost"]) for r in fr], [r["min_separation"] for r in fr],
                    c=[r["collision_episodes"] for r in fr], cmap="viridis_r", vmin=0, vmax=ncol, s=40,
                    edgecolors="k", linewidths=0.5, label=f"Pareto front ({len(fr)})", zorder=3)
    fig.colorbar(sc, ax=a1, label="episodes with a collision (training)")
    d = next(f for f in front if f["kind"] == "default")
    a1.scatter([cost_in_unit(d["train_tracking_cost"])], [d["train_min_separation"]], marker="*", s=260, c="k",
               label=f"default (α = 0.02, r_th = 1000 m): {d['train_collision_episodes']:.0f} collision episodes",
               zorder=4)
    a1.set_title(f"training suite {train_name}")
    fh = [f for f in front if f["kind"] == "front"]
    hmax = max([f["heldout_episodes_with_collision"] for f in front] + [1])
    for f in [*fh, d]:
        x, y = cost_in_unit(f["heldout_tracking_cost_mean"]), f["heldout_min_separation_mean"]
        xerr = [[x - cost_in_unit(f["heldout_tracking_cost_mean_lo"])],
                [cost_in_unit(f["heldout_tracking_cost_mean_hi"]) - x]]
        yerr = [[y - f["heldout_min_separation_mean_lo"]], [f["heldout_min_separation_mean_hi"] - y]]
        a2.errorbar([x], [y], xerr=xerr, yerr=yerr, fmt="none", ecolor="0.6", lw=0.8, zorder=1)
    sc2 = a2.scatter([cost_in_unit(f["heldout_tracking_cost_mean"]) for f in fh],
                     [f["heldout_min_separation_mean"] for f in fh],
                     c=[f["heldout_episodes_with_collision"] for f in fh], cmap="viridis_r", vmin=0, vmax=hmax,
                     s=40, edgecolors="k", linewidths=0.5, label="training front", zorder=3)
    fig.colorbar(sc2, ax=a2, label="episodes with a collision (held-out)")
    a2.scatter([cost_in_unit(d["heldout_tracking_cost_mean"])], [d["heldout_min_separation_mean"]], marker="*",
               s=260, c="k", label=f"default: {d['heldout_episodes_with_collision']} collision episodes", zorder=4)
    for f in fh:
        if f["recommended"]:
            a2.scatter([cost_in_unit(f["heldout_tracking_cost_mean"])], [f["heldout_min_separation_mean"]], s=220,
                       facecolors="none", edgecolors="tab:red", linewidths=1.8, label="recommended", zorder=5)
    a2.set_title(f"held-out suite {heldout_name} (95 % BCa intervals)")
    for ax in (a1, a2):
        ax.set_xlabel(f"tracking cost, mean over episodes [{COST_UNIT}]")
        ax.set_ylabel("minimum inter-UAV separation, mean [m]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    fig.suptitle(title)
    fig.tight_layout()
    from uav_pursuit_env.evaluation.outputs import save_figure

    try:
        save_figure(fig, path, dpi=120)
    finally:
        plt.close(fig)
    return path


def front_markdown(front: Sequence[Mapping[str, Any]], train_name: str, heldout_name: str, n_train: int,
                   n_held: int) -> str:
    """The front and the default as a Markdown table (costs in km²·s, intervals 95 % BCa)."""
    from uav_pursuit_env.evaluation.results import COST_UNIT, format_interval

    head = ("| trial | alpha | r_th [m] | cone [°] | centre | escape | act. | budget | shield (margin m) | "
            f"train cost [{COST_UNIT}] | train min sep [m] | train coll. ep. | held-out cost [{COST_UNIT}] | "
            "held-out min sep [m] | held-out coll. ep. (avoidable) | cost / default | sep. − default [m] |")
    lines = [f"# tune-tracker: Pareto front ({train_name}, {n_train} episodes; held-out {heldout_name}, "
             f"{n_held} episodes)", "", head, "|" + "---|" * (head.count("|") - 1)]
    for f in front:
        sh = "none" if f["shield"] == "none" else f"{f['shield']} ({f['shield_margin']:.0f})"
        tag = "default" if f["kind"] == "default" else f"{f['trial']}" + (" **rec.**" if f["recommended"] else "")
        av = f.get("heldout_collision_episodes_avoidable")
        lines.append(
            f"| {tag} | {f['alpha']:.4f} | {f['r_th']:.0f} | {f['head_on_cone_deg']:.1f} | {f['centre']} | "
            f"{f['escape']} | {f['activation']} | {f['budget']} | {sh} | {f['train_tracking_cost'] / 1e6:.1f} | "
            f"{f['train_min_separation']:.1f} | {f['train_collision_episodes']:.0f} | "
            + format_interval(f["heldout_tracking_cost_mean"], f["heldout_tracking_cost_mean_lo"],
                              f["heldout_tracking_cost_mean_hi"], "{:.1f}", 1e6) + " | "
            + format_interval(f["heldout_min_separation_mean"], f["heldout_min_separation_mean_lo"],
                              f["heldout_min_separation_mean_hi"], "{:.1f}") + " | "
            f"{f['heldout_episodes_with_collision']}" + ("" if av is None else f" ({av})") + " | "
            + format_interval(f["heldout_cost_vs_ref"], f["heldout_cost_vs_ref_lo"], f["heldout_cost_vs_ref_hi"],
                              "{:.3f}") + " | "
            + format_interval(f["heldout_separation_vs_ref"], f["heldout_separation_vs_ref_lo"],
                              f["heldout_separation_vs_ref_hi"], "{:+.1f}") + " |")
    rec = next((f for f in front if f["recommended"]), None)
    lines += ["", "Intervals: 95 % BCa bootstrap of the mean over held-out episodes; cost / default and "
              "sep. − default are paired over the same seeds. Coll. ep.: episodes with a collision "
              "(in brackets: of them, certified avoidable). "
              + (f"Recommended: trial {rec['trial']} (meets the bar against the default on the held-out suite "
                 "and has the fewest held-out collision episodes among those that do)."
                 if rec else "No front trial meets the bar against the default on the held-out suite "
                 "(cost-ratio upper bound < 1, separation-difference lower bound > 0, no certified-avoidable "
                 "collision): no recommendation.")]
    return "\n".join(lines) + "\n"


def tune(cfg: UAVPursuitConfig, train: Mapping[str, Any], heldout: Mapping[str, Any], space: SearchSpace,
         n_trials: int, seed: int, out: Path, population: int = DEFAULT_POPULATION, n_jobs: int = 1,
         backend: str = "local", address: str | None = None, certify: bool = True, enqueue_default: bool = True,
         log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """The whole run: the study on ``train`` (``{"name", "seeds"}``), the front and the
    default on ``heldout`` (``{"name", "seeds"}`` and optionally ``"certificates"``, a
    bundled certificate file), and the files in ``out`` (``trials.csv``, ``pareto.csv``,
    ``pareto.md``, ``pareto.png``; ``config.json`` is the caller's). Returns
    ``{"trials", "front", "recommended"}``."""
    from uav_pursuit_env.evaluation.outputs import write_csv, write_text
    from uav_pursuit_env.evaluation.results import certificate_class

    if n_trials < 1:
        raise ConfigError(f"n_trials must be >= 1, got {n_trials}")
    if population < 2:
        raise ConfigError(f"population must be >= 2 (NSGA-II), got {population}")
    overlap = sorted(set(train["seeds"]) & set(heldout["seeds"]))
    if overlap:
        raise InputError(f"the training and held-out suites share {len(overlap)} seed(s), e.g. {overlap[0]}")
    refuse_test_suite(train, "tune-tracker (its training suite)")
    refuse_test_suite(heldout, "tune-tracker (its held-out suite: the Pareto front is chosen on it)")
    rows, _, runner = run_study(cfg, train["seeds"], space, n_trials, seed, population, n_jobs, backend, address,
                                enqueue_default, log)
    write_csv(out / "trials.csv", rows, TRIAL_FIELDS)  # before the held-out runs (kept if they are interrupted)
    try:
        default = resolved(DEFAULT_PARAMS)
        same = [r for r in rows if all(r[n] == default[n] for n in PARAM_FIELDS)]
        if same:
            default_train = dict(same[0])
        else:
            ev = runner.map([(cfg.to_dict(), dict(DEFAULT_PARAMS), list(train["seeds"]))])[0]
            vals = objectives(ev)
            default_train = {"trial": "default", **default, **dict(zip([n for n, _ in OBJECTIVES], vals))}
        classes, cert_note = None, "no certificates"
        if certify:
            from uav_pursuit_env.evaluation.certificates import certificates_for_episodes

            stored = heldout.get("certificates")
            certs, cert_note = certificates_for_episodes(
                cfg, list(heldout["seeds"]), stored=stored if stored and Path(stored).exists() else None,
                cache=out / "certificates.json", suite=heldout["name"])
            classes = [certificate_class(c) for c in certs]
        candidates = [{"policy": _label(r), **r} for r in rows if r["pareto"]]
        candidates.append({"policy": DEFAULT_LABEL, **default})
        t0 = time.perf_counter()
        held = heldout_rows(cfg, heldout["seeds"], candidates, runner, classes)
        if log is not None:
            log(f"tune-tracker: {len(candidates)} policies on the held-out suite in {time.perf_counter() - t0:.1f} s")
    finally:
        runner.close()
    front = front_table(rows, default_train, held)
    write_csv(out / "pareto.csv", front, FRONT_FIELDS)
    n_tr, n_ho = len(train["seeds"]), len(heldout["seeds"])
    md = front_markdown(front, train["name"], heldout["name"], n_tr, n_ho)
    write_text(out / "pareto.md", md + f"\nCertificates (held-out): {cert_note}.\n")
    plot_front(rows, front, out / "pareto.png",
               f"tune-tracker: {len(rows)} NSGA-II trials (seed {seed}); {n_tr} training, {n_ho} held-out episodes",
               train["name"], heldout["name"])
    return {"trials": rows, "front": front, "recommended": next((f for f in front if f["recommended"]), None)}
