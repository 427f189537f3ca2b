"""The paper's collision-avoidance tracker as a scripted policy (docs/paper-notes.md §2–3).

* :func:`worst_case_command` — ``u*``, exact (default) or [11]'s sampling solver;
* :class:`CollisionAvoidanceTracker` — the decentralised policy over env observations;
* :mod:`baselines.avoidance` — ``u_avd``, the blend and Problem 1 as array functions;
* :class:`SafetyShield` — a decentralised safety filter around any policy (:mod:`baselines.shield`).
"""

from .shield import SafetyShield
from .solvers import brute_force_command, worst_case_command
from .tracker import CollisionAvoidanceTracker

__all__ = ["CollisionAvoidanceTracker", "SafetyShield", "brute_force_command", "worst_case_command"]
