"""Shared test hygiene: every test starts with the process's SIGINT/SIGTERM handlers and the
main thread's signal mask as the session had them.

Signal handlers and masks are process-global, and several tests exercise code that changes
them (the CLI's exit path ignores a second Ctrl-C, training and the worker pool install their
own handlers). A test that leaves one changed would make an unrelated later test in the same
xdist worker fail (a Ctrl-C swallowed by a stale recorder, say), so this fixture restores
them after each test and names the test that left them changed in a warning (pytest's
warnings summary shows it, from xdist workers too).
"""

from __future__ import annotations

import signal
import threading
import warnings

import pytest

_SIGNALS = tuple(s for s in (getattr(signal, "SIGINT", None), getattr(signal, "SIGTERM", None)) if s is not None)


@pytest.fixture(autouse=True)
def _restore_stop_signals(request):
    if threading.current_thread() is not threading.main_thread():  # pragma: no cover - pytest runs tests there
        yield
        return
    handlers = {s: signal.getsignal(s) for s in _SIGNALS}
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, ()) if hasattr(signal, "pthread_sigmask") else None
    yield
    changed = [signal.Signals(s).name for s, h in handlers.items() if signal.getsignal(s) is not h]
    for s, h in handlers.items():
        if h is not None:
            signal.signal(s, h)
    if mask is not None and signal.pthread_sigmask(signal.SIG_BLOCK, ()) != mask:
        changed.append("signal mask")
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
    if changed:
        warnings.warn(f"{request.node.nodeid} left {', '.join(changed)} changed; restored", stacklevel=1)
