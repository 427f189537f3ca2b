"""Argument helpers shared by every package's commands (no command lives here).

The command line itself is :mod:`uav_pursuit_cli`; each package contributes its
subcommands from a ``commands`` module and uses these helpers with explicit arguments:

* :func:`add_env_args` / :func:`env_config_from_args`: ``--config FILE.json`` and repeated
  ``--set key=value`` for the env config, layered as
  ``defaults < --config < --set < forced``;
* :func:`prepare_out`: the output folder with ``config.json`` (the resolved settings);
* :func:`command_line`: the command line to record in a run's files;
* :func:`report_errors`: what every ``main`` does with the project's errors (a one-line
  ``error: ...`` on stderr and exit status :data:`EXIT_USAGE`; Ctrl-C exits
  :data:`EXIT_INTERRUPTED`).

Library code raises :mod:`uav_pursuit_env.errors` exceptions, never ``SystemExit``.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from .errors import ConfigError, InputError, UAVPursuitError

#: Exit status of a user error (bad argument, config, file): the status argparse uses.
EXIT_USAGE = 2
#: Exit status after Ctrl-C (128 + SIGINT), as shells report it.
EXIT_INTERRUPTED = 130


def parse_value(text: str) -> Any:
    """A ``--set`` value: JSON if it parses (numbers, true/false, null), else a string."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def positive_int(text: str) -> int:
    """An argparse ``type``: an integer >= 1 (a count of episodes, runs, frames, threads)."""
    try:
        val = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if val < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {val}")
    return val


def float_list(minimum: float | None = None, allow_empty: bool = False) -> Callable[[str], list[float]]:
    """An argparse ``type``: comma-separated numbers (``"0,0.02"``), each ``>= minimum``."""

    def parse(text: str) -> list[float]:
        try:
            vals = [float(x) for x in text.split(",") if x.strip()]
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None
        if not vals and not allow_empty:
            raise argparse.ArgumentTypeError("expected at least one number")
        if minimum is not None and any(v < minimum for v in vals):
            raise argparse.ArgumentTypeError(f"every value must be >= {minimum:g}, got {text!r}")
        return vals

    return parse


def add_env_args(p: argparse.ArgumentParser) -> None:
    """``--config FILE.json`` and repeated ``--set key=value`` env-config overrides."""
    p.add_argument("--config", type=Path, default=None, help="env config JSON file")
    p.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
        help="override an env config field, e.g. --set n_uavs=5 (repeatable)",
    )


def env_overrides(config: Path | None, overrides: Sequence[str]) -> dict[str, Any]:
    """The fields given by a ``--config`` JSON file, then by ``--set KEY=VALUE`` items."""
    data: dict[str, Any] = {}
    if config is not None:
        if not Path(config).is_file():
            raise InputError(f"config file not found: {config}")
        try:
            loaded = json.loads(Path(config).read_text())
        except json.JSONDecodeError as exc:
            raise InputError(f"config file {config} is not valid JSON: {exc}") from None
        if not isinstance(loaded, dict):
            raise InputError(f"config file {config} must hold a JSON object, got {type(loaded).__name__}")
        data.update(loaded)
    for item in overrides:
        if "=" not in item:
            raise InputError(f"--set expects KEY=VALUE, got {item!r}")
        k, v = item.split("=", 1)
        data[k.strip()] = parse_value(v.strip())
    return data


def env_config_from_args(
    args: argparse.Namespace,
    defaults: Mapping[str, Any] | None = None,
    forced: Mapping[str, Any] | None = None,
):
    """The env config of a command: ``defaults`` (the command's or a file's) < ``--config``
    < ``--set`` < ``forced`` (what the command fixes, e.g. the head-on scenario).

    Raises :class:`~uav_pursuit_env.errors.InputError` for a missing or malformed file or
    ``--set`` item and :class:`~uav_pursuit_env.errors.ConfigError` for an invalid config.
    """
    from .config import UAVPursuitConfig

    data = dict(defaults or {})
    data.update(env_overrides(args.config, args.overrides))
    data.update(forced or {})
    try:
        return UAVPursuitConfig.from_dict(data)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"invalid env config: {exc}") from exc


def prepare_out(path: str | Path, **resolved: Any) -> Path:
    """Create the output folder and write ``config.json`` with the resolved settings
    (a config object is written as its dict)."""
    out = Path(path)
    out.mkdir(parents=True, exist_ok=True)
    blob = {k: (v.to_dict() if hasattr(v, "to_dict") else v) for k, v in resolved.items()}
    (out / "config.json").write_text(json.dumps(blob, indent=2, sort_keys=True, default=str) + "\n")
    return out


def command_line(prog: str, argv: Sequence[str]) -> str:
    """``prog`` (kept as written, e.g. ``python -m training.train``) and the shell-quoted
    arguments, as a user would type them."""
    return " ".join([prog, *(shlex.quote(str(a)) for a in argv)])


def report_errors(run: Callable[[], int | None]) -> int:
    """Call ``run`` and return its exit status (``None`` counts as 0).

    The project's errors and ``OSError`` (a file that cannot be read or written) become
    one line ``error: ...`` on stderr and :data:`EXIT_USAGE`; a missing optional dependency
    likewise, naming the extra to install; Ctrl-C becomes :data:`EXIT_INTERRUPTED`. Any
    other exception is a bug and keeps its traceback.
    """
    try:
        return int(run() or 0)
    except KeyboardInterrupt as exc:
        print(f"interrupted: {exc}" if str(exc) else "interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except ModuleNotFoundError as exc:
        print(f"error: {exc} (install the extras: pip install 'uav-pursuit[all]')", file=sys.stderr)
        return EXIT_USAGE
    except (UAVPursuitError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_USAGE
