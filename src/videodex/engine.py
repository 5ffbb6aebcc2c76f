"""How work runs in parallel: one engine for every command that maps a function over items
(`retarget`, `sim collect`, `sim eval`, `synth`, `experiment`).

    for out in run_map(process_clip, clips, cfg, workers=4, engine="local"):  # fn(item, *args)
        store(out.value) if out.ok else log(out.reason)        # as the items finish

    with Workers(4) as pool:                                   # one pool for several maps
        for out in pool.map(run_expert, batch, ordered=True): ...

Engines (`Engine`; `--engine` and `--workers` mean the same in every command):
- local: `workers` processes on this machine (None: one per core); a map of one item, or
  workers <= 1, runs in this process, no pool. Workers are spawned, not forked (MediaPipe's,
  torch's and GL's threads do not survive a fork), so a script that maps with workers > 1 needs
  the usual `if __name__ == "__main__":` guard.
- ray: Ray tasks, at most `workers` at once (None: as many as the cluster takes), on the cluster
  at RAY_ADDRESS (or `address`), else on a local instance of `workers` CPUs (`init_ray`).

What every map does the same way:
- seeds: the engine draws no random number; an item carries its own seed, so results do not
  depend on the engine, the worker count or the order items finish in. A caller that stores
  results in item order asks for `ordered=True`.
- threads: a worker (a pool process or a Ray task) runs on one BLAS / OpenMP, torch and OpenCV
  thread (`one_thread_each`): the pool, not the libraries, uses the cores. An item run in this
  process keeps this process's settings; a function whose numbers depend on them pins its own
  threads (`one_thread`; `process_clip`, `SimEnv`), so that a 2-thread BLAS summing in another
  order cannot make `--workers 1` differ from `--workers 2`.
- results come as they finish (callers checkpoint as they go); `progress(done, total)` after
  each.
- failures: an item that raises, or whose worker dies, becomes an `Outcome` with the error and a
  `reason` naming the item; the other items go on. A caller that stops on one calls
  `Outcome.get()`, which re-raises it.
- stopping: a map left early (an error, a signal, `close()`) ends the workers at once and drops
  what has not started; a map run to its end leaves them to the next map, and the pool's end
  waits for them.

Pool workers die with their parent, kill -9 included (`die_with_parent`: `PR_SET_PDEATHSIG` on
Linux, a thread watching the parent's pid elsewhere) and ignore SIGINT: a Ctrl-C reaches the
whole process group, and the parent, not each worker, decides what to keep. Inside
`stop_on_signals` SIGTERM / SIGINT raise `JobInterrupted` in the main thread (later signals are
ignored while the job cleans up): a job catches nothing, its `finally` stops the workers and
publishes what finished, `interrupted_message` says what was kept, and, uncaught, the
`SystemExit` exits with status 128 + signal (143, 130). A signal that arrives inside
`signals_held` (a store's flush) is raised when that block ends, not in its middle: an
exception at an arbitrary point of a flush could undo a shard the index already lists.

Ray is set up one way for every command: joined at an address (or `RAY_ADDRESS`), else a local
instance with its session files in a temp dir of our own and auth off (a local instance needs
none). An address that does not answer is refused in one line before Ray is asked to connect
(Ray itself would wait about a minute).
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import ctypes
import dataclasses
import enum
import importlib.util
import multiprocessing
import os
import signal
import socket
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

from videodex.errors import VideodexError

# One thread per library in a worker, set before a worker's libraries load (OpenBLAS, MKL and
# torch read these at start; LP: Mesa's llvmpipe renderer)
THREAD_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
              "LP_NUM_THREADS": "1"}  # fmt: skip
WATCH_INTERVAL_S = 0.5
_PR_SET_PDEATHSIG = 1


class Engine(enum.StrEnum):
    """Where a map's items run."""

    LOCAL = "local"  # processes on this machine (one worker: this process)
    RAY = "ray"  # Ray tasks (a cluster, or a local Ray instance)


class EngineError(VideodexError, ValueError):
    """An engine that cannot run here: an unknown name, or Ray without the `ray` package."""


class ClusterError(EngineError):
    """Ray is missing, or the cluster address does not answer."""


RAY_MISSING = (
    "engine 'ray' needs the `ray` package, which is not installed here (pip install "
    "'ray[default]'); use engine 'local' (--engine local: processes on this machine)"
)


def check_engine(engine: Engine | str) -> Engine:
    """`engine` as an Engine, checked before any work: an unknown name, or ray where the package
    is missing, raises EngineError in one line."""
    try:
        engine = Engine(engine)
    except ValueError:
        raise EngineError(f"engine {str(engine)!r}: not one of {' | '.join(Engine)}") from None
    if engine is Engine.RAY and importlib.util.find_spec("ray") is None:
        raise ClusterError(RAY_MISSING)
    return engine


def pool_size(workers: int | None, n_items: int) -> int:
    """Processes a local map of `n_items` on `workers` (None: one per core) uses; <= 1: none,
    the items run in this process."""
    return min((os.cpu_count() or 1) if workers is None else int(workers), n_items)


# ------------------------------------------------------------------------------- outcomes
@dataclasses.dataclass
class Outcome:
    """One item's end: `value`, what fn returned, or `error`, what it raised (or why its worker
    died). index: the item's place in the map's items; name: the item in messages."""

    index: int
    item: Any
    value: Any = None
    error: BaseException | None = None
    name: str = ""
    where: str = ""  # "" (this process), "worker" or "ray task"

    @property
    def ok(self) -> bool:
        return self.error is None

    @property
    def reason(self) -> str:
        """'<item>: [worker |ray task ]failed (<Type>: <message>)'; '' when ok."""
        if self.error is None:
            return ""
        e, where = self.error, f"{self.where} " if self.where else ""
        return f"{self.name}: {where}failed ({type(e).__name__}: {e})"

    def get(self) -> Any:
        """The value; a failed item's error raised again (for a caller that stops on one)."""
        if self.error is not None:
            raise self.error
        return self.value


# --------------------------------------------------------------------------------- maps
class Workers:
    """A pool for one or more maps (module docstring): `workers` local processes, made at the
    first map that needs them, or Ray tasks. Use it as a context manager: leaving the block with
    an error ends the workers at once, a clean exit waits for them.

    workers: local processes (None: one per core; <= 1: this process); for ray, the tasks at
    once (None: no limit). ray_cpus: the CPUs of a local Ray instance (default `workers`).
    one_thread: workers run on one BLAS / torch / OpenCV thread (`one_thread_each`).
    ray_options: of `ray.remote` (num_cpus, num_gpus, memory, max_retries; num_cpus 1 unless
    given)."""

    def __init__(
        self,
        workers: int | None = 1,
        engine: Engine | str = Engine.LOCAL,
        *,
        address: str | None = None,
        ray_cpus: int | None = None,
        one_thread: bool = True,
        ray_options: dict[str, Any] | None = None,
    ) -> None:
        self.engine = check_engine(engine)
        self.workers = None if workers is None else int(workers)
        self.address = address
        self.ray_cpus = self.workers if ray_cpus is None else ray_cpus
        self.one_thread = one_thread
        self.ray_options = {"num_cpus": 1, **(ray_options or {})}
        self._pool: cf.ProcessPoolExecutor | None = None

    def __enter__(self) -> Workers:
        return self

    def __exit__(self, exc_type: Any, *exc: Any) -> None:
        self.close(abort=exc_type is not None)

    def close(self, abort: bool = False) -> None:
        """End the local workers: at once (`abort`: what has not started is dropped), else
        after what they run."""
        pool, self._pool = self._pool, None
        if pool is None:
            return
        if abort:
            stop_executor(pool)
        else:
            pool.shutdown(wait=True)

    def map(
        self,
        fn: Callable[..., Any],
        items: Iterable[Any],
        *args: Any,
        ordered: bool = False,
        name: Callable[[Any], str] | None = None,
        progress: Callable[[int, int], None] | None = None,
    ) -> Iterator[Outcome]:
        """`fn(item, *args)` for every item: an Outcome each, as they finish (`ordered`: in the
        items' order). `fn` and `args` must pickle (a module-level function); name(item): the
        item in a failure's reason (default "item <index>"). Leaving the loop early (an error,
        a signal, `close()` of this iterator) ends the workers at once."""
        items = list(items)
        if self.engine is Engine.RAY:
            outs = self._ray_map(fn, items, args, ordered)
        elif self._pool is None and pool_size(self.workers, len(items)) <= 1:
            outs = _in_process(fn, items, args)
        else:
            outs = self._local_map(fn, items, args, ordered)
        try:
            for done, out in enumerate(outs, start=1):
                out.name = name(out.item) if name is not None else f"item {out.index}"
                if progress is not None:
                    progress(done, len(items))
                yield out
        finally:
            outs.close()  # left early: the engine's own clean-up (workers ended, tasks cancelled)

    def _local_map(self, fn, items: list, args: tuple, ordered: bool) -> Iterator[Outcome]:
        if self._pool is None:
            self._pool = cf.ProcessPoolExecutor(
                pool_size(self.workers, len(items)),
                mp_context=multiprocessing.get_context("spawn"),
                initializer=_start_worker,
                initargs=(os.getpid(), self.one_thread),
            )
        pool = self._pool
        try:
            futures = []
            # the submits spawn the workers: the thread settings are in place before anything loads
            with _environment(THREAD_ENV if self.one_thread else {}):
                for item in items:
                    try:
                        futures.append(pool.submit(_call, fn, self.one_thread, item, *args))
                    except cf.BrokenExecutor as e:  # a worker died: the pool takes no more
                        futures.append(_failed(e))
            index = {f: i for i, f in enumerate(futures)}
            for f in futures if ordered else cf.as_completed(futures):
                i = index[f]
                try:
                    yield Outcome(i, items[i], f.result(), where="worker")
                except Exception as e:  # it raised, or its worker died (out of memory, segfault)
                    yield Outcome(i, items[i], error=e, where="worker")
        except BaseException:  # left early (a signal, the caller's error, close()): no item is
            self.close(abort=True)  # worth waiting for
            raise

    def _ray_map(self, fn, items: list, args: tuple, ordered: bool) -> Iterator[Outcome]:
        if not items:
            return
        ray = init_ray(self.address, self.ray_cpus)
        task = ray.remote(**self.ray_options)(_call)
        shared = [ray.put(a) for a in args]  # sent once, not with every task
        limit = len(items) if self.workers is None else max(1, self.workers)
        pending: dict[Any, int] = {}
        early: dict[int, Outcome] = {}  # ordered: finished before an earlier item
        submitted = delivered = 0
        try:
            while pending or submitted < len(items):
                while submitted < len(items) and len(pending) < limit:
                    ref = task.remote(fn, self.one_thread, items[submitted], *shared)
                    pending[ref] = submitted
                    submitted += 1
                ready, _ = ray.wait(list(pending), num_returns=1)
                i = pending.pop(ready[0])
                try:
                    out = Outcome(i, items[i], ray.get(ready[0]), where="ray task")
                except Exception as e:  # it raised (RayTaskError: its cause), or its worker died
                    cause = getattr(e, "cause", None)
                    err = cause if isinstance(cause, BaseException) else e
                    out = Outcome(i, items[i], error=err, where="ray task")
                if not ordered:
                    yield out
                    continue
                early[i] = out
                while delivered in early:
                    yield early.pop(delivered)
                    delivered += 1
        except BaseException:
            for ref in pending:  # left early: what has not finished is not wanted
                with contextlib.suppress(Exception):
                    ray.cancel(ref)
            raise


def run_map(
    fn: Callable[..., Any],
    items: Sequence[Any],
    *args: Any,
    workers: int | None = 1,
    engine: Engine | str = Engine.LOCAL,
    ordered: bool = False,
    name: Callable[[Any], str] | None = None,
    progress: Callable[[int, int], None] | None = None,
    address: str | None = None,
    one_thread: bool = True,
) -> Iterator[Outcome]:
    """One map on a pool of its own (`Workers.map`; the pool ends with the map)."""
    with Workers(workers, engine, address=address, one_thread=one_thread) as pool:
        yield from pool.map(fn, items, *args, ordered=ordered, name=name, progress=progress)


def _in_process(fn, items: list, args: tuple) -> Iterator[Outcome]:
    for i, item in enumerate(items):
        try:
            value = fn(item, *args)
        except Exception as e:
            yield Outcome(i, item, error=e)
        else:
            yield Outcome(i, item, value)


def _failed(e: BaseException) -> cf.Future:
    f: cf.Future = cf.Future()
    f.set_exception(e)
    return f


@contextlib.contextmanager
def _environment(values: dict[str, str]) -> Iterator[None]:
    """`values` in os.environ for the block (what the workers spawned in it inherit)."""
    old = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


# --------------------------------------------------------------------------- worker side
def _start_worker(parent_pid: int, one_thread: bool) -> None:
    """A pool process's initializer: die with the job; one thread per library."""
    die_with_parent(parent_pid)
    if one_thread:
        os.environ.update(THREAD_ENV)


def _call(fn: Callable[..., Any], one_thread: bool, item: Any, *args: Any) -> Any:
    """One item in a worker (pool process or Ray task)."""
    if one_thread:
        one_thread_each()
    return fn(item, *args)


def one_thread_each() -> None:
    """Put this process's BLAS / OpenMP pools, and torch and OpenCV where loaded, on one thread
    (a worker's: the pool uses the cores). Libraries loaded later read THREAD_ENV; called again,
    it redoes the work (ms) only if modules were imported since, a new thread pool maybe."""
    global _PINNED_AT
    if len(sys.modules) == _PINNED_AT:
        return
    from threadpoolctl import threadpool_limits

    os.environ.update(THREAD_ENV)
    threadpool_limits(1)
    if (torch := sys.modules.get("torch")) is not None:
        torch.set_num_threads(1)
    if (cv2 := sys.modules.get("cv2")) is not None:
        cv2.setNumThreads(1)
    _PINNED_AT = len(sys.modules)


_PINNED_AT = -1  # len(sys.modules) when one_thread_each last ran


@contextlib.contextmanager
def one_thread() -> Iterator[None]:
    """The block on one BLAS / OpenMP, torch and OpenCV thread (those loaded), as in a worker,
    then this process's settings again: for a mapped function whose numbers depend on them, so
    that it gives in this process what it gives in a worker."""
    from threadpoolctl import threadpool_limits

    torch, cv2 = sys.modules.get("torch"), sys.modules.get("cv2")
    old_torch = None if torch is None else torch.get_num_threads()
    old_cv = None if cv2 is None else cv2.getNumThreads()
    try:
        with threadpool_limits(1):
            if torch is not None:
                torch.set_num_threads(1)
            if cv2 is not None:
                cv2.setNumThreads(1)
            yield
    finally:
        if old_torch is not None:
            torch.set_num_threads(old_torch)
        if old_cv is not None:
            cv2.setNumThreads(old_cv)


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
    os._exit(1)  # orphaned: nobody will read what this worker makes (and a blocked pipe write
    # releases the GIL, so this also ends a worker stuck writing to a dead parent)


# ---------------------------------------------------------------------------- parent side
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
        if _HELD.depth:  # inside signals_held: raised when that block ends
            _HELD.pending = signum
            return
        raise JobInterrupted(signum)

    old = {s: signal.signal(s, handler) for s in signals}
    try:
        yield
    finally:
        _HELD.pending = None
        for s, h in old.items():
            signal.signal(s, h)


@dataclasses.dataclass
class _Held:
    depth: int = 0
    pending: int | None = None


_HELD = _Held()


@contextlib.contextmanager
def signals_held() -> Iterator[None]:
    """A block that a stop signal must not cut in half (a store's flush): inside
    `stop_on_signals`, a signal that arrives during it raises `JobInterrupted` when it ends. If
    the block raised, its error goes on as it is and the signal stays pending for the next held
    block's end (a job that caught the error must still stop). Nests; no-op off the main
    thread."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _HELD.depth += 1
    try:
        yield
    finally:
        _HELD.depth -= 1
    if not _HELD.depth and _HELD.pending is not None:
        signum, _HELD.pending = _HELD.pending, None
        raise JobInterrupted(signum)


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


# ----------------------------------------------------------------------------------- ray
def check_address(address: str, timeout_s: float = 2.0) -> None:
    """Refuse an address that does not answer: "host:port" must accept a TCP connection
    ("auto" and "ray://" client addresses are left to Ray)."""
    if address == "auto":
        return
    hostport = address.removeprefix("ray://")
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit():
        raise ClusterError(f"--address {address!r}: expected HOST:PORT (e.g. 10.0.0.5:6379)")
    try:
        with socket.create_connection((host or "127.0.0.1", int(port)), timeout=timeout_s):
            pass
    except OSError as e:
        raise ClusterError(
            f"--address {address}: no Ray cluster answers there ({e.strerror or e}); start one "
            "with `ray start --head` or leave --address out for a local instance"
        ) from e


def init_ray(address: str | None, num_cpus: int | None) -> Any:
    """Ray, initialised: joined at `address` / RAY_ADDRESS, else a local instance of
    `num_cpus` CPUs (None: all cores)."""
    try:
        import ray
    except ImportError as e:  # pragma: no cover - ray is pinned
        raise ClusterError(RAY_MISSING) from e
    if ray.is_initialized():
        return ray
    address = address or os.environ.get("RAY_ADDRESS")
    os.environ.setdefault("RAY_AUTH_MODE", "disabled")
    if address:
        check_address(address)
        ray.init(address=address, log_to_driver=False, ignore_reinit_error=True)
    else:
        tmp = Path(tempfile.gettempdir()) / f"videodex-ray-{os.getuid()}"
        ray.init(num_cpus=num_cpus, ignore_reinit_error=True, log_to_driver=False,
                 include_dashboard=False, _temp_dir=str(tmp))  # fmt: skip
    return ray
