"""``uav-pursuit safety-eval``: a policy over thousands of fresh certified-avoidable episodes.

    uav-pursuit safety-eval --policy tracker --alpha 0.02 --episodes 5000 --n-uavs 5 --role test
    uav-pursuit safety-eval --policy ustar --shield --n-uavs 2,5,10 --scenarios random,ring,swarm \\
        --evaders worst_case,random_heading --k-neighbors default,min --episodes 2000

**Policies** (``--policy``): ``ustar`` (the tracker at alpha 0: ``u*``), ``tracker`` (the
tracker at ``--alpha``), ``random`` (uniform actions, each episode from its own generator
seeded by its seed) or a shipped model name or run folder (``training.policy.load_policy``;
a model trained with a shield deploys it). ``--shield`` wraps the policy in
:class:`baselines.SafetyShield` (``--filter``, repeated ``--shield-option NAME=VALUE``; a
shielded model is then wrapped around its raw network, so one shield acts).

**Configurations**: every combination of ``--n-uavs``, ``--scenarios``, ``--evaders`` and
``--k-neighbors`` (``default``: the env config's ``k_neighbors``; ``min``: the smallest value
for which the policy can be built, e.g. a learned model's trained one; or integers), on the
env config of ``--config``/``--set``. Configurations whose effective ``k`` coincide are run
once; a model that cannot read a configuration's observations is skipped with a note.

**Episodes**: ``--episodes`` seeds from ``--seed`` (default: the role's safety-eval block,
:data:`uav_pursuit_env.evaluation.splits.SAFETY_EVAL_START`; ``--role`` says which range,
and every seed must lie in it). Every configuration runs the same seeds. Each episode's
start is certified (:func:`uav_pursuit_env.safety.certify_states`, batched; a
configuration's certificates are shared by every configuration with the same starts), and
the policy runs all episodes of a batch (``--batch``) in one batched core.

**Reported per configuration** (``results.csv``, ``results.json``, ``results.md`` next to
``config.json``): episodes; their certificates (avoidable, starting in collision, proven
unavoidable, undecided); episodes with a collision in certified-avoidable episodes and the
exact one-sided 95 % Clopper–Pearson upper bound on that per-episode rate; all episodes
with a collision; the shield's intervention rate (the share of UAV decisions in which the
shield changed the nominal command: its ``last["changed"]``, else a comparison of nominal
and returned actions); mean tracking cost and minimum separation with 95 % BCa intervals
(:mod:`uav_pursuit_env.evaluation.stats`); the worst separation of the certified-avoidable
episodes; µs per UAV decision.

**Reproducers**: every collision in a certified-avoidable episode is written to
``reproducers/<config>_seed<seed>.json`` (:mod:`uav_pursuit_env.evaluation.reproducers`:
the resolved config, seed, initial state and the full action trace);
``uav_pursuit_env.evaluation.reproducers.replay`` replays one to the same collision.

``--workers N`` runs batches in ``N`` local processes (an episode does not depend on its
batch, so the results are the same); a progress bar shows episodes done unless
``--no-progress`` or stderr is not a terminal.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from uav_pursuit_env.evaluation.cli_args import (
    add_env_args,
    command_line,
    env_config_from_args,
    finite_float,
    int_range,
    out_dir,
    prepare_out,
    seed_int,
)
from uav_pursuit_env.evaluation.splits import RANGES, ROLES, SAFETY_EVAL_START
from uav_pursuit_env.sim.errors import ConfigError, InputError

EXAMPLE = "uav-pursuit safety-eval --policy ustar --shield --n-uavs 2,5,10 --episodes 2000 --role test"
MAX_EPISODES = 1_000_000
EPISODE_FIELDS = ("config", "seed", "certificate", "collided", "first_collision_step", "tracking_cost",
                  "min_separation", "changed", "decisions")
"""``episodes.csv``: one row per episode and configuration (``changed``: the UAV decisions the
shield modified, empty without a shield), so runs over consecutive seed blocks can be pooled."""
RESULT_FIELDS = (
    "config", "role", "policy", "shield", "n_uavs", "scenario", "evader", "k_neighbors", "k",
    "episodes", "certified_avoidable", "starts_in_collision", "proven_unavoidable", "undecided",
    "collisions_certified", "collision_rate_certified", "collision_rate_upper95",
    "episodes_with_collision", "intervention_rate",
    "tracking_cost_mean", "tracking_cost_lo", "tracking_cost_hi",
    "min_separation_mean", "min_separation_lo", "min_separation_hi", "min_separation_worst_certified",
    "decision_time_us", "certify_s", "rollout_s", "seeds", "rolled_out",
)


# ------------------------------------------------------------------------------ arguments
def _int_or_names(text: str, names: tuple[str, ...], what: str) -> list:
    out: list = []
    for item in (t.strip() for t in str(text).split(",")):
        if not item:
            continue
        if item in names:
            out.append(item)
            continue
        try:
            v = int(item)
        except ValueError:
            raise InputError(f"{what}: {item!r} is neither an integer nor one of {', '.join(names)}") from None
        if v < 0:
            raise InputError(f"{what}: {v} is negative")
        out.append(v)
    if not out:
        raise InputError(f"{what} is empty")
    return list(dict.fromkeys(out))


def add_safety_eval_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--policy", default="ustar",
                   help="ustar (the tracker at alpha 0), tracker (at --alpha), random, or a shipped model name or "
                        "run folder")
    p.add_argument("--alpha", type=finite_float(0.0), default=0.02, help="the tracker's alpha (--policy tracker)")
    p.add_argument("--shield", action="store_true", help="wrap the policy in baselines.SafetyShield")
    p.add_argument("--filter", default=None,
                   help="the shield's filter (baselines.shield.FILTERS; default: SafetyShield's, reciprocal)")
    p.add_argument("--shield-option", action="append", default=[], metavar="NAME=VALUE",
                   help="a shield option (repeatable; JSON values), e.g. --shield-option margin=50")
    p.add_argument("--n-uavs", default="2,3,5,8,10", help="team sizes, comma-separated")
    p.add_argument("--scenarios", default="random,ring,swarm", help="start scenarios, comma-separated")
    p.add_argument("--evaders", default="worst_case,random_heading", help="evader modes, comma-separated")
    p.add_argument("--k-neighbors", default="default,min",
                   help="k_neighbors values: 'default' (the env config's), 'min' (the smallest the policy "
                        "supports) or integers, comma-separated")
    p.add_argument("--episodes", type=int_range(1, MAX_EPISODES), default=2000, help="episodes per configuration")
    p.add_argument("--role", choices=list(ROLES), default="test", help="the seed range the episodes come from")
    p.add_argument("--seed", type=seed_int, default=None,
                   help="first seed (default: the role's safety-eval block, 1500000 for validation, 2500000 for "
                        "test)")
    p.add_argument("--batch", type=int_range(1, 100_000), default=1000, help="episodes per batched rollout")
    p.add_argument("--workers", type=int_range(1, 64), default=1, help="local processes")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--max-reproducers", type=int_range(0), default=100,
                   help="reproducers written per configuration (every failing start up to this many)")
    p.add_argument("--certified-only", action="store_true",
                   help="roll out only the certified-avoidable episodes (the ones the collision bound counts); "
                        "cost, separation and interventions are then over those episodes alone")
    p.add_argument("--cert-cache", type=Path, default=None, metavar="DIR",
                   help="keep the certificates in DIR and reuse them in later runs with the same starts")
    add_env_args(p)
    p.add_argument("--out", type=out_dir, default=Path("results/safety_eval"), help="output folder")


def _default_filter() -> str:
    from baselines.shield import DEFAULT_FILTER

    return DEFAULT_FILTER


def _shield_options(items) -> dict[str, Any]:
    from uav_pursuit_env.evaluation.cli_args import parse_value

    out: dict[str, Any] = {}
    for item in items:
        name, sep, val = str(item).partition("=")
        if not sep or not name.strip():
            raise InputError(f"--shield-option must be NAME=VALUE, got {item!r}")
        out[name.strip()] = parse_value(val.strip())
    return out


# ------------------------------------------------------------------------------ policies
class RandomPolicy:
    """Uniform actions in ``[-1, 1]^2``; episode ``e`` of a batch draws from its own
    generator ``default_rng([7, seeds[e]])`` (:meth:`bind`), so its actions depend on its
    seed alone."""

    def __init__(self) -> None:
        self.gens: list[np.random.Generator] = []

    def bind(self, seeds) -> None:
        self.gens = [np.random.default_rng([7, int(s)]) for s in seeds]

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        o = np.asarray(obs)
        if o.ndim == 3 and len(self.gens) == o.shape[0]:
            return np.stack([g.uniform(-1.0, 1.0, (o.shape[1], 2)) for g in self.gens])
        if not self.gens:
            self.gens = [np.random.default_rng(7)]
        return self.gens[0].uniform(-1.0, 1.0, (*o.shape[:-1], 2))

    __call__ = act_batch


class _Recorder:
    """The nominal policy, remembering the last actions it returned (for the intervention
    rate when the shield does not say which rows it changed)."""

    def __init__(self, fn):
        self.fn = fn
        self.last: np.ndarray | None = None

    def __call__(self, obs):
        a = np.asarray(self.fn(obs), dtype=np.float64)
        self.last = a
        return a


class EvalPolicy:
    """A policy of :data:`spec` built for one config: ``act(obs) -> actions`` and, after
    each call, ``changed`` (rows the shield modified, or ``None`` without a shield)."""

    def __init__(self, spec: dict[str, Any], cfg):
        self.spec = spec
        self.cfg = cfg
        self.random = None
        kind = spec["policy"]
        self.shield = None
        self.recorder = None
        self.model = None
        if kind in ("ustar", "tracker"):
            from baselines import CollisionAvoidanceTracker

            try:
                nominal = CollisionAvoidanceTracker(cfg, alpha=0.0 if kind == "ustar" else spec["alpha"]).act_batch
            except ValueError as exc:
                raise ConfigError(f"the tracker rejects this config: {exc}") from None
        elif kind == "random":
            self.random = RandomPolicy()
            nominal = self.random.act_batch
        else:
            from uav_pursuit_env.sim.observation import obs_dim

            from .policy import load_policy

            self.model = model = load_policy(kind)
            if getattr(model, "obs_dim", obs_dim(cfg)) != obs_dim(cfg):
                raise ConfigError(f"{kind} reads {model.obs_dim} observation features; n_uavs={cfg.n_uavs}, "
                                  f"k_neighbors={cfg.k_neighbors} gives {obs_dim(cfg)}")
            own = getattr(model, "shield", None)
            if spec["shield"] and own is not None:
                nominal = model.raw  # one shield: ours, around the raw network
            else:
                nominal = model
                self.shield = own  # the model's own shield, if it has one
        if spec["shield"]:
            from baselines import SafetyShield

            self.recorder = _Recorder(nominal)
            self.shield = SafetyShield(self.recorder, cfg, filter=spec["filter"], **spec["shield_options"])
            self.fn = self.shield.act_batch
        else:
            self.fn = nominal
        self.changed: np.ndarray | None = None

    def bind(self, seeds) -> None:
        if self.random is not None:
            self.random.bind(seeds)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        act = np.asarray(self.fn(obs), dtype=np.float64).reshape(*obs.shape[:-1], 2)
        self.changed = None
        if self.shield is not None:
            last = getattr(self.shield, "last", None)
            ch = last.get("changed") if isinstance(last, dict) else None
            if ch is not None and np.shape(ch) == obs.shape[:-1]:
                self.changed = np.asarray(ch, dtype=bool)
            elif self.recorder is not None and self.recorder.last is not None:
                nom = np.clip(self.recorder.last.reshape(act.shape), -1.0, 1.0)
                self.changed = np.any(np.abs(np.clip(act, -1.0, 1.0) - nom) > 1e-12, axis=-1)
        return act


def _describe_policy(spec: dict[str, Any]) -> str:
    kind = spec["policy"]
    base = {"ustar": "u* (tracker a=0)", "tracker": f"tracker a={spec['alpha']:g}", "random": "random"}.get(kind, kind)
    if spec["shield"]:
        opts = ",".join(f"{k}={v}" for k, v in sorted(spec["shield_options"].items()))
        return f"{base} + SafetyShield({spec['filter']}{', ' + opts if opts else ''})"
    return base


# ------------------------------------------------------------------------------ configurations
def _resolve_configs(args, base) -> list[dict[str, Any]]:
    from uav_pursuit_env.evaluation.cli_args import env_config_from_mapping

    ns = _int_or_names(args.n_uavs, (), "--n-uavs")
    if any(n < 2 for n in ns):
        raise InputError("--n-uavs: safety needs at least 2 UAVs")
    scenarios = [s.strip() for s in str(args.scenarios).split(",") if s.strip()]
    evaders = [s.strip() for s in str(args.evaders).split(",") if s.strip()]
    ks = _int_or_names(args.k_neighbors, ("default", "min"), "--k-neighbors")
    if not scenarios or not evaders:
        raise InputError("--scenarios and --evaders need at least one value each")
    configs, seen = [], set()
    for n in ns:
        for scen in scenarios:
            for ev in evaders:
                data = {**base.to_dict(), "n_uavs": n, "scenario": scen, "evader": ev}
                cfg0 = env_config_from_mapping(data, f"the config n_uavs={n}, scenario={scen}, evader={ev}")
                for kk in ks:
                    configs.append({"n": n, "scenario": scen, "evader": ev, "k_request": kk, "base": cfg0})
    out = []
    for c in configs:
        key = (c["n"], c["scenario"], c["evader"], c["k_request"])
        if key in seen:
            continue
        seen.add(key)
        out.append(c)
    return out


def _build(spec, cfg) -> EvalPolicy:
    return EvalPolicy(spec, cfg)


def _resolve_k(spec, c) -> tuple[Any, str | None]:
    """The config with its ``k_neighbors`` (``None`` and a reason if the policy supports none)."""
    cfg0 = c["base"]
    req = c["k_request"]
    if req == "default":
        cands = [cfg0.k_neighbors]
    elif req == "min":
        cands = list(range(0, cfg0.n_uavs))
    else:
        cands = [int(req)]
    last = None
    for k in cands:
        try:
            cfg = cfg0.replace(k_neighbors=k)
            _build(spec, cfg)
            return cfg, None
        except (ConfigError, InputError, ValueError) as exc:
            last = str(exc)
    return None, last


# ------------------------------------------------------------------------------ running
def _rollout_batch(spec: dict[str, Any], cfg, seeds: list[int], record_actions: bool = True) -> dict[str, Any]:
    """One batch: every episode of ``seeds`` in one core, with its action trace."""
    from uav_pursuit_env.evaluation.rollout import keep_finished_metrics
    from uav_pursuit_env.sim.core import UAVPursuitCore

    pol = _build(spec, cfg)
    pol.bind(seeds)
    core = UAVPursuitCore(cfg, num_envs=len(seeds), seed=seeds)
    E, N = core.E, core.N
    state = {"uav_pos": core.pos.copy(), "uav_vel": core.vel.copy(), "target_pos": core.tpos.copy(),
             "target_vel": core.tvel.copy()}
    obs = core.observe()
    T = cfg.max_cycles
    actions = np.zeros((T, E, N, 2)) if record_actions else None
    first = np.full(E, -1, dtype=np.int64)
    alive = np.ones(E, dtype=bool)
    final = None
    changed = decisions = 0
    changed_e = np.zeros(E, dtype=np.int64)
    decisions_e = np.zeros(E, dtype=np.int64)
    t_pol = 0.0
    steps_done = 0
    for t in range(T):
        t0 = time.perf_counter()
        act = pol(obs)
        t_pol += time.perf_counter() - t0
        if pol.changed is not None:
            changed_e += (pol.changed & alive[:, None]).sum(-1)
            changed += int(pol.changed[alive].sum())
        decisions_e += alive * N
        decisions += int(alive.sum()) * N
        if actions is not None:
            actions[t] = act
        res = core.step(act)
        steps_done = t + 1
        obs = res.obs
        new = (first < 0) & (core.collisions > 0)
        first[new] = t
        done = (res.terminated | res.truncated) & alive
        if done.any():
            final = keep_finished_metrics(final, core.metrics(), done)
            alive &= ~done
        if not alive.any():
            break
    m = final if final is not None else core.metrics()
    return {
        "seeds": seeds, "state": state, "actions": actions[:steps_done] if actions is not None else None,
        "tracking_cost": m["tracking_cost"].mean(-1), "min_separation": m["min_separation"],
        "collisions": m["collisions"], "first_collision": first, "changed": changed, "decisions": decisions,
        "changed_e": changed_e, "decisions_e": decisions_e, "policy_s": t_pol, "has_shield": pol.shield is not None,
    }


def _batch_task(task):
    spec, cfg_dict, seeds = task
    from uav_pursuit_env.sim.config import UAVPursuitConfig

    return _rollout_batch(spec, UAVPursuitConfig(**cfg_dict), seeds)


def _cache_file(folder: Path, cfg, seeds) -> Path:
    """The ``--cert-cache`` file of ``cfg``'s certificates of ``seeds``."""
    from uav_pursuit_env.safety import cache_key

    return Path(folder) / f"{cache_key(cfg)['hash']}_{seeds[0]}_{len(seeds)}.certificates.json"


def check_cert_cache(folder: Path, configs, seeds) -> None:
    """Refuse a bad ``--cert-cache`` before anything is written: the folder must be one that
    can be created or written, and each cache file this run would read or replace must be a
    regular certificates file (not a link, a FIFO, a deep or huge file; see
    :func:`uav_pursuit_env.safety.read_certificates`). :class:`InputError` otherwise."""
    from uav_pursuit_env.evaluation.cli_args import check_out_dir
    from uav_pursuit_env.safety import read_certificates

    check_out_dir(folder, "--cert-cache folder")
    if not Path(folder).is_dir():
        return
    for cfg in configs:
        path = _cache_file(folder, cfg, seeds)
        if path.is_symlink():
            raise InputError(f"--cert-cache: {path} is a symbolic link; the cache is read and replaced in place, "
                             "never through a link")
        read_certificates(path, cfg, seeds)


def _certify(cfg, seeds, cache: dict, batch: int, folder: Path | None = None) -> list[dict]:
    """Certificates of the episodes (dicts), shared between configs with the same starts,
    and kept in ``folder`` (``--cert-cache``) across runs when given: a later run over the
    same seeds, or over a block inside an earlier run's, reads them from there."""
    from uav_pursuit_env.evaluation.rollout import suite_initial_states
    from uav_pursuit_env.safety import cache_key, certify_states, read_certificates, write_certificates

    h = cache_key(cfg)["hash"]
    key = (h, tuple(seeds))
    if key in cache:
        return cache[key]
    path = None if folder is None else _cache_file(folder, cfg, seeds)
    got = read_certificates(path, cfg, seeds) if path is not None else None
    if got is None and path is not None:  # a run over a block that holds these seeds
        for other in sorted(Path(folder).glob(f"{h}_*_*.certificates.json")):
            try:
                first, count = (int(x) for x in other.name[len(h) + 1 :].split(".")[0].split("_"))
            except ValueError:
                continue
            if other.is_symlink() or not other.is_file():
                continue  # never read through a link, nor a FIFO or a folder
            if first <= seeds[0] and seeds[-1] < first + count:
                got = read_certificates(other, cfg, seeds)
                if got is not None:
                    break
    if got is not None:
        cache[key] = [got[s] for s in seeds]
        return cache[key]
    certs = []
    for s in range(0, len(seeds), batch):
        part = seeds[s : s + batch]
        certs += certify_states(cfg, suite_initial_states(cfg, part), seeds=part)
    if path is not None:
        write_certificates(path, cfg, certs, suite=f"safety-eval {cfg.n_uavs} UAVs {cfg.scenario}")
    cache[key] = [c.to_dict() for c in certs]
    return cache[key]


class _Progress:
    def __init__(self, total: int, enabled: bool):
        self.bar = None
        self.t0 = time.perf_counter()
        self.total = total
        if enabled and sys.stderr.isatty():
            from tqdm.auto import tqdm

            self.bar = tqdm(total=total, desc="safety-eval", unit="episode")

    def update(self, n: int, text: str = "") -> None:
        if self.bar is not None:
            if text:
                self.bar.set_postfix_str(text)
            self.bar.update(n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


_CI = (("mean", "estimate"), ("lo", "lo"), ("hi", "hi"))


def _row(spec, c, cfg, role, seeds, certs, parts, cert_s, roll_s) -> tuple[dict[str, Any], list]:
    from uav_pursuit_env.evaluation.results import certificate_class
    from uav_pursuit_env.evaluation.stats import bootstrap_mean, clopper_pearson_upper

    all_classes = np.array([certificate_class(d) for d in certs])
    index = {s: i for i, s in enumerate(seeds)}
    rolled = np.array([index[s] for p in parts for s in p["seeds"]], dtype=np.int64)  # the episodes rolled out
    classes = all_classes[rolled]
    certs = [certs[i] for i in rolled]
    cost = np.concatenate([np.zeros(0)] + [p["tracking_cost"] for p in parts])
    sep = np.concatenate([np.zeros(0)] + [p["min_separation"] for p in parts])
    coll = np.concatenate([np.zeros(0)] + [p["collisions"] for p in parts]) > 0
    av = classes == "avoidable"
    n_av = int((all_classes == "avoidable").sum())
    if int(av.sum()) != n_av:
        raise AssertionError("a certified-avoidable episode was not rolled out")
    k_fail = int((coll & av).sum())
    changed = sum(p["changed"] for p in parts)
    decisions = sum(p["decisions"] for p in parts)
    has_shield = parts[0]["has_shield"] if parts else bool(spec["shield"])
    ci_cost = bootstrap_mean(cost) if len(cost) else None
    ci_sep = bootstrap_mean(sep) if len(sep) else None
    name = f"{cfg.n_uavs}uav_{cfg.scenario}_{cfg.evader}_k{cfg.k}"
    row = {
        "config": name, "role": role, "policy": _describe_policy(spec), "shield": spec["shield"] or has_shield,
        "n_uavs": cfg.n_uavs, "scenario": cfg.scenario, "evader": cfg.evader, "k_neighbors": c["k_request"],
        "k": cfg.k, "episodes": len(seeds), "certified_avoidable": n_av,
        "starts_in_collision": int((all_classes == "start").sum()),
        "proven_unavoidable": int((all_classes == "proven").sum()),
        "undecided": int((all_classes == "undecided").sum()), "collisions_certified": k_fail,
        "collision_rate_certified": (k_fail / n_av) if n_av else None,
        "collision_rate_upper95": clopper_pearson_upper(k_fail, n_av) if n_av else None,
        "episodes_with_collision": int(coll.sum()),
        "intervention_rate": (changed / decisions) if has_shield and decisions else None,
        **{f"tracking_cost_{k}": None if ci_cost is None else getattr(ci_cost, a) for k, a in _CI},
        **{f"min_separation_{k}": None if ci_sep is None else getattr(ci_sep, a) for k, a in _CI},
        "min_separation_worst_certified": float(sep[av].min()) if n_av else None,
        "decision_time_us": 1e6 * sum(p["policy_s"] for p in parts) / max(1, decisions),
        "certify_s": round(cert_s, 3), "rollout_s": round(roll_s, 3), "seeds": [seeds[0], seeds[-1]],
        "rolled_out": len(rolled),
    }
    failing = []
    episodes = []
    offset = 0
    for p in parts:
        for e, s in enumerate(p["seeds"]):
            g = offset + e
            if coll[g] and av[g]:
                failing.append((s, p, e, certs[g]))
            episodes.append({"config": name, "seed": s, "certificate": str(classes[g]), "collided": bool(coll[g]),
                             "first_collision_step": int(p["first_collision"][e]),
                             "tracking_cost": float(cost[g]), "min_separation": float(sep[g]),
                             "changed": int(p["changed_e"][e]) if has_shield else None,
                             "decisions": int(p["decisions_e"][e])})
        offset += len(p["seeds"])
    row["_episodes"] = episodes
    return row, failing


def run(args: argparse.Namespace, argv: list[str]) -> list[dict[str, Any]]:
    """Resolve everything first (bad input writes nothing), then run every configuration."""
    from uav_pursuit_env.evaluation.backend import worker_pool
    from uav_pursuit_env.evaluation.cli_args import finish_out
    from uav_pursuit_env.evaluation.outputs import write_text
    from uav_pursuit_env.evaluation.reproducers import write_reproducer
    from uav_pursuit_env.evaluation.results import certificate_class, write_csv, write_json

    spec = {"policy": str(args.policy).strip(), "alpha": float(args.alpha), "shield": bool(args.shield),
            "filter": args.filter or _default_filter(), "shield_options": _shield_options(args.shield_option)}
    if not spec["policy"]:
        raise InputError("--policy is empty")
    if args.shield_option and not args.shield:
        raise InputError("--shield-option needs --shield")
    role = args.role
    r = RANGES[role]
    start = SAFETY_EVAL_START[role] if args.seed is None and role in SAFETY_EVAL_START else (
        r.start if args.seed is None else int(args.seed))
    seeds = list(range(start, start + int(args.episodes)))
    if seeds[0] not in r or seeds[-1] not in r:
        raise InputError(f"--role {role} holds seeds [{r.start:_}, {r.stop:_}); seeds {seeds[0]}-{seeds[-1]} "
                         "leave it (give --seed or fewer --episodes)")
    base = env_config_from_args(args)
    if base.dims != 2:
        raise InputError("safety-eval is planar (the certificates need dims=2)")
    if not base.continuous_actions:
        raise InputError("safety-eval needs continuous_actions=true: its certificates prove avoidability over the "
                         "continuous commands, which the 15 discrete actions do not cover")
    resolved = []
    skipped = []
    for c in _resolve_configs(args, base):
        cfg, why = _resolve_k(spec, c)
        if cfg is None:
            skipped.append(f"n_uavs={c['n']} {c['scenario']} {c['evader']} k={c['k_request']}: {why}")
            continue
        if any(cfg.replace(k_neighbors=cfg.k) == x.replace(k_neighbors=x.k) for _, x in resolved):
            continue  # e.g. 'default' and 'min' give the same effective k
        resolved.append((c, cfg))
    if not resolved:
        raise InputError("no configuration can run this policy: " + "; ".join(skipped))
    if args.cert_cache is not None:
        check_cert_cache(args.cert_cache, [cfg for _, cfg in resolved], seeds)
    out = prepare_out(args.out, kind="safety-eval", command=command_line("uav-pursuit", argv), policy=spec,
                      policy_label=_describe_policy(spec), role=role, seeds=[seeds[0], seeds[-1]],
                      episodes=len(seeds), configs=[cfg for _, cfg in resolved], skipped=skipped,
                      certified_only=bool(args.certified_only))
    for s in skipped:
        print(f"note: skipped {s}", file=sys.stderr)
    cert_cache: dict = {}
    rows = []
    episode_rows: list[dict[str, Any]] = []
    prog = _Progress(len(seeds) * len(resolved), not args.no_progress)
    workers = worker_pool(args.workers) if args.workers > 1 else contextlib.nullcontext()
    with workers as pool:  # on Ctrl-C, SIGTERM or an error its workers are terminated at once
        try:
            for c, cfg in resolved:
                t0 = time.perf_counter()
                certs = _certify(cfg, seeds, cert_cache, max(args.batch, 500), args.cert_cache)
                cert_s = time.perf_counter() - t0
                t0 = time.perf_counter()
                todo = seeds
                if args.certified_only:  # the collision bound counts these alone
                    todo = [s for s, d in zip(seeds, certs, strict=True) if certificate_class(d) == "avoidable"]
                chunks = [todo[i : i + args.batch] for i in range(0, len(todo), args.batch)]
                label = f"{cfg.n_uavs} UAVs {cfg.scenario} {cfg.evader} k={cfg.k}"
                parts = []
                if pool is None:
                    for ch in chunks:
                        parts.append(_rollout_batch(spec, cfg, ch))
                        prog.update(len(ch), label)
                else:
                    for p in pool.imap(_batch_task, [(spec, cfg.to_dict(), ch) for ch in chunks]):
                        parts.append(p)
                        prog.update(len(p["seeds"]), label)
                roll_s = time.perf_counter() - t0
                row, failing = _row(spec, c, cfg, role, seeds, certs, parts, cert_s, roll_s)
                for s, p, e, cert in failing[: args.max_reproducers]:
                    acts = p["actions"][:, e]
                    write_reproducer(out / "reproducers" / f"{row['config']}_seed{s}.json", cfg, s,
                                     {k: v[e] for k, v in p["state"].items()}, acts, int(p["first_collision"][e]),
                                     float(p["min_separation"][e]), policy=row["policy"], role=role, certificate=cert)
                row["reproducers"] = min(len(failing), args.max_reproducers)
                episode_rows += row.pop("_episodes")
                rows.append(row)
                if prog.bar is None:
                    print(f"{label}: {len(seeds)} episodes, {row['certified_avoidable']} certified avoidable, "
                          f"{row['collisions_certified']} collided there (certify {cert_s:.1f} s, "
                          f"roll out {roll_s:.1f} s)", file=sys.stderr)
                write_csv(out / "results.csv", rows, (*RESULT_FIELDS, "reproducers"))
                write_csv(out / "episodes.csv", episode_rows, EPISODE_FIELDS)
        finally:
            prog.close()
    write_json(out / "results.json", {"role": role, "policy": _describe_policy(spec), "seeds": [seeds[0], seeds[-1]],
                                      "episodes": len(seeds), "certified_only": bool(args.certified_only),
                                      "rows": rows, "skipped": skipped})
    md = _markdown(rows, role, spec, seeds)
    write_text(out / "results.md", md)
    finish_out(out)
    print(md)
    print(f"wrote {out}/results.md, results.csv, results.json, episodes.csv" + (", reproducers/" if any(
        r["reproducers"] for r in rows) else ""))
    return rows


def _fmt(v, f="{:.1f}") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    return f.format(v)


def _markdown(rows, role, spec, seeds) -> str:
    from uav_pursuit_env.evaluation.results import COST_UNIT, cost_in_unit

    cols = [
        ("config", lambda r: r["config"]),
        ("episodes", lambda r: str(r["episodes"])),
        ("certified avoidable", lambda r: str(r["certified_avoidable"])),
        ("collisions there", lambda r: str(r["collisions_certified"])),
        ("95 % upper bound", lambda r: _fmt(None if r["collision_rate_upper95"] is None
                                            else 100 * r["collision_rate_upper95"], "{:.3f} %")),
        ("all collision episodes", lambda r: str(r["episodes_with_collision"])),
        ("intervention rate", lambda r: _fmt(None if r["intervention_rate"] is None
                                             else 100 * r["intervention_rate"], "{:.2f} %")),
        (f"cost [{COST_UNIT}] (95 % CI)", lambda r: "–" if r["tracking_cost_mean"] is None else
         f"{cost_in_unit(r['tracking_cost_mean']):.3f} "
         f"[{cost_in_unit(r['tracking_cost_lo']):.3f}, {cost_in_unit(r['tracking_cost_hi']):.3f}]"),
        ("min sep [m] (95 % CI)", lambda r: f"{_fmt(r['min_separation_mean'])} [{_fmt(r['min_separation_lo'])}, "
         f"{_fmt(r['min_separation_hi'])}]"),
        ("undecided", lambda r: str(r["undecided"])),
    ]
    only = any(r["rolled_out"] < r["episodes"] for r in rows)
    head = (f"# safety-eval: {_describe_policy(spec)}\n\n{len(seeds)} episodes per configuration, {role} seeds "
            f"{seeds[0]}-{seeds[-1]}; collisions counted in certified-avoidable episodes, with the exact one-sided "
            "95 % Clopper-Pearson upper bound on the per-episode rate."
            + (" Only the certified-avoidable episodes were rolled out (--certified-only): cost, separation, "
               "collision episodes and interventions are over those." if only else "") + "\n\n")
    lines = ["| " + " | ".join(c for c, _ in cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(f(r) for _, f in cols) + " |" for r in rows]
    return head + "\n".join(lines) + "\n"
