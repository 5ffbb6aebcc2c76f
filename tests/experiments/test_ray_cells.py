"""Experiment cells on Ray: the same table as the local engine, retried after a killed worker,
a stage shared by racing cells computed once, and a one-line error for a dead address."""

from __future__ import annotations

import dataclasses
import os
import socket
from pathlib import Path

import pytest

from videodex import engine
from videodex.data.trajectory import Task
from videodex.experiments import ray_cells
from videodex.experiments.cache import StageCache
from videodex.experiments.recipe import SCALES, EncoderInit, Recipe
from videodex.experiments.run import run_table
from videodex.experiments.tables import Row, Table
from videodex.policy.config import Method


@pytest.fixture(scope="module")
def local_ray():
    ray = pytest.importorskip("ray")
    ray_cells.init_ray(None, num_cpus=2)
    yield ray
    ray.shutdown()


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]  # closed once the socket is


def test_a_dead_address_is_refused_in_one_line():
    port = _closed_port()
    with pytest.raises(engine.ClusterError, match=rf"127.0.0.1:{port}: no Ray cluster") as e:
        engine.check_address(f"127.0.0.1:{port}", timeout_s=1.0)
    assert "\n" not in str(e.value)
    with pytest.raises(engine.ClusterError, match="HOST:PORT"):
        engine.check_address("nowhere")


def _die_once(marker: str, value: int) -> int:
    """Kill this worker process the first time (a lost node), answer the second."""
    if not Path(marker).exists():
        Path(marker).write_text("killed once")
        os._exit(1)
    return value * 10


def _boom(value: int) -> int:
    raise ValueError(f"cell {value} is bad")


@pytest.mark.slow
def test_a_killed_worker_is_retried_and_a_failing_cell_fails_alone(tmp_path, local_ray):
    jobs = [(str(tmp_path / f"m{i}"), i) for i in range(3)]
    got = {i: (r, e) for i, r, e in ray_cells.map_cells(_die_once, jobs, max_retries=2)}
    assert {i: r for i, (r, _) in got.items()} == {0: 0, 1: 10, 2: 20}
    assert all(e is None for _, e in got.values())
    got = list(ray_cells.map_cells(_boom, [(1,)], max_retries=0))
    assert got[0][1] is None and isinstance(got[0][2], ValueError) and "cell 1" in str(got[0][2])


def _shared_stage(root: str, marker_dir: str) -> str:
    def make(out: Path) -> dict:
        (Path(marker_dir) / f"computed-{os.getpid()}").write_text("x")
        return {}

    return str(StageCache(root).run("robot-first", {"shared": 1}, make))


@pytest.mark.slow
def test_cells_racing_for_one_stage_compute_it_once(tmp_path, local_ray):
    marks = tmp_path / "marks"
    marks.mkdir()
    jobs = [(str(tmp_path / "cache"), str(marks))] * 4
    outs = {r for _, r, e in ray_cells.map_cells(_shared_stage, jobs) if e is None}
    assert len(outs) == 1 and len(list(marks.iterdir())) == 1


@pytest.mark.slow
def test_a_table_on_ray_equals_the_local_engine_cell_for_cell(tmp_path, local_ray):
    table = Table(
        "t", "tiny", (Task.PICK,), ("train", "test"),
        (Row("BC-NDP", Recipe(method=Method.BC_NDP, encoder_init=EncoderInit.RANDOM,
                              encoder="tiny"), {}),),
    )  # fmt: skip
    scale = dataclasses.replace(SCALES["quick"], workers=1, robot_demos=3, eval_episodes=2)
    local = run_table(table, tmp_path / "l", scale, cache_root=tmp_path / "cl", diagnose=False)
    remote = run_table(table, tmp_path / "r", scale, cache_root=tmp_path / "cr", diagnose=False,
                       engine="ray")  # fmt: skip
    assert [r.error for r in remote] == [None, None]
    strip = lambda res: {k: v for k, v in res.items() if k != "eval_dirs"}  # noqa: E731
    assert [strip(r.result) for r in remote] == [strip(r.result) for r in local]
