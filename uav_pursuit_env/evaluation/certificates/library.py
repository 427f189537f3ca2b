"""The manoeuvre library a certificate searches, and the certificate itself (:class:`Certificate`,
its JSON form, :func:`actions_from_manoeuvres`, :func:`state_digest`)."""

from __future__ import annotations

import dataclasses
import hashlib
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ...sim.errors import InputError


@dataclass(frozen=True)
class ManoeuvreLibrary:
    """The per-UAV manoeuvres searched and the search budget.

    ``lateral`` and ``longitudinal`` are normalised action levels in ``[-1, 1]`` (``-1``/``+1``
    are the box limits, projected onto the turn-radius and speed limits by the env as every
    action is); every combination except ``(0, 0)`` is held for each of ``phase_steps``
    steps, plus the straight manoeuvre: ``D = (len(lateral) * len(longitudinal) - 1) *
    len(phase_steps) + 1`` manoeuvres per UAV (113 by default).
    """

    lateral: tuple[float, ...] = (-1.0, -0.5, 0.0, 0.5, 1.0)
    longitudinal: tuple[float, ...] = (-1.0, 0.0, 1.0)
    phase_steps: tuple[int, ...] = (1, 2, 3, 5, 8, 12, 18, 25)
    structured: bool = True
    """Try the structured joint candidates in the cheap stage (off: only "all straight",
    the random samples and the repair run before the exhaustive stage)."""
    random_samples: int = 64
    """Uniform joint samples tried in the cheap stage (before the exhaustive one)."""
    repair_rounds: int = 2
    """Rounds of coordinate descent on the cheap stage's best candidate (each UAV in turn
    tries all ``D`` manoeuvres with the others fixed, keeping the best smallest separation)."""
    repair_margin: float = 20.0
    """Coordinate descent runs only where the best separation so far is below
    ``collision_distance + repair_margin`` (m): uncertified or narrowly certified starts."""
    max_nodes: int = 20000
    """Backtracking nodes allowed per constraint solve; beyond it the solve is undecided."""
    optimise_steps: int = 12
    """Bisection steps on the threshold that maximise the smallest separation (0: off)."""
    escape_rounds: int = 30
    """Rounds of the escape search for a start the library and the proofs leave undecided: a
    cross-entropy search over joint sequences of ``escape_steps`` commands per UAV, then
    straight flight (0: off)."""
    escape_samples: int = 2048
    """Joint sequences simulated per round of the escape search."""
    escape_steps: int = 8
    """Steps of an escape search's command sequences (capped by the longest phase)."""

    def __post_init__(self) -> None:
        def levels(name: str) -> tuple[float, ...]:
            vals = getattr(self, name)
            try:
                out = tuple(float(v) for v in vals)
            except (TypeError, ValueError):
                raise InputError(f"library {name} must be a sequence of numbers, got {vals!r}") from None
            if not out or any(not -1.0 <= v <= 1.0 for v in out) or len(set(out)) != len(out):
                raise InputError(f"library {name} must be distinct values in [-1, 1], got {vals!r}")
            return tuple(sorted(out))

        object.__setattr__(self, "lateral", levels("lateral"))
        object.__setattr__(self, "longitudinal", levels("longitudinal"))
        try:
            steps = tuple(sorted({int(k) for k in self.phase_steps}))
            ok = steps and all(float(k) == int(k) for k in self.phase_steps)
        except (TypeError, ValueError):
            ok = False
        if not ok or steps[0] < 1:
            raise InputError(f"library phase_steps must be positive integers, got {self.phase_steps!r}")
        object.__setattr__(self, "phase_steps", steps)
        if not isinstance(self.structured, bool):
            raise InputError(f"library structured must be a bool, got {self.structured!r}")
        rm = self.repair_margin
        if isinstance(rm, bool) or not isinstance(rm, int | float) or not math.isfinite(rm) or rm < 0:
            raise InputError(f"library repair_margin must be a finite number >= 0, got {rm!r}")
        object.__setattr__(self, "repair_margin", float(rm))
        for name in ("random_samples", "repair_rounds", "max_nodes", "optimise_steps", "escape_rounds",
                     "escape_samples", "escape_steps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 0:
                raise InputError(f"library {name} must be a non-negative int, got {v!r}")
        if len(self.commands()) == 0:
            raise InputError("library needs at least one command other than (0, 0)")
        if self.escape_rounds and (self.escape_samples < 1 or self.escape_steps < 1):
            raise InputError("library escape_samples and escape_steps must be >= 1 when escape_rounds > 0, got "
                             f"{self.escape_samples!r} and {self.escape_steps!r}")

    def commands(self) -> np.ndarray:
        """The held commands, ``(C, 2)`` normalised ``(longitudinal, lateral)``, without (0, 0)."""
        grid = [(lo, la) for lo in self.longitudinal for la in self.lateral if (lo, la) != (0.0, 0.0)]
        return np.array(grid, dtype=np.float64).reshape(-1, 2)

    def manoeuvres(self, horizon: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(commands (D, 2), steps (D,))``; row 0 is the straight manoeuvre (0 steps).

        With ``horizon``, phase lengths above it are dropped and ``horizon`` itself is added."""
        ks = self.steps(horizon)
        cmds = self.commands()
        cmd = np.concatenate((np.zeros((1, 2)), np.tile(cmds, (len(ks), 1))))
        steps = np.concatenate(([0], np.repeat(np.array(ks, dtype=np.int64), len(cmds))))
        return cmd, steps

    def steps(self, horizon: int | None = None) -> tuple[int, ...]:
        if horizon is None:
            return self.phase_steps
        return tuple(sorted({k for k in self.phase_steps if k <= horizon} | {int(horizon)}))

    def size(self, horizon: int | None = None) -> int:
        """Manoeuvres per UAV, ``D``."""
        return 1 + len(self.commands()) * len(self.steps(horizon))

    def to_dict(self) -> dict[str, Any]:
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v)
                for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ManoeuvreLibrary:
        unknown = sorted(set(data) - {f.name for f in dataclasses.fields(cls)})
        if unknown:
            raise InputError(f"unknown library keys {unknown}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in data.items()})

    @classmethod
    def fine(cls) -> ManoeuvreLibrary:
        """A finer superset of the default (9 lateral x 5 longitudinal levels, 14 phase
        lengths, 4x the random samples): 617 manoeuvres per UAV."""
        return cls(
            lateral=(-1.0, -0.75, -0.5, -0.25, 0.0, 0.25, 0.5, 0.75, 1.0),
            longitudinal=(-1.0, -0.5, 0.0, 0.5, 1.0),
            phase_steps=(1, 2, 3, 4, 5, 6, 8, 10, 12, 15, 18, 21, 25, 30),
            random_samples=256,
        )


DEFAULT_LIBRARY = ManoeuvreLibrary()


@dataclass
class Certificate:
    """The verdict for one initial state.

    ``avoidable``: a joint manoeuvre of the library keeps every pair at least
    ``collision_distance`` apart forever (then ``actions`` proves it). ``False`` means only
    that no manoeuvre in the library escaped, not that none exists (module docstring).
    """

    avoidable: bool
    actions: np.ndarray | None
    """``(T, N, 2)`` normalised joint actions proving it (``None`` when not avoidable);
    replay them, then ``(0, 0)`` for every UAV for as long as you like. ``T`` may be 0
    (flying straight from the start escapes)."""
    min_separation: float
    """Smallest separation ever reached by ``actions`` (m), when avoidable; otherwise the
    largest smallest separation found in the library (a lower bound on what the library
    can do; for a start in collision, the initial distance). ``inf`` with one UAV."""
    horizon: int
    """Steps simulated before the closed-form straight-line future (the longest phase)."""
    candidates_tried: int
    """Joint manoeuvres simulated on the N-UAV core (cheap stage plus verification)."""
    library: dict
    """:meth:`ManoeuvreLibrary.to_dict` of the library searched."""
    pair_candidates: int = 0
    """(pair, manoeuvre, manoeuvre) combinations simulated on the 2-UAV core."""
    joint_space: int = 0
    """Size of the library's joint space, ``D ** N`` (may be astronomically large)."""
    exhaustive: bool = False
    """The verdict covers the whole joint library (``True`` for every certified start,
    every start in collision, and every refusal reached without running out of budget)."""
    starts_in_collision: bool = False
    start_separation: float = math.inf
    """Smallest pair distance at the initial state (m)."""
    separation_bound: float = math.inf
    """An upper bound on the smallest separation any joint manoeuvre of the library can
    reach (from the exhaustive stage's pair tables; the initial distance for a start in
    collision; inf where not computed). The library's best lies in
    ``[min_separation, separation_bound]``."""
    stage: str = ""
    """Which stage decided: ``single``, ``start_collision``, ``cheap``, ``proven_unavoidable``,
    ``exhaustive``, ``escape``."""
    proven_unavoidable: bool = False
    """Every controller collides (start in collision, or :func:`prove_unavoidable`'s
    over-approximation of all feasible commands); stronger than a refusal by the library."""
    unavoidable_pair: list | None = None
    """``[i, j]``: the pair that must collide, when proven."""
    collision_within: float | None = None
    """Seconds by which that pair is certain to collide, when proven (0 for a start in
    collision)."""
    manoeuvres: list | None = None
    """Per UAV ``[longitudinal, lateral, steps]`` of the certifying manoeuvre (compact form
    of ``actions``); ``None`` for a witness of the escape search (stage ``escape``), whose
    ``actions`` are stored as they are."""
    seed: int | None = None
    state: dict | None = None
    """The initial state certified (``uav_pos``, ``uav_vel``, ``target_pos``, ``target_vel``)."""
    collision_distance: float = 0.0
    margin: float = 0.0
    seconds: float = 0.0
    """Wall time of the search, amortised over a batch for :func:`certify_suite`."""
    extra: dict = field(default_factory=dict)

    def to_dict(self, with_state: bool = False) -> dict[str, Any]:
        """A JSON-serialisable dict (``actions`` as the compact ``manoeuvres``)."""

        def num(x: float) -> float | str:
            return x if math.isfinite(x) else ("inf" if x > 0 else "-inf")

        out = {
            "avoidable": bool(self.avoidable),
            "min_separation": num(float(self.min_separation)),
            "start_separation": num(float(self.start_separation)),
            "separation_bound": num(float(self.separation_bound)),
            "starts_in_collision": bool(self.starts_in_collision),
            "exhaustive": bool(self.exhaustive),
            "stage": self.stage,
            "proven_unavoidable": bool(self.proven_unavoidable),
            "unavoidable_pair": self.unavoidable_pair,
            "collision_within": self.collision_within,
            "manoeuvres": self.manoeuvres,
            **({"actions": np.asarray(self.actions).tolist()}
               if self.avoidable and self.manoeuvres is None and self.actions is not None else {}),
            "horizon": int(self.horizon),
            "candidates_tried": int(self.candidates_tried),
            "pair_candidates": int(self.pair_candidates),
            "joint_space": int(self.joint_space),
            "collision_distance": float(self.collision_distance),
            "margin": float(self.margin),
            "seed": self.seed,
            "seconds": round(float(self.seconds), 6),
        }
        if self.state is not None:
            out["state_digest"] = state_digest(self.state)
            if with_state:
                out["state"] = {k: np.asarray(v).tolist() for k, v in self.state.items()}
        return out

    @classmethod
    def from_dict(cls, d: dict[str, Any], library: dict | None = None) -> Certificate:
        """Inverse of :meth:`to_dict` (``actions`` rebuilt from ``manoeuvres``)."""

        def num(x) -> float:
            return float(x) if not isinstance(x, str) else float(x.replace("inf", "Infinity"))

        man = d.get("manoeuvres")
        state = d.get("state")
        return cls(
            avoidable=bool(d["avoidable"]),
            actions=(None if not d["avoidable"] else actions_from_manoeuvres(man) if man is not None
                     else np.asarray(d["actions"], dtype=np.float64)),
            min_separation=num(d["min_separation"]),
            horizon=int(d["horizon"]),
            candidates_tried=int(d["candidates_tried"]),
            library=dict(library or {}),
            pair_candidates=int(d.get("pair_candidates", 0)),
            joint_space=int(d.get("joint_space", 0)),
            exhaustive=bool(d.get("exhaustive", False)),
            starts_in_collision=bool(d.get("starts_in_collision", False)),
            start_separation=num(d.get("start_separation", "inf")),
            separation_bound=num(d.get("separation_bound", "inf")),
            stage=str(d.get("stage", "")),
            proven_unavoidable=bool(d.get("proven_unavoidable", False)),
            unavoidable_pair=d.get("unavoidable_pair"),
            collision_within=d.get("collision_within"),
            manoeuvres=man,
            seed=d.get("seed"),
            state={k: np.asarray(v, dtype=np.float64) for k, v in state.items()} if state else None,
            collision_distance=float(d.get("collision_distance", 0.0)),
            margin=float(d.get("margin", 0.0)),
            seconds=float(d.get("seconds", 0.0)),
        )


def actions_from_manoeuvres(manoeuvres) -> np.ndarray:
    """``(T, N, 2)`` actions from per-UAV ``[longitudinal, lateral, steps]``; ``T`` = the
    longest ``steps``; each UAV holds its command for its steps, then ``(0, 0)``."""
    m = np.asarray(manoeuvres, dtype=np.float64).reshape(-1, 3)
    k = m[:, 2].astype(np.int64)
    T = int(k.max()) if len(k) else 0
    t = np.arange(T)[:, None, None]
    return np.where(t < k[None, :, None], m[None, :, :2], 0.0)


def state_digest(state: dict) -> str:
    """Short SHA-256 of an initial state's UAV positions and velocities (float64 bytes)."""
    h = hashlib.sha256()
    for key in ("uav_pos", "uav_vel"):
        h.update(np.ascontiguousarray(np.asarray(state[key], dtype=np.float64)).tobytes())
    return h.hexdigest()[:16]


