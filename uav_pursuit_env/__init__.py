"""uav_pursuit_env: a batched PettingZoo environment of fixed-wing UAVs tracking an
evading ground vehicle (see :mod:`uav_pursuit_env.env` for the doc page).

Importing this package registers ``uav_pursuit/UAVPursuit-v0`` in PettingZoo's AEC and
parallel registries, so ``pettingzoo.make("parallel", "uav_pursuit/UAVPursuit-v0")``
works. The package itself is light: ``config``, ``dynamics``, ``tracking``, ``errors``,
``registry`` and ``observation`` need only numpy and numba. The env (which needs
gymnasium and PettingZoo) is imported on first use of ``parallel_env``, ``env``,
``raw_env``, ``UAVPursuitParallelEnv`` or ``uav_pursuit_v0``; the registration only needs
the entry-point strings, and happens as soon as PettingZoo is imported (now, if it
already is).
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys
import types
from collections.abc import Callable
from typing import Any

from .config import EVADER_MODES, SCENARIOS, UAVPursuitConfig

ENV_ID = "uav_pursuit/UAVPursuit-v0"

# name -> (submodule, attribute or None for the submodule itself), imported on first use
_LAZY = {
    "parallel_env": ("env", "parallel_env"),
    "env": ("env", "env"),
    "raw_env": ("env", "raw_env"),
    "UAVPursuitParallelEnv": ("env", "UAVPursuitParallelEnv"),
    "UAVPursuitCore": ("core", "UAVPursuitCore"),
    "uav_pursuit_v0": ("uav_pursuit_v0", None),
    "register_gymnasium": ("gym_env", "register_gymnasium"),
}

__all__ = [
    "ENV_ID",
    "EVADER_MODES",
    "SCENARIOS",
    "UAVPursuitConfig",
    "UAVPursuitCore",
    "UAVPursuitParallelEnv",
    "env",
    "parallel_env",
    "raw_env",
    "uav_pursuit_v0",
]


def _lazy(name: str) -> Any:
    module, attr = _LAZY[name]
    mod = importlib.import_module(f"{__name__}.{module}")
    return mod if attr is None else getattr(mod, attr)


def __getattr__(name: str) -> Any:  # PEP 562
    if name in _LAZY:
        value = _lazy(name)
        if name != "env":  # see _Package.env
            globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


class _Package(types.ModuleType):
    """The package's module type. ``env`` is both the AEC env factory (PettingZoo's
    convention) and the name of the submodule that defines it; the import system binds
    a submodule to its package's attribute after loading it, so ``env`` is a property
    that always returns the factory and ignores that binding."""

    @property
    def env(self):
        return _lazy("env")

    @env.setter
    def env(self, value) -> None:
        pass  # the submodule uav_pursuit_env.env being bound; it stays in sys.modules


sys.modules[__name__].__class__ = _Package


# ------------------------------------------------------------------------------------------
# registrations that need a heavy package run when that package is imported, not before
# ------------------------------------------------------------------------------------------
_PENDING: dict[str, list[Callable[[], None]]] = {}


def _on_import(package: str, fn: Callable[[], None]) -> None:
    """Run ``fn()`` now if the top-level ``package`` is imported, else right after its
    first import (through the one-shot hook below). ``fn`` may import ``package``."""
    if package in sys.modules:
        fn()
        return
    _PENDING.setdefault(package, []).append(fn)
    if _HOOK not in sys.meta_path:
        sys.meta_path.insert(0, _HOOK)


class _RunAfterImport(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Import hook for :func:`_on_import`: finds a pending package with the normal
    finders, lets its loader execute it, then runs the callbacks once."""

    def find_spec(self, fullname, path=None, target=None):
        if fullname not in _PENDING:
            return None
        callbacks = _PENDING.pop(fullname)
        if not _PENDING:
            sys.meta_path.remove(self)
        spec = importlib.util.find_spec(fullname)  # the normal finders
        if spec is None or spec.loader is None:
            return spec
        spec.loader = _Then(spec.loader, callbacks)
        return spec


class _Then(importlib.abc.Loader):
    def __init__(self, loader, callbacks: list[Callable[[], None]]):
        self.loader, self.callbacks = loader, callbacks

    def create_module(self, spec):
        return self.loader.create_module(spec)

    def exec_module(self, module) -> None:
        # the module keeps its own loader (resource readers etc.)
        module.__loader__ = module.__spec__.loader = self.loader
        self.loader.exec_module(module)
        for fn in self.callbacks:
            fn()


_HOOK = _RunAfterImport()


def _register_pettingzoo() -> None:
    from pettingzoo import aec_registry, parallel_registry, register

    if ENV_ID not in parallel_registry:
        register("parallel", ENV_ID, entry_point="uav_pursuit_env.env:parallel_env")
    if ENV_ID not in aec_registry:
        register("aec", ENV_ID, entry_point="uav_pursuit_env.env:env")


_on_import("pettingzoo", _register_pettingzoo)


def _register_gymnasium() -> None:
    gym_env = sys.modules.get(f"{__name__}.gym_env")
    if gym_env is not None and not hasattr(gym_env, "register_gymnasium"):
        return  # gymnasium was first imported by gym_env itself, which registers when it is loaded
    from .gym_env import register_gymnasium  # Gymnasium ids: uav_pursuit/UAVTrack-v0, ... (gym_env.py)

    register_gymnasium()


_on_import("gymnasium", _register_gymnasium)
