"""The one engine every parallel command maps through (`videodex.engine`): results as items
finish (or in order), a failure record per item that raises, the same bits on 1 or 2 workers,
one pool for several maps, workers ended by an early stop or a SIGTERM of the parent, and the
ray engine giving what the local one gives."""

from __future__ import annotations

import concurrent.futures as cf
import importlib.util
import operator
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from videodex import engine
from videodex.engine import (
    ClusterError,
    EngineError,
    JobInterrupted,
    Outcome,
    Workers,
    check_engine,
    run_map,
    stop_on_signals,
)


def _tree():
    """tests/proctree, imported on use: a Ray worker imports this module without tests/ on its
    path."""
    import proctree

    return proctree


_DIV = operator.truediv  # fn(item, *args): item / args[0]


def test_every_item_ends_once_as_it_finishes_or_in_item_order():
    items = [0.4, 0.0, 0.2, 0.1]
    done = [o for o in run_map(time.sleep, items, workers=2)]
    assert sorted(o.index for o in done) == [0, 1, 2, 3] and all(o.ok for o in done)
    assert [o.item for o in sorted(done, key=lambda o: o.index)] == items
    with Workers(2) as pool:
        list(pool.map(time.sleep, [0.5, 0.5]))  # both workers up
        assert [o.index for o in pool.map(time.sleep, [3.0, 0.0])] == [1, 0]
        assert [o.index for o in pool.map(time.sleep, [1.0, 0.0], ordered=True)] == [0, 1]
    ordered = list(run_map(_DIV, [1.0, 2.0, 4.0], 8.0, workers=2, ordered=True))
    assert [o.value for o in ordered] == [0.125, 0.25, 0.5]
    assert [o.where for o in ordered] == ["worker"] * 3
    seen = []
    list(run_map(_DIV, [1.0, 2.0], 1.0, progress=lambda d, n: seen.append((d, n))))
    assert seen == [(1, 2), (2, 2)]


@pytest.mark.parametrize("workers", [1, 2], ids=["in-process", "pool"])
def test_an_item_that_raises_is_a_failure_record_and_the_others_go_on(workers):
    outs = list(run_map(_inverse, [1.0, 0.0, 2.0], workers=workers, ordered=True,
                        name=lambda x: f"divisor {x}"))  # fmt: skip
    assert [o.ok for o in outs] == [True, False, True]
    assert [o.value for o in outs if o.ok] == [1.0, 0.5]
    bad = outs[1]
    assert isinstance(bad.error, ZeroDivisionError)
    where = "worker " if workers > 1 else ""
    assert bad.reason == f"divisor 0.0: {where}failed (ZeroDivisionError: float division by zero)"
    with pytest.raises(ZeroDivisionError):
        bad.get()
    assert Outcome(0, "x", 3).reason == "" and Outcome(0, "x", 3).get() == 3


def _inverse(x: float) -> float:
    return 1.0 / x


def test_one_and_two_workers_give_the_same_bits():
    rng = np.random.default_rng(0)
    mats = [rng.normal(size=(300, 300)) for _ in range(4)]
    other = rng.normal(size=(300, 300))
    got = {w: [o.get() for o in run_map(_pinned_dot, mats, other, workers=w, ordered=True)]
           for w in (1, 2, 3)}  # fmt: skip
    for w in (2, 3):
        for a, b in zip(got[1], got[w], strict=True):
            np.testing.assert_array_equal(a, b)
    pooled = [o.get() for o in run_map(np.dot, mats, other, workers=2, ordered=True)]
    for a, b in zip(got[1], pooled, strict=True):  # a worker is on one thread by itself
        np.testing.assert_array_equal(a, b)


def _pinned_dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    with engine.one_thread():  # in this process too: the numbers of a worker
        return a @ b


def test_a_worker_runs_on_one_thread_per_library():
    mine = _threads(None)
    for out in run_map(_threads, [None, None], workers=2):
        env, blas = out.get()
        assert env == engine.THREAD_ENV
        assert blas and all(n == 1 for n in blas)
    [here] = run_map(_threads, [None], workers=1)  # in this process: its own settings
    assert here.get() == mine
    with engine.one_thread():
        assert all(n == 1 for n in _threads(None)[1])
    assert _threads(None) == mine  # restored after the block


def _threads(_item) -> tuple[dict, list[int]]:
    from threadpoolctl import threadpool_info

    env = {k: os.environ.get(k) for k in engine.THREAD_ENV}
    return env, [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]


def test_one_pool_serves_several_maps_and_a_dead_worker_fails_its_item():

    with Workers(2) as pool:
        first = {o.get() for o in pool.map(_pid, range(4))}
        second = {o.get() for o in pool.map(_pid, range(4))}
        assert first | second <= set(_tree().children(os.getpid()))
        assert os.getpid() not in first and len(first | second) <= 2
    assert not [p for p in first | second if _tree().alive(p)]
    outs = list(run_map(_exit_first, [0, 1, 2], workers=2, ordered=True))  # item 0 kills its worker
    assert isinstance(outs[0].error, cf.process.BrokenProcessPool)
    assert outs[0].reason.startswith("item 0: worker failed (BrokenProcessPool: ")
    assert len(outs) == 3  # the map ends (no hang): the items lost with the pool fail too


def _pid(_item) -> int:
    time.sleep(0.05)
    return os.getpid()


def _exit_first(i: int) -> int:
    if i == 0:
        os._exit(1)
    time.sleep(0.5)
    return i


def test_leaving_a_map_early_ends_its_workers_at_once():

    before = set(_tree().children(os.getpid()))  # multiprocessing's resource tracker, say
    t0 = time.monotonic()
    outs = run_map(time.sleep, [0.0, 60.0, 60.0, 60.0], workers=2)
    first = next(outs)
    assert first.index == 0
    kids = sorted(set(_tree().children(os.getpid())) - before)
    outs.close()
    assert time.monotonic() - t0 < 30
    deadline = time.monotonic() + 5
    while any(_tree().alive(p) for p in kids) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert kids and not [p for p in kids if _tree().alive(p)]


_JOB = """
import sys, time
from videodex.engine import JobInterrupted, interrupted_message, run_map, stop_on_signals
if __name__ == "__main__":
    done = 0
    with stop_on_signals():
        try:
            for out in run_map(time.sleep, [0.0] + [600.0] * 3, workers=2):
                done += 1
                print("running", flush=True)
        except JobInterrupted as e:
            interrupted_message("job", e, f"{done} done")
            raise
"""


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
def test_sigterm_of_the_parent_stops_the_job_143_and_leaves_no_worker(tmp_path):

    err = tmp_path / "err.txt"  # a file: leaked workers would hold a pipe open
    with open(err, "w") as f:
        proc = subprocess.Popen([sys.executable, "-c", _JOB], stdout=subprocess.PIPE,
                                stderr=f, text=True)  # fmt: skip
    workers: list[int] = []
    try:
        assert proc.stdout.readline().strip() == "running", err.read_text()
        deadline = time.monotonic() + 30
        while len(workers) < 2 and time.monotonic() < deadline:
            workers = sorted(set(workers) | set(_tree().children(proc.pid)))
            time.sleep(0.05)
        proc.send_signal(signal.SIGTERM)  # the parent only, as `kill` does
        assert proc.wait(30) == 143, err.read_text()
        assert "job: stopped by SIGTERM; 1 done; rerun" in err.read_text()
        deadline = time.monotonic() + 5
        while any(_tree().alive(p) for p in workers) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert len(workers) >= 2 and not [p for p in workers if _tree().alive(p)], "workers leaked"
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait()
        for p in workers:
            if _tree().alive(p):
                os.kill(p, signal.SIGKILL)


def test_engines_are_checked_before_any_work(monkeypatch):
    assert check_engine("local") is engine.Engine.LOCAL
    with pytest.raises(EngineError, match=r"engine 'dask': not one of local \| ray"):
        check_engine("dask")
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "ray" else real(name, *a))  # fmt: skip
    with pytest.raises(ClusterError, match=r"engine 'ray' needs the `ray` package.*not installed"):
        Workers(2, "ray")


@pytest.fixture(scope="module")
def local_ray():
    ray = pytest.importorskip("ray")
    engine.init_ray(None, 2)
    yield ray
    ray.shutdown()


@pytest.mark.slow
def test_ray_tasks_give_what_local_processes_give(local_ray):
    local = list(run_map(_inverse, [1.0, 0.0, 4.0], workers=2, ordered=True))
    ray = list(run_map(_inverse, [1.0, 0.0, 4.0], workers=2, engine="ray", ordered=True))
    assert [o.index for o in ray] == [0, 1, 2]
    assert [o.value for o in ray] == [o.value for o in local]
    assert isinstance(ray[1].error, ZeroDivisionError)
    assert ray[1].reason.startswith("item 1: ray task failed (ZeroDivisionError")
    one_at_a_time = list(run_map(_inverse, [1.0, 2.0, 4.0, 8.0], workers=1, engine="ray"))
    assert sorted(o.value for o in one_at_a_time) == [0.125, 0.25, 0.5, 1.0]


def test_every_parallel_command_has_the_same_engine_and_workers_options():
    import typer

    from videodex.cli import app

    def commands(group, path=()):
        for name, cmd in group.commands.items():
            if hasattr(cmd, "commands"):
                yield from commands(cmd, (*path, name))
            else:
                yield " ".join((*path, name)), cmd

    found = {}
    for path, cmd in commands(typer.main.get_command(app)):
        params = {p.name: p for p in cmd.params}
        if "workers" in params or "engine" in params:
            found[path] = (params["workers"].help, params["engine"].help)
    assert {"retarget", "sim collect", "sim eval", "synth", "experiment"} <= set(found)
    assert len(set(found.values())) == 1, found  # one definition (videodex.cli.common)


@pytest.mark.parametrize(
    "command", ["synth --task pick --clips 1", "sim collect --task push --n 1"]
)
def test_engine_ray_without_the_package_is_refused_in_one_line(command, tmp_path, monkeypatch):
    from typer.testing import CliRunner

    from videodex.cli import app

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "ray" else real(name, *a))  # fmt: skip
    res = CliRunner().invoke(app, [*command.split(), "--out", str(tmp_path / "o"), "--engine",
                                   "ray"])  # fmt: skip
    assert res.exit_code == 2, res.output
    [line] = [x for x in res.output.splitlines() if x.startswith("error:")]
    assert "engine 'ray' needs the `ray` package, which is not installed here" in line


def test_a_signal_inside_signals_held_is_raised_when_the_block_ends():
    """A stop signal during a held block (a store's flush) lets the block finish, then raises
    JobInterrupted; outside one it raises at once; held blocks nest."""
    from videodex.engine import signals_held

    steps = []
    with pytest.raises(JobInterrupted) as info, stop_on_signals():
        with signals_held():
            with signals_held():
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(0.05)  # the handler has run by now
                steps.append("inner end")
            steps.append("outer end")
        steps.append("after")  # not reached: raised as the outer block ended
    assert steps == ["inner end", "outer end"] and info.value.code == 143
    with pytest.raises(JobInterrupted), stop_on_signals():
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)
        steps.append("unheld")  # not reached
    assert "unheld" not in steps
    with signals_held():  # outside stop_on_signals: nothing held, nothing raised
        pass
