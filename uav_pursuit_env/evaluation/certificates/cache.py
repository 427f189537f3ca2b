"""Suites' certificates: the cache key (everything a verdict depends on), summaries, and the
``<suite>.certificates.json`` files."""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ...sim.config import UAVPursuitConfig, require_planar, resolve_config
from ...sim.errors import InputError
from .library import DEFAULT_LIBRARY, Certificate, ManoeuvreLibrary, state_digest
from .prover import prover_steps
from .search import _check_seeds, certify_suite
from .simulate import _initial_states

ALGORITHM_VERSION = 5
"""Bumped whenever a change can alter a verdict; part of every cache key (2: the core's
in-step minimum separation is exact, roots of the quartic's derivative instead of samples
refined by Newton's method; 3: the proof's acceleration bound follows the speed band of
each step, its crossing test bounds the pass distance over the crossing's time window only,
and it looks no further ahead than the episode lasts; 4: the refined proof covers groups of
UAVs (one first-step cell per UAV, a constraint problem over the pairs' cell tables), its
cells shrink to the feasible set, and an escape search over command sequences runs where the
library and the proofs leave a start undecided; 5: the escape search runs again from straight
flight, and once more around its best sequence after a near miss)."""

CACHE_FORMAT = "uav_pursuit.certificates/1"
#: The largest certificates file read (about 0.7 kB per certificate: a million seeds fit).
MAX_CERTIFICATES_BYTES = 1 << 30

# Config fields that cannot change an initial state drawn from a seed, the UAV dynamics or
# what counts as a collision. Every other field (including any added later) is part of the
# cache key, so an unknown new field makes the cache recompute rather than go stale.
_IRRELEVANT_FIELDS = frozenset(
    {
        "k_neighbors", "sensing_range", "w_max", "evader", "horizon_dt",
        "max_cycles",  # enters the key only as prover_steps (below): verdicts depend on no more
        "reward_distance_scale", "safety_distance", "sep_penalty", "collision_penalty",
        "terminate_on_collision", "obs_pos_scale", "obs_vel_scale", "render_size", "render_view",
        "continuous_actions",  # how actions are encoded, not what the dynamics allow
        # what the UAVs observe (uav_pursuit_env.sim.sensors), not what the dynamics allow
        "obs_noise_target_pos", "obs_noise_target_vel", "obs_noise_neighbor_pos", "obs_noise_neighbor_vel",
        "obs_dropout", "obs_delay",
        # the 3-D section: certificates are planar (dims=3 is refused), where it is None
        "dims", "vertical",
    }
)


def cache_key(config: UAVPursuitConfig | dict | None, library: ManoeuvreLibrary | None = None,
              horizon: int | None = None, margin: float = 1e-6, prove: bool = True) -> dict[str, Any]:
    """Everything a suite's verdicts depend on, and its SHA-256 ``hash``."""
    cfg = resolve_config(config)
    lib = DEFAULT_LIBRARY if library is None else library
    relevant = {k: v for k, v in cfg.to_dict().items() if k not in _IRRELEVANT_FIELDS}
    key = {
        "algorithm_version": ALGORITHM_VERSION,
        "config": relevant,
        "library": lib.to_dict(),
        "horizon": horizon,
        "margin": float(margin),
        "prove": bool(prove),
        "prover_steps": prover_steps(cfg) if prove else None,
    }
    text = json.dumps(key, sort_keys=True, default=str)
    return {**key, "hash": hashlib.sha256(text.encode()).hexdigest()[:16]}


def summarise(certs: Sequence[Certificate | dict]) -> dict[str, Any]:
    """Counts over a suite (certificates or their dicts): episodes; certified avoidable;
    not certified, split into starting in collision, proven unavoidable otherwise, and
    undecided (refused by the library, of which ``undecided_exhaustive`` over the whole
    joint library); and the search's wall time."""
    ds = [c.to_dict() if isinstance(c, Certificate) else c for c in certs]
    av = sum(d["avoidable"] for d in ds)
    start = sum(d["starts_in_collision"] for d in ds)
    proven = sum(d.get("proven_unavoidable", False) and not d["starts_in_collision"] for d in ds)
    undecided = [d for d in ds if not d["avoidable"] and not d.get("proven_unavoidable", False)]
    return {
        "episodes": len(ds),
        "certified_avoidable": av,
        "not_certified": len(ds) - av,
        "starts_in_collision": start,
        "proven_unavoidable_excl_start": proven,
        "undecided": len(undecided),
        "undecided_exhaustive": sum(d["exhaustive"] for d in undecided),
        "seconds": round(sum(d.get("seconds", 0.0) for d in ds), 3),
    }


def certificates_path(suite_path: str | Path) -> Path:
    """Where a suite's certificates live: ``<suite>.certificates.json`` beside ``<suite>.json``."""
    p = Path(suite_path)
    return p.with_name(p.name.removesuffix(".json") + ".certificates.json")


def write_certificates(
    path: str | Path,
    config: UAVPursuitConfig | dict | None,
    certs: Sequence[Certificate],
    library: ManoeuvreLibrary | None = None,
    horizon: int | None = None,
    margin: float = 1e-6,
    suite: str | None = None,
    prove: bool = True,
) -> Path:
    """Write a suite's certificates (keyed by seed) with the cache key and a summary.

    Format (``"format": "uav_pursuit.certificates/1"``)::

        {"format", "suite", "key": {algorithm_version, config, library, horizon, margin,
         prove, hash}, "summary": summarise(...), "certificates": {"<seed>": Certificate.to_dict()}}

    ``config`` keeps only the fields that can change a verdict; ``prove`` must be what the
    certificates were computed with."""
    for c in certs:
        if c.seed is None:
            raise InputError("only certificates of seeded episodes can be stored by seed")
    doc = {
        "format": CACHE_FORMAT,
        "suite": suite,
        "key": cache_key(config, library, horizon, margin, prove),
        "summary": summarise(certs),
        "certificates": {str(c.seed): c.to_dict() for c in certs},
    }
    from ..outputs import atomic_write, dumps

    # strict JSON, atomic, never through a link (the project's one writer)
    return atomic_write(Path(path), data=dumps(doc, indent=1).encode("utf-8"))


def read_certificates(
    path: str | Path,
    config: UAVPursuitConfig | dict | None,
    seeds: Sequence[int],
    library: ManoeuvreLibrary | None = None,
    horizon: int | None = None,
    margin: float = 1e-6,
    prove: bool = True,
) -> dict[int, dict] | None:
    """The stored certificates (dicts keyed by seed) if ``path`` holds a valid cache for
    exactly this key and covers every seed with the same initial state; ``None`` if it is
    missing or stale. A file that is not a certificates cache raises :class:`InputError`."""
    from ...sim.userdata import parse_json, read_user_text, show_path

    p = Path(path)
    if not p.exists() and not p.is_symlink():
        return None
    # a regular file under the input limits (a FIFO, a device, a deep or huge file: one line)
    text = read_user_text(p, "certificates file", MAX_CERTIFICATES_BYTES)
    try:
        doc = parse_json(text, "its text", MAX_CERTIFICATES_BYTES)
    except InputError as exc:
        raise InputError(f"{show_path(p)} is not a readable certificates file: {exc}") from None
    if not isinstance(doc, dict) or doc.get("format") != CACHE_FORMAT or not isinstance(doc.get("certificates"), dict):
        raise InputError(f"{p} is not a certificates file (format {CACHE_FORMAT!r})")
    cfg = resolve_config(config)
    seeds = _check_seeds(seeds)
    if doc.get("key", {}).get("hash") != cache_key(cfg, library, horizon, margin, prove)["hash"]:
        return None
    stored = doc["certificates"]
    if any(str(s) not in stored for s in seeds):
        return None
    states = _initial_states(cfg, seeds)
    out = {}
    for k, s in enumerate(seeds):
        d = stored[str(s)]
        if d.get("state_digest") != state_digest({key: v[k] for key, v in states.items()}):
            return None  # the seed now draws another initial state
        out[s] = d
    return out


def certificates_for_suite(
    config: UAVPursuitConfig | dict | None,
    seeds: Sequence[int],
    cache: str | Path | None = None,
    library: ManoeuvreLibrary | None = None,
    horizon: int | None = None,
    margin: float = 1e-6,
    suite: str | None = None,
    prove: bool = True,
) -> dict[int, dict]:
    """Certificates of a suite as JSON-ready dicts keyed by seed, read from ``cache`` when
    it is valid for this config, library, horizon and margin, else computed (and written
    to ``cache`` if given). With a cache holding more seeds, only the asked ones return."""
    cfg = resolve_config(config)
    seeds = _check_seeds(seeds)
    if cache is not None:
        got = read_certificates(cache, cfg, seeds, library, horizon, margin, prove)
        if got is not None:
            return got
    certs = certify_suite(cfg, seeds, library, horizon, margin, prove=prove)
    if cache is not None:
        write_certificates(cache, cfg, certs, library, horizon, margin, suite=suite, prove=prove)
    return {c.seed: c.to_dict() for c in certs}


def certificates_for_episodes(
    config: UAVPursuitConfig | dict | None,
    seeds: Sequence[int],
    stored: str | Path | None = None,
    cache: str | Path | None = None,
    suite: str | None = None,
) -> tuple[list[dict], str]:
    """The certificates of a run's episodes (dicts, in the order of ``seeds``) and where they
    came from: ``stored`` (a suite's bundled ``*.certificates.json``, only read, never
    written) when it is valid for this config and covers every seed; else ``cache`` (e.g.
    the run's output folder) when valid there; else computed (:func:`certify_suite`) and
    written to ``cache`` if given. The second value says which, for the report."""
    cfg = resolve_config(config)
    require_planar(cfg, "the avoidability certificate")
    seeds = _check_seeds(seeds)
    if stored is not None:
        got = read_certificates(stored, cfg, seeds)
        if got is not None:
            return [got[s] for s in seeds], f"stored with the suite ({Path(stored).name})"
    if cache is not None:
        got = read_certificates(cache, cfg, seeds)
        if got is not None:
            return [got[s] for s in seeds], f"cached in {cache}"
    t0 = time.perf_counter()
    got = certificates_for_suite(cfg, seeds, cache=cache, suite=suite)
    where = f"computed in {time.perf_counter() - t0:.1f} s" + (f", cached in {cache}" if cache is not None else "")
    return [got[s] for s in seeds], where
