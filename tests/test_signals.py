"""SIGTERM is handled like Ctrl-C by every long command: its worker processes are stopped
(none outlives it, reparented and holding the caller's pipes), it exits 143 without a
traceback, and its output folder stays marked incomplete. Real subprocesses, tiny budgets."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from uav_pursuit_env.evaluation import outputs

ROOT = Path(__file__).resolve().parents[1]
_LIVE: list[subprocess.Popen] = []


@pytest.fixture(autouse=True)
def _no_orphans():
    yield
    while _LIVE:
        p = _LIVE.pop()
        if p.poll() is None:
            p.kill()
            p.wait()


def _children(pid: int) -> list[int]:
    """The live child processes of ``pid`` (Linux /proc)."""
    kids = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            kids += [int(x) for x in (task / "children").read_text().split()]
        except OSError:
            pass
    return kids


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


class Cmd:
    def __init__(self, argv: list[str], cwd: Path):
        env = {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONUNBUFFERED": "1"}
        self.p = subprocess.Popen([sys.executable, "-m", "uav_pursuit_cli", *argv], cwd=cwd, env=env,
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        _LIVE.append(self.p)
        self.out: list[str] = []
        for stream in (self.p.stdout, self.p.stderr):
            threading.Thread(target=lambda s=stream: self.out.extend(iter(s.readline, "")), daemon=True).start()

    def wait_for(self, cond, what: str, timeout: float = 240.0) -> None:
        t0 = time.monotonic()
        while not cond():
            if self.p.poll() is not None:
                raise AssertionError(f"exited {self.p.returncode} before {what}:\n{''.join(self.out)}")
            if time.monotonic() - t0 > timeout:
                raise AssertionError(f"timeout waiting for {what}:\n{''.join(self.out)}")
            time.sleep(0.1)


def _marker(out: Path):
    try:
        return json.loads((out / outputs.MARKER).read_text())
    except (OSError, ValueError):
        return None


HP = """
algo: ppo
n_envs: 1
n_timesteps: 300000
checkpoint_freq: 0
normalize: true
policy_kwargs: {net_arch: [8]}
n_steps: 32
batch_size: 32
n_epochs: 1
env: {max_cycles: 20}
"""

#: Long runs of each long command; ``workers``: how many worker processes it starts.
LONG = {
    "sweep": (["sweep", "--runs", "400", "--alpha", "0,0.02,0.05,0.08", "--n-uavs", "2", "5", "--workers", "2"], 2),
    "tune-tracker": (["tune-tracker", "--trials", "200", "--population", "2", "--n-jobs", "2", "--train-episodes",
                      "20", "--no-certify"], 2),
    "evaluate": (["evaluate", "--episodes", "4000", "--no-certify"], 0),
    "compare": (["compare", "--episodes", "200", "--models", "", "--no-gif"], 0),
    "train": (["train", "--hyperparams", "HP", "--no-progress"], 0),
    "safety-eval": (["safety-eval", "--policy", "tracker", "--n-uavs", "2", "--episodes", "20000", "--batch", "100",
                     "--workers", "2", "--role", "validation"], 2),
}


@pytest.mark.procs
@pytest.mark.parametrize("kind", list(LONG))
def test_sigterm_stops_the_command_and_its_workers_and_leaves_the_folder_incomplete(tmp_path, kind):
    argv, workers = LONG[kind]
    if kind == "train":
        pytest.importorskip("stable_baselines3")
        (tmp_path / "hp.yaml").write_text(HP)
        argv = [a if a != "HP" else str(tmp_path / "hp.yaml") for a in argv]
    out = tmp_path / "out"
    c = Cmd([*argv, "--out", str(out)], tmp_path)
    c.wait_for(lambda: (_marker(out) or {}).get("complete") is False, "the folder to be claimed")
    if workers:
        c.wait_for(lambda: len(_children(c.p.pid)) >= workers, f"{workers} workers")
    elif kind == "train":
        c.wait_for(lambda: any("training " in ln for ln in c.out), "training to start")
    kids = _children(c.p.pid)
    c.p.send_signal(signal.SIGTERM)
    rc = c.p.wait(120)
    time.sleep(0.3)
    text = "".join(c.out)
    assert rc == 143, text
    assert "Traceback" not in text, text
    deadline = time.monotonic() + 10
    while any(_alive(k) for k in kids) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not [k for k in kids if _alive(k)], f"workers left alive: {kids}"
    assert _marker(out)["complete"] is False
    if kind == "train":
        info = json.loads((out / "train_info.json").read_text())
        assert info["segments"][-1]["status"] == "interrupted"
        assert list((out / "checkpoints").glob("ckpt_*.zip"))


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_swallowed_in_a_callback_is_quiet_and_still_stops_the_command(sig, capfd):
    """A Ctrl-C or SIGTERM whose exception Python cannot propagate (here a ``__del__``; the same
    for a ctypes callback such as numba's compiler cache) prints no "Exception ignored ...
    Traceback", and the command stops at its next progress update with 130 or 143.

    The signal is raised in the main thread itself (``signal.raise_signal``), with the signal
    unblocked there and Python's own SIGINT handler in place, as in a command's process: sent
    to the whole process (``os.kill``), it can land in another thread of a busy test worker,
    and its handler then runs later, inside whatever finaliser ``gc.collect`` happens to be
    running, which may swallow it."""
    import gc
    import threading

    from uav_pursuit_env.evaluation.cli_args import EXIT_INTERRUPTED, EXIT_TERMINATED, report_errors
    from uav_pursuit_env.evaluation.progress import Progress

    class SignalInDel:
        def __del__(self):
            signal.raise_signal(sig)  # the handler's exception is raised, and swallowed, here

    steps = []

    def run():
        with Progress(10, "work", "steps", enabled=False) as bar:
            for k in range(10):
                if k == 3:
                    SignalInDel()
                    gc.collect()
                steps.append(k)
                bar.advance()
        return 0

    old_mask = signal.pthread_sigmask(signal.SIG_UNBLOCK, {sig})
    old_int = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        before = (signal.getsignal(sig), old_mask, [t.name for t in threading.enumerate()])
        got = report_errors(run)
    finally:
        signal.signal(signal.SIGINT, old_int)
        signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)
    assert got == (EXIT_TERMINATED if sig == signal.SIGTERM else EXIT_INTERRUPTED), before
    assert steps == [0, 1, 2, 3]
    err = capfd.readouterr().err
    assert "Exception ignored" not in err and "Traceback" not in err, err


def test_a_signal_while_the_command_line_imports_is_one_line(tmp_path):
    """SIGINT or SIGTERM in the first moments of a run (the libraries still importing):
    130 or 143 and one line, never a KeyboardInterrupt traceback."""
    def importing(pid: int, lib: str) -> bool:
        try:
            return lib in Path(f"/proc/{pid}/maps").read_text()
        except OSError:
            return False

    for sig, status in ((signal.SIGINT, 130), (signal.SIGTERM, 143)):
        for lib in ("numpy", "numba"):  # the signal lands once that library is being loaded
            p = subprocess.Popen([sys.executable, "-m", "uav_pursuit_cli", "evaluate", "--episodes", "5000",
                                  "--no-certify", "--out", str(tmp_path / f"o{sig}{lib}")], cwd=tmp_path,
                                 env={**os.environ, "PYTHONPATH": str(ROOT)}, stdout=subprocess.PIPE,
                                 stderr=subprocess.PIPE, text=True)
            _LIVE.append(p)
            deadline = time.monotonic() + 60
            while not importing(p.pid, lib) and p.poll() is None and time.monotonic() < deadline:
                time.sleep(0.002)
            p.send_signal(sig)
            _, err = p.communicate(timeout=120)
            assert p.returncode in (0, status), (sig, lib, p.returncode, err[-2000:])
            assert "Traceback" not in err, err[-2000:]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_an_interrupt_python_wrapped_in_another_error_is_still_an_interrupt(sig, capsys):
    """A Ctrl-C landing in a class body's ``__set_name__`` (seen while matplotlib imports)
    reaches the command as ``RuntimeError`` caused by the ``KeyboardInterrupt``: still 130 or
    143 and one line, never a traceback."""
    from uav_pursuit_env.evaluation.cli_args import EXIT_INTERRUPTED, EXIT_TERMINATED, Terminated, report_errors

    class Hook:
        def __set_name__(self, owner, name):
            raise Terminated() if sig == signal.SIGTERM else KeyboardInterrupt()

    def run():
        type("Owner", (), {"hook": Hook()})  # Python wraps the interrupt in a RuntimeError
        return 0

    assert report_errors(run) == (EXIT_TERMINATED if sig == signal.SIGTERM else EXIT_INTERRUPTED)
    err = capsys.readouterr().err
    assert err.strip() in ("interrupted", "terminated (SIGTERM)") and "Traceback" not in err


@pytest.mark.parametrize("to", ["process", "other_thread"])
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_while_the_pool_starts_its_workers_leaves_none_running(monkeypatch, sig, to):
    """``Pool()`` catches only ``Exception``: an interrupt raised while it forks its workers
    would leave the ones already forked running. Here the signal lands right after the
    workers are forked, inside ``Pool()``; the pool must still be stopped, every worker with it,
    while the exception is still held (as a notebook or a caller that catches Ctrl-C holds it).
    ``other_thread``: the signal reaches another thread of the process (one that does not block
    it, as a torch or RPC thread may), and Python runs the handler in the main thread anyway."""
    import multiprocessing
    import multiprocessing.pool
    import threading

    idle = threading.Event()
    other = threading.Thread(target=idle.wait, daemon=True)
    other.start()

    from uav_pursuit_env.evaluation.backend import worker_pool
    from uav_pursuit_env.evaluation.cli_args import Terminated

    def stop(signum, frame):
        raise Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()

    forked: list[int] = []
    original = multiprocessing.pool.Pool._repopulate_pool

    def repopulate_then_signal(self):
        original(self)
        forked.extend(p.pid for p in self._pool)
        if to == "process":
            os.kill(os.getpid(), sig)  # delivered at once unless the pool holds it
        else:
            signal.pthread_kill(other.ident, sig)
            time.sleep(0.2)  # the handler runs in the main thread at the next bytecode

    monkeypatch.setattr(multiprocessing.pool.Pool, "_repopulate_pool", repopulate_then_signal)
    old = signal.signal(sig, stop)
    ran = False
    try:
        with pytest.raises(KeyboardInterrupt) as caught:  # its traceback keeps every frame (and pool) alive
            with worker_pool(2):
                ran = True
                time.sleep(5)  # the signal is raised before the block gets this far
    finally:
        signal.signal(sig, old)
        idle.set()
    assert len(forked) == 2
    assert not ran
    deadline = time.monotonic() + 10
    while any(_alive(p) for p in forked) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not [p for p in forked if _alive(p)], "workers left running"
    assert not multiprocessing.active_children()
    del caught
