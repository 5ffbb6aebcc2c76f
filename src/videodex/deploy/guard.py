"""The safe stop on any signal, on the loss of the operator's terminal and on a stuck tick.

While a deployment runs, `StopGuard` turns every catchable signal whose default action would end
or suspend the process into an `Interrupted` error, so that the executor's one stop path runs:
the arm to its stop state, the hand held (or relaxed on request), the recording and the report
written with the reason. `STOP_SIGNALS`:

    SIGINT (Ctrl-C)  SIGTERM (kill, systemd, timeout)  SIGHUP (terminal closed, ssh dropped)
    SIGQUIT (Ctrl-\\)  SIGPIPE (the reader of the output went away)
    SIGTSTP SIGTTIN SIGTTOU (Ctrl-Z, background terminal I/O: a suspended loop leaves a live robot)
    SIGUSR1 SIGUSR2 SIGALRM SIGXCPU SIGXFSZ SIGVTALRM SIGPROF

SIGKILL and SIGSTOP cannot be caught; SIGSEGV, SIGBUS, SIGFPE, SIGILL and SIGABRT are faults of
the interpreter itself, which no Python handler survives. SIGHUP stops a deployment even under
`nohup`: a deployment is meant to be watched (run it in tmux or screen to survive a dropped
connection).

Where a signal lands:
- outside the control loop's I/O (predicting, previewing, asking, sleeping between ticks): the
  handler raises at once;
- inside one tick's commands and reads (`with guard.io():`): it is held to the end of the
  tick (`check()`), so no packet to the arm or the hand is cut in half;
- once an `Interrupted` has been raised, or the stop has begun (`stopping()`): it is recorded
  in `received` and never raised again, so a second Ctrl-C cannot abort the stop or the report.

Terminal loss: the kernel sends SIGHUP when the controlling terminal goes. `check()` also polls
the controlling terminal (/dev/tty) and stdout / stderr where they are pipes or sockets for a
hang-up or an error, which catches an operator channel that went away without a SIGHUP.

Loop timer: `arm_timer(seconds, step)` (ITIMER_REAL, SIGALRM) raises a `LoopLateViolation` if the
tick is still running `seconds` later, even inside `io()`: a call that blocks past the limit is
abandoned so that the robot can be stopped.

Signals can only be handled in the main thread; elsewhere the guard logs a warning and does
nothing.
"""

from __future__ import annotations

import contextlib
import logging
import os
import select
import signal
import stat
import threading
import time
from collections.abc import Iterator, Sequence

from videodex.deploy.interface import DeployError
from videodex.deploy.safety import LoopLateViolation

log = logging.getLogger(__name__)

_NAMES = (
    "SIGINT",
    "SIGTERM",
    "SIGHUP",
    "SIGQUIT",
    "SIGPIPE",
    "SIGTSTP",
    "SIGTTIN",
    "SIGTTOU",
    "SIGUSR1",
    "SIGUSR2",
    "SIGALRM",
    "SIGXCPU",
    "SIGXFSZ",
    "SIGVTALRM",
    "SIGPROF",
)
STOP_SIGNALS: tuple[signal.Signals, ...] = tuple(
    getattr(signal, n) for n in _NAMES if hasattr(signal, n)
)
_HANGUP = select.POLLHUP | select.POLLERR | select.POLLNVAL


class Interrupted(DeployError):
    """The deployment was stopped from outside. signal: the signal's name (None for a lost
    terminal); exit_code: what the process should exit with (128 + the signal number)."""

    def __init__(self, reason: str, signal_name: str | None = None, exit_code: int = 129) -> None:
        super().__init__(reason)
        self.signal, self.exit_code = signal_name, exit_code


class StopGuard:
    """Signal handlers, terminal watch and loop timer for one deployment (module docstring).

    signals: the signals to handle; watch: (fd, label) pairs to poll for a hang-up, None for the
    controlling terminal and stdout / stderr where they are pipes or sockets."""

    def __init__(
        self,
        signals: Sequence[int] = STOP_SIGNALS,
        watch: Sequence[tuple[int, str]] | None = None,
    ) -> None:
        self.signals = tuple(signals)
        self.received: list[str] = []
        self.tripped = False  # an Interrupted (or the loop timer) was raised
        self.active = False
        self._watch_arg = watch
        self._io = 0
        self._stopping = False
        self._pending: BaseException | None = None
        self._old: dict[int, object] = {}
        self._opened: list[int] = []
        self._poll: select.poll | None = None
        self._labels: dict[int, str] = {}
        self._timer: tuple[int, float, float] | None = None

    # ------------------------------------------------------------------ install / remove
    def __enter__(self) -> StopGuard:
        if threading.current_thread() is not threading.main_thread():
            log.warning("StopGuard: not in the main thread; signals will not stop the robot")
            return self
        for s in dict.fromkeys((*self.signals, signal.SIGALRM)):  # SIGALRM: the loop timer
            self._old[s] = signal.signal(s, self._on_signal)
        self._poll = select.poll()
        for fd, label in self._watched():
            self._poll.register(fd, _HANGUP)
            self._labels[fd] = label
        self.active = True
        return self

    def __exit__(self, *exc) -> None:
        if not self.active:
            return
        self.disarm_timer()
        for s, old in self._old.items():
            signal.signal(s, old)
        for fd in self._opened:
            with contextlib.suppress(OSError):
                os.close(fd)
        self._old.clear()
        self._opened.clear()
        self.active = False

    def _watched(self) -> list[tuple[int, str]]:
        if self._watch_arg is not None:
            return list(self._watch_arg)
        out = []
        try:
            fd = os.open("/dev/tty", os.O_RDONLY | os.O_NOCTTY | os.O_NONBLOCK)
        except OSError:
            pass  # no controlling terminal (a service, CI): nothing to lose
        else:
            self._opened.append(fd)
            out.append((fd, "the controlling terminal"))
        for fd, name in ((1, "stdout"), (2, "stderr")):
            try:
                mode = os.fstat(fd).st_mode
            except OSError:
                continue
            if stat.S_ISFIFO(mode) or stat.S_ISSOCK(mode):
                out.append((fd, f"{name} (a pipe or socket)"))
        return out

    # ------------------------------------------------------------------ handlers
    def _on_signal(self, signum: int, frame) -> None:
        if signum == signal.SIGALRM and self._timer is not None:
            return self._on_timer()
        name = signal.Signals(signum).name
        self.received.append(name)
        if self.tripped or self._stopping or self._pending is not None:
            return
        err = Interrupted(f"stopped by {name}", name, 128 + signum)
        if self._io:
            self._pending = err
            return
        self.tripped = True
        raise err

    def _on_timer(self) -> None:
        step, limit, t0 = self._timer
        self._timer = None
        self.received.append("SIGALRM (loop timer)")
        if self.tripped or self._stopping:
            return
        self.tripped = True
        raise LoopLateViolation(
            step, "control loop", time.monotonic() - t0, limit, "s", "tick still running after"
        )

    # ------------------------------------------------------------------ the loop's side
    @contextlib.contextmanager
    def io(self) -> Iterator[None]:
        """Hold signals (not the loop timer) while one tick's commands and reads run."""
        self._io += 1
        try:
            yield
        finally:
            self._io -= 1

    def check(self) -> None:
        """Raise a held signal's Interrupted, or one for a watched terminal that hung up."""
        if self.tripped or self._stopping:
            return
        if self._pending is not None:
            err, self._pending = self._pending, None
            self.tripped = True
            raise err
        if self._poll is None or not self._labels:
            return
        for fd, ev in self._poll.poll(0):
            if ev & _HANGUP:
                self.tripped = True
                raise Interrupted(f"stopped: {self._labels.get(fd, fd)} hung up (terminal lost)")

    def arm_timer(self, seconds: float, step: int) -> None:
        """Raise LoopLateViolation if the tick `step` is still running `seconds` from now."""
        if not self.active or self._stopping:
            return
        self._timer = (step, seconds, time.monotonic())
        signal.setitimer(signal.ITIMER_REAL, seconds)

    def disarm_timer(self) -> None:
        if self.active:
            signal.setitimer(signal.ITIMER_REAL, 0.0)
        self._timer = None

    def stopping(self) -> None:
        """The stop has begun: from now on signals are recorded, never raised."""
        self._stopping = True
        if self.active:
            self.disarm_timer()
