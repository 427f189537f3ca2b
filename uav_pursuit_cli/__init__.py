"""``uav-pursuit``, the project's command line: the top floor, above ``uav_pursuit_env``,
``baselines``, ``training`` and ``benchmarks`` (nothing below imports it).

Run it as ``uav-pursuit COMMAND ...`` or ``python -m uav_pursuit_cli COMMAND ...``; see
:mod:`uav_pursuit_cli.main`.
"""

from .main import build_parser, main

__all__ = ["build_parser", "main"]
