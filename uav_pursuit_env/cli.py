"""Deprecated: the command line moved to :mod:`uav_pursuit_cli` (``uav-pursuit``,
``python -m uav_pursuit_cli``) and its argument helpers to :mod:`uav_pursuit_env.cli_args`.

This shim only re-exports ``main``; nothing in ``uav_pursuit_env`` imports it.
"""

from __future__ import annotations

import warnings

warnings.warn(
    "uav_pursuit_env.cli is deprecated: use uav_pursuit_cli.main (the command line) or "
    "uav_pursuit_env.cli_args (the argument helpers)",
    DeprecationWarning,
    stacklevel=2,
)

from uav_pursuit_cli.main import main  # noqa: E402

__all__ = ["main"]

if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
