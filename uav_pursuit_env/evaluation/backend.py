"""Where the seeded episodes of ``sweep``, ``evaluate`` and ``compare`` run: in this process
(``local``, the default) or as tasks on a Ray cluster (``ray``).

Ray is imported only when the ``ray`` backend is used, so the package imports without it;
a missing Ray is an :class:`~uav_pursuit_env.sim.errors.InputError` naming the extra
(``pip install 'uav-pursuit[ray]'``).

``--address`` follows :func:`ray.init`: omitted, Ray connects to the cluster named by the
environment variable ``RAY_ADDRESS``, else to the latest cluster started on this machine
(``ray start``), else starts a private local one for the run (shut down at its end);
``auto`` connects to an existing cluster or fails; ``local`` always starts a private one;
``HOST:PORT`` (``ray start --head``'s GCS port, 6379 by default) or ``ray://HOST:PORT``
connects to that cluster (with Ray's token authentication on, set ``RAY_AUTH_MODE=token``
and give the cluster's token, docs/cluster.md). A concrete address, given by ``--address``
or, without it, by ``RAY_ADDRESS``, is first checked with a plain TCP connection (5 s
timeout) and, for ``HOST:PORT``, the GCS's first call (its cluster id, 5 s deadline),
because :func:`ray.init` retries an unreachable address for minutes and a port that is not
a Ray GCS for about 25 s; an unreachable, malformed or non-Ray address is an
``InputError`` raised before anything is written. Every
command that connects to Ray (``evaluate``, ``sweep``, ``compare``, ``tune``,
``tune-tracker``, ``train --algo rllib-ppo``) runs this check first (:func:`check_address`).

Same numbers as the local backend
    A task is a batch of seeded episodes, run by the same :func:`~uav_pursuit_env.evaluation.rollout.rollout`
    the local backend calls; results come back in task order. An episode's result does not
    depend on the other episodes of its batch for the env (:mod:`uav_pursuit_env.evaluation.rollout`)
    and for the tracker with the exact solver and exact line search (per-UAV numba code), so
    their seeds are split into chunks (:func:`chunks`). Two kinds of policy are *not* batch
    independent, and run as one task holding exactly the batch the local backend runs:
    learned policies (PyTorch's matrix products round differently for different batch
    sizes; the last bits of the costs differ). The tracker's sampling variants draw each
    episode's numbers from a generator of its own seed
    (:func:`uav_pursuit_env.sim.seeding.policy_generator`), so they are chunked like the exact
    one. The CSV/JSON rows are then bit-identical to the local
    backend's, in the same order, except the timing fields (``decision_time_us``,
    ``wall_s``), which are measurements.

Threads
    Every task asks Ray for one CPU, and its worker runs numba, OpenMP, MKL and PyTorch on
    one thread (``NUMBA_NUM_THREADS=1``, ``OMP_NUM_THREADS=1``, ``MKL_NUM_THREADS=1`` in the
    job's ``runtime_env`` for the workers Ray starts, and :func:`_one_thread` in each task
    for workers that already ran), so a node runs as many tasks as it has CPUs without
    oversubscribing them (see :mod:`uav_pursuit_env.sim.parallel`).

Ctrl-C cancels the pending tasks, disconnects from (or stops the private) Ray and
re-raises ``KeyboardInterrupt``.
"""

from __future__ import annotations

import math
import socket
import sys
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

from ..sim.errors import InputError, UAVPursuitError

BACKENDS = ("local", "ray")
#: Environment of the Ray workers: one thread per task.
WORKER_ENV = {"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
              "OPENBLAS_NUM_THREADS": "1"}
#: Seconds to wait for a TCP connection to a concrete ``--address``.
CONNECT_TIMEOUT = 5.0
#: Smallest chunk of a batch-independent job (a batched rollout is cheaper per episode).
MIN_CHUNK = 8
#: Ray tasks per CPU of the cluster (so a slow chunk does not leave CPUs idle at the end).
TASKS_PER_CPU = 2


def add_backend_args(p) -> None:
    """``--backend`` and ``--address`` (module docstring)."""
    p.add_argument("--backend", choices=BACKENDS, default="local",
                   help="where the episodes run: this machine's processes ('local') or Ray tasks ('ray'; "
                        "needs the 'ray' extra); both give the same numbers for the same seeds")
    p.add_argument("--address", default=None, metavar="ADDR",
                   help="Ray cluster to use with --backend ray: HOST:PORT of `ray start --head` (or ray://HOST:PORT), "
                        "'auto' (an existing cluster) or 'local' (a private one); default: RAY_ADDRESS, else the "
                        "latest cluster started on this machine, else a private local Ray for the run")


def import_ray():
    """``ray``, or an :class:`InputError` naming the extra."""
    try:
        import ray
    except ImportError:
        raise InputError("--backend ray needs Ray: install uav-pursuit[ray] (pip install 'uav-pursuit[ray]')") from None
    return ray


def _ray_would_use(address: str | None) -> tuple[str | None, str]:
    """What :func:`ray.init` would connect to for ``address`` (``None``: start a private
    local Ray) and where that came from: ``--address``, ``RAY_ADDRESS``, or, for ``None`` and
    ``auto``, the latest cluster of ``ray start`` on this machine (Ray's own lookup; ``auto``
    also takes any running Ray). :class:`InputError` for ``auto`` with no cluster."""
    import os

    if address == "local":
        return None, "--address"
    env = os.environ.get("RAY_ADDRESS", "").strip() or None
    if address is not None and address != "auto":
        return address, "--address"
    if env is not None:
        return (None if env == "local" else env), "RAY_ADDRESS"
    try:
        from ray._private import services

        found = services.get_ray_address_from_environment(address, None)
    except ConnectionError:
        raise InputError("--address auto: no running Ray cluster found on this machine (start one with "
                         "`ray start --head`, or give HOST:PORT)") from None
    except Exception:  # noqa: BLE001 - Ray's private lookup changed: leave it to ray.init
        return None, "--address"
    return (None if found in (None, "auto", "local") else str(found)), "the latest `ray start` cluster"


def check_address(address: str | None) -> None:
    """Fail fast, before anything is written, on the cluster :func:`ray.init` would connect
    to (``address``, else ``RAY_ADDRESS``, else the latest ``ray start`` cluster on this
    machine; :func:`_ray_would_use`): a malformed address, or a ``HOST:PORT`` (or
    ``ray://HOST:PORT``) where nothing listens (a plain TCP connection with a
    :data:`CONNECT_TIMEOUT` timeout; ray.init would retry it for minutes)."""
    if address is not None and (not isinstance(address, str) or len(address) > 300 or not address.isprintable()):
        raise InputError(f"--address {str(address)[:60]!r}: expected HOST:PORT, ray://HOST:PORT, 'auto' or 'local'")
    target, what = _ray_would_use(address)
    if target is None:
        return
    if len(target) > 300 or not target.isprintable():
        raise InputError(f"{what} {target[:60]!r}: expected HOST:PORT, ray://HOST:PORT, 'auto' or 'local'")
    text = target[len("ray://"):] if target.startswith("ray://") else target
    host, sep, port = text.rpartition(":")
    host = host.strip("[]")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise InputError(f"{what} {target!r}: expected HOST:PORT (e.g. 10.0.0.1:6379), ray://HOST:PORT, "
                         "'auto' or 'local'")
    try:
        with socket.create_connection((host, int(port)), timeout=CONNECT_TIMEOUT):
            pass
    except (OSError, UnicodeError, ValueError) as exc:  # refused, unreachable, a host name that cannot resolve
        raise InputError(f"cannot reach a Ray cluster at {target} ({what}): {getattr(exc, 'strerror', None) or exc} "
                         "(is `ray start --head` running there, and the port open?)") from None
    if not target.startswith("ray://"):
        _check_gcs(target, what)


def _check_gcs(target: str, what: str) -> None:
    """Ask what listens at ``target`` for its Ray cluster id (the GCS call :func:`ray.init`
    makes first), with a :data:`CONNECT_TIMEOUT` deadline: a port that accepts connections
    but is not a Ray GCS (another server, a proxy) is an :class:`InputError` now, where
    ray.init would retry it for about 25 s and print a warning a second. A Ray GCS answers
    (with token authentication on, "unauthenticated": ray.init then handles the token).
    Skipped without grpc and for a TLS cluster (``RAY_USE_TLS``)."""
    import os

    if os.environ.get("RAY_USE_TLS", "").strip().lower() in ("1", "true", "yes"):
        return
    try:
        import grpc
        from ray.core.generated import gcs_service_pb2, gcs_service_pb2_grpc
    except Exception:  # noqa: BLE001 - no grpc or Ray's generated stubs moved: leave it to ray.init
        return
    channel = grpc.insecure_channel(target)
    try:
        gcs_service_pb2_grpc.NodeInfoGcsServiceStub(channel).GetClusterId(
            gcs_service_pb2.GetClusterIdRequest(), timeout=CONNECT_TIMEOUT)
    except grpc.RpcError as exc:
        code = exc.code() if hasattr(exc, "code") else None
        if code in (grpc.StatusCode.UNIMPLEMENTED, grpc.StatusCode.UNAVAILABLE, grpc.StatusCode.DEADLINE_EXCEEDED):
            detail = " ".join(str(exc.details() if hasattr(exc, "details") else exc).split())[:160]
            raise InputError(f"{target} ({what}) accepts connections but does not answer as a Ray cluster "
                             f"({code.name.lower()}: {detail}); is it the head node's GCS port "
                             "(`ray start --head --port`)?") from None
    finally:
        channel.close()


class RayBackend:
    """A connection to Ray for :meth:`map` (use :func:`ray_backend`)."""

    name = "ray"

    def __init__(self, ray, owned: bool):
        self.ray = ray
        self.owned = owned  # this object started or connected Ray, so it shuts it down

    def cpus(self) -> int:
        return max(1, int(self.ray.cluster_resources().get("CPU", 1)))

    def map(self, fn: Callable[[Any], Any], tasks: Sequence[Any], desc: str = "tasks", unit: str = "task",
            weights: Sequence[float] | None = None, progress: bool = True) -> list[Any]:
        """``[fn(t) for t in tasks]``, each as a Ray task on one CPU, in task order.

        ``fn`` must be a module-level function (Ray sends it by reference). ``progress``: on a
        terminal a tqdm bar advancing by ``weights[k]`` (default 1) as task ``k`` ends;
        otherwise one summary line on stderr. An exception in a task is re-raised here
        (the other tasks are cancelled)."""
        ray = self.ray
        tasks = list(tasks)
        w = [1.0] * len(tasks) if weights is None else [float(x) for x in weights]
        remote = ray.remote(num_cpus=1, max_retries=0)(_run_task)
        refs = [remote.remote(fn, t) for t in tasks]
        index = {r.hex(): k for k, r in enumerate(refs)}
        from .progress import Progress

        bar = Progress(sum(w), desc, f"{unit}s", enabled=progress)
        pending = list(refs)
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1, timeout=1.0)
                for r in done:
                    ray.get(r)  # raise a task's error now
                    bar.advance(w[index[r.hex()]])
            out = ray.get(refs)
        except ray.exceptions.RayTaskError as exc:
            _cancel(ray, pending)
            cause = getattr(exc, "cause", None)
            if isinstance(cause, UAVPursuitError | OSError):  # bad input met on a worker: the one-line error
                raise cause from None
            raise
        except BaseException:
            _cancel(ray, pending)
            raise
        finally:
            bar.close()
        return out


def _cancel(ray, refs) -> None:
    for r in refs:
        try:
            ray.cancel(r, force=True)
        except Exception:  # noqa: BLE001 - best effort while unwinding
            pass


def _one_thread() -> None:
    """One numba (and, if loaded, PyTorch) thread in this worker."""
    import numba

    if numba.get_num_threads() > 1:
        numba.set_num_threads(1)
    torch = sys.modules.get("torch")
    if torch is not None and torch.get_num_threads() > 1:
        torch.set_num_threads(1)


def _run_task(fn, task):
    _one_thread()
    out = fn(task)
    _one_thread()  # fn may have imported torch
    return out


def _chain(exc: BaseException | None):
    while exc is not None:
        yield exc
        exc = exc.__cause__ or exc.__context__


@contextmanager
def ray_backend(address: str | None = None, num_cpus: int | None = None) -> Iterator[RayBackend]:
    """Ray for the ``with`` block. Reuses a connection this process already has; otherwise
    connects (or starts a local Ray, see the module docstring) and shuts it down at the end,
    also after Ctrl-C. ``num_cpus`` applies only when a local Ray is started."""
    ray = import_ray()
    check_address(address)
    owned = not ray.is_initialized()
    if owned:
        import logging

        kw: dict[str, Any] = {"runtime_env": {"env_vars": dict(WORKER_ENV)}, "logging_level": logging.WARNING,
                              "log_to_driver": True}
        if address == "local":
            kw.update(include_dashboard=False, num_cpus=num_cpus)
        try:
            ray.init(address=address, **kw)
        except (ConnectionError, ValueError, RuntimeError) as exc:
            hint = ""
            if any(type(e).__name__ == "AuthenticationError" for e in _chain(exc)):
                hint = (" (the cluster uses token authentication: set RAY_AUTH_MODE=token here, with the cluster's "
                        "token in ~/.ray/auth_token or RAY_AUTH_TOKEN)")
            raise InputError(f"cannot connect to Ray at {address or 'the default address'}: {exc}{hint}") from None
    try:
        yield RayBackend(ray, owned)
    finally:
        if owned:
            ray.shutdown()


@contextmanager
def backend_session(backend: str = "local", address: str | None = None) -> Iterator[RayBackend | None]:
    """``None`` for ``local`` (the caller's own local path), else a :class:`RayBackend`.
    Raises :class:`InputError` for an unknown backend or ``address`` without Ray."""
    if backend not in BACKENDS:
        raise InputError(f"unknown backend {backend!r}; choose from {', '.join(BACKENDS)}")
    if backend == "local":
        if address is not None:
            raise InputError("--address needs --backend ray")
        yield None
        return
    with ray_backend(address) as be:
        yield be


def chunks(seeds: Sequence[int], parts: int) -> list[list[int]]:
    """``seeds`` split into at most ``parts`` contiguous, nearly equal chunks of at least
    :data:`MIN_CHUNK` seeds (one chunk if there are fewer), in order."""
    seeds = list(seeds)
    parts = max(1, min(int(parts), len(seeds) // MIN_CHUNK or 1))
    size = math.ceil(len(seeds) / parts)
    return [seeds[i:i + size] for i in range(0, len(seeds), size)]


def parts_per_job(backend: RayBackend, jobs: int) -> int:
    """How many chunks to cut each of ``jobs`` batch-independent jobs into."""
    return max(1, math.ceil(TASKS_PER_CPU * backend.cpus() / max(1, jobs)))


def merge_results(parts: list) -> Any:
    """One :class:`~uav_pursuit_env.evaluation.rollout.RolloutResult` from the results of consecutive
    chunks of a suite (:meth:`~uav_pursuit_env.evaluation.rollout.RolloutResult.concat`): per-episode
    arrays concatenated in order, the trajectories (if recorded) of the first chunk, the
    decision time averaged over episodes."""
    from .rollout import RolloutResult

    return RolloutResult.concat(parts)


# ------------------------------------------------------------------------------ local worker processes
_STOP_SIGNALS = ("SIGINT", "SIGTERM")


def _stop_signals() -> set:
    import signal

    return {getattr(signal, name) for name in _STOP_SIGNALS if hasattr(signal, name)}


@contextmanager
def _held_stop_signals() -> Iterator[None]:
    """Hold SIGINT and SIGTERM for the block, then act on the first that arrived.

    Two layers, because a process-directed signal goes to any thread that does not block it:
    the calling thread blocks both (``pthread_sigmask``; processes forked in the block inherit
    the mask, and :func:`_worker_init` lifts it), and, in the main thread, Python-level
    handlers only record a signal, since another thread of the process (a torch or numba
    pool, an RPC thread) may receive it and Python then runs the handler in the main thread
    at once. After the block the old handlers and mask are restored and the recorded signal
    is handed to the old handler (or re-sent for the default action)."""
    import os
    import signal
    import threading

    sigs = _stop_signals()
    main = threading.current_thread() is threading.main_thread()
    held: list[int] = []
    old_handlers = {s: signal.signal(s, lambda n, _f: held.append(n)) for s in sigs} if main else {}
    old_mask = signal.pthread_sigmask(signal.SIG_BLOCK, sigs) if hasattr(signal, "pthread_sigmask") else None
    try:
        yield
    finally:
        if old_mask is not None:
            signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)  # a pending signal is recorded here
        for s, h in old_handlers.items():
            signal.signal(s, h)
        if held:
            n, h = held[0], old_handlers[held[0]]
            if callable(h):
                h(n, None)
            elif h == signal.SIG_DFL:
                os.kill(os.getpid(), n)


def _worker_init() -> None:
    """A local worker leaves Ctrl-C and SIGTERM to its parent: SIGINT is ignored (the parent
    stops the workers), SIGTERM kills it (the parent's ``terminate``). The worker was forked
    with both signals blocked (:func:`worker_pool`); they are unblocked once its handlers
    are in place, so a SIGTERM that arrived in between kills it then."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if hasattr(signal, "SIGTERM"):
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, _stop_signals())


@contextmanager
def worker_pool(workers: int) -> Iterator[Any]:
    """A ``multiprocessing`` pool of ``workers`` local processes for the block. If the block
    ends by an exception (Ctrl-C, SIGTERM raised as
    :class:`~uav_pursuit_env.evaluation.cli_args.Terminated`, an error), the workers are
    terminated at once and waited for: none outlives the command, reparented and holding the
    caller's pipes.

    That holds from the first fork on: ``Pool()`` catches only ``Exception``, so a Ctrl-C or
    SIGTERM raised while it is still starting workers would leave the ones already forked
    running. Both signals are therefore held while the pool is built and delivered once it
    exists, inside the block that terminates it (:func:`_held_stop_signals`)."""
    import multiprocessing

    pool = None
    try:
        with _held_stop_signals():
            pool = multiprocessing.get_context().Pool(int(workers), initializer=_worker_init)
        yield pool
    except BaseException:
        if pool is not None:
            pool.terminate()
            pool.join()
        raise
    pool.close()
    pool.join()
