"""Pool workers that die with their parent, and jobs that stop cleanly on SIGTERM / SIGINT.

Worker side, `die_with_parent(parent_pid)` as a pool's initializer: on Linux the kernel sends the
worker SIGKILL when its parent dies (`prctl(PR_SET_PDEATHSIG)`), kill -9 of the parent included;
a daemon thread watching the parent's pid is the fallback elsewhere (and ends a worker blocked
in a pipe write, since the write releases the GIL). Workers ignore SIGINT: a Ctrl-C reaches the
whole process group, and the parent, not each worker, decides what to keep.

Parent side, `stop_on_signals()`: inside the block SIGTERM and SIGINT raise `JobInterrupted` in
the main thread (later signals are ignored while the job cleans up). A job catches nothing: its
`finally` stops the workers (`stop_executor`, `multiprocessing.Pool.terminate`) and flushes what
finished; uncaught, `JobInterrupted` is a `SystemExit` with status 128 + signal (143, 130).
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import ctypes
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator

_PR_SET_PDEATHSIG = 1
WATCH_INTERVAL_S = 0.5


def die_with_parent(parent_pid: int | None = None, use_prctl: bool = True) -> None:
    """Make this (worker) process end when `parent_pid` (default: its parent) dies."""
    parent = os.getppid() if parent_pid is None else int(parent_pid)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if use_prctl and sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    if os.getppid() != parent:  # the parent died before the death signal was armed
        os._exit(1)
    threading.Thread(target=_watch, args=(parent,), daemon=True, name="parent-watch").start()


def _watch(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(WATCH_INTERVAL_S)
    os._exit(1)  # orphaned: nobody will read what this worker makes


class JobInterrupted(SystemExit):
    """SIGTERM / SIGINT inside `stop_on_signals`; exits with status 128 + signal number."""

    def __init__(self, signum: int) -> None:
        super().__init__(128 + signum)
        self.signum = signum
        self.signame = signal.Signals(signum).name


@contextlib.contextmanager
def stop_on_signals(signals: tuple[int, ...] = (signal.SIGTERM, signal.SIGINT)) -> Iterator[None]:
    """Turn the first of `signals` into `JobInterrupted` in the main thread; ignore the rest
    until the block ends (its clean-up runs to the end). Elsewhere than the main thread: no-op."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: object) -> None:
        for s in signals:
            signal.signal(s, signal.SIG_IGN)
        raise JobInterrupted(signum)

    old = {s: signal.signal(s, handler) for s in signals}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def stop_executor(pool: cf.ProcessPoolExecutor, timeout: float = 5.0) -> None:
    """Cancel what has not started and end the workers now (the executor has no terminate())."""
    procs = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        with contextlib.suppress(Exception):
            p.terminate()
    deadline = time.monotonic() + timeout
    for p in procs:
        with contextlib.suppress(Exception):
            p.join(max(0.0, deadline - time.monotonic()))
            if p.is_alive():
                p.kill()
                p.join(1.0)


def interrupted_message(job: str, exc: JobInterrupted, done: str) -> None:
    """The one line a stopped job prints: what was kept and how to go on."""
    print(f"{job}: stopped by {exc.signame}; {done}; rerun the same command to resume",
          file=sys.stderr, flush=True)  # fmt: skip
