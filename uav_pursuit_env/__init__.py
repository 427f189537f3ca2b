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
# PettingZoo registration, without importing PettingZoo (and gymnasium) ourselves
# ------------------------------------------------------------------------------------------
def _register() -> None:
    from pettingzoo import aec_registry, parallel_registry, register

    if ENV_ID not in parallel_registry:
        register("parallel", ENV_ID, entry_point="uav_pursuit_env.env:parallel_env")
    if ENV_ID not in aec_registry:
        register("aec", ENV_ID, entry_point="uav_pursuit_env.env:env")


class _RegisterWhenImported(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """One-shot import hook: when ``pettingzoo`` is first imported, load it normally and
    then register the env."""

    def find_spec(self, fullname, path=None, target=None):
        if fullname != "pettingzoo":
            return None
        _remove_hook()
        spec = importlib.util.find_spec(fullname)  # the normal finders
        if spec is None or spec.loader is None:
            return spec
        self._loader = spec.loader
        spec.loader = self
        return spec

    def create_module(self, spec):
        return self._loader.create_module(spec)

    def exec_module(self, module) -> None:
        # the module keeps its own loader (resource readers etc.); this hook only wraps
        # the one execution
        module.__loader__ = module.__spec__.loader = self._loader
        self._loader.exec_module(module)
        _register()


_HOOK = _RegisterWhenImported()


def _remove_hook() -> None:
    if _HOOK in sys.meta_path:
        sys.meta_path.remove(_HOOK)


if "pettingzoo" in sys.modules:
    _register()
else:
    sys.meta_path.insert(0, _HOOK)
