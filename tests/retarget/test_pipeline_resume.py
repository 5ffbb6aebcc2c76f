"""The batch job is crash-safe and engine-independent: kill -9 + rerun == one uninterrupted run,
and the local process pool gives the same episodes as the in-process run."""

import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from proctree import alive, children
from videodex.data.store import TrajectoryStore
from videodex.retarget.pipeline import LOG_FILE, retarget
from videodex.retarget.pipeline_clip import ClipPipelineConfig
from videodex.retarget.wrist import WristConfig
from videodex.synth.epic_demo import make_demo_corpus

N_CLIPS = 8
FAST = ClipPipelineConfig(
    detector="synthetic", camera="static", gravity="random", wrist=WristConfig(anchor="paper-fit")
)


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    return make_demo_corpus(tmp_path_factory.mktemp("c"), n_clips=N_CLIPS, seed=2, fps=15,
                            action_s=1.5, pre_roll_s=0.5)  # fmt: skip


@pytest.fixture(scope="module")
def reference(corpus, tmp_path_factory):
    out = tmp_path_factory.mktemp("ref") / "ds"
    s = retarget(corpus.videos, corpus.annotations, "pick", "leap", out, workers=1, config=FAST,
                 progress=False, report=False)  # fmt: skip
    assert s.ok == N_CLIPS, s
    return out


def episodes(path) -> dict[str, dict]:
    store = TrajectoryStore(path)
    ids = store.episode_ids
    assert len(ids) == len(set(ids)), "duplicate episodes"
    out = {}
    for i, e in enumerate(ids):
        t = store.read(i)
        out[e] = {"wrist": t.wrist, "hand": t.hand, "state": t.initial_state, "image": t.image,
                  "task": t.task, "provenance": json.dumps(t.provenance, sort_keys=True)}  # fmt: skip
    return out


def assert_same(a: dict, b: dict) -> None:
    assert sorted(a) == sorted(b)
    for e in a:
        for k in ("wrist", "hand", "state"):
            np.testing.assert_allclose(a[e][k], b[e][k], rtol=0, atol=1e-6, err_msg=f"{e} {k}")
        np.testing.assert_array_equal(a[e]["image"], b[e]["image"])
        assert a[e]["task"] == b[e]["task"] and a[e]["provenance"] == b[e]["provenance"]


def published(out) -> int:
    log = out / LOG_FILE
    if not log.exists():
        return 0
    return sum('"status": "ok"' in line for line in log.read_text().splitlines())


@pytest.mark.slow
def test_kill_9_and_rerun_equals_an_uninterrupted_run(corpus, reference, tmp_path):
    out = tmp_path / "ds"
    code = (
        "from videodex.retarget.pipeline import retarget\n"
        "from videodex.retarget.pipeline_clip import ClipPipelineConfig\n"
        "from videodex.retarget.wrist import WristConfig\n"
        "cfg = ClipPipelineConfig(detector='synthetic', camera='static', gravity='random', "
        "wrist=WristConfig(anchor='paper-fit'))\n"
        f"retarget({str(corpus.videos)!r}, {str(corpus.annotations)!r}, 'pick', 'leap', "
        f"{str(out)!r}, workers=1, config=cfg, progress=False, report=False, flush_every=1)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)  # fmt: skip
    deadline = time.monotonic() + 300
    try:
        while published(out) < 2 and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        assert proc.poll() is None, f"job ended before the kill: {proc.stderr.read()[-2000:]}"
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    partial = len(TrajectoryStore(out).episode_ids)
    assert 2 <= partial < N_CLIPS
    s = retarget(corpus.videos, corpus.annotations, "pick", "leap", out, workers=1, config=FAST,
                 progress=False, report=False)  # fmt: skip
    assert s.skipped == partial and s.processed == N_CLIPS - partial and s.ok == N_CLIPS
    assert_same(episodes(out), episodes(reference))


@pytest.mark.slow
def test_process_pool_equals_in_process_run(corpus, reference, tmp_path):
    out = tmp_path / "pool"
    s = retarget(corpus.videos, corpus.annotations, "pick", "leap", out, workers=2, config=FAST,
                 progress=False, report=False)  # fmt: skip
    assert s.ok == N_CLIPS and s.failed == 0
    assert_same(episodes(out), episodes(reference))
    # stored in clip order, not in the order the two workers finish: training reads the store
    # in its order, so a completion order would change the policies from run to run
    assert TrajectoryStore(out).episode_ids == TrajectoryStore(reference).episode_ids


@pytest.mark.slow
@pytest.mark.skipif(
    importlib.util.find_spec("ray") is None,
    reason="ray is not installed (engine='ray' raises JobError here)",
)
def test_ray_engine_equals_local(corpus, reference, tmp_path):
    out = tmp_path / "ray"
    s = retarget(corpus.videos, corpus.annotations, "pick", "leap", out, engine="ray",
                 workers=2, config=FAST, progress=False, report=False)  # fmt: skip
    assert s.ok == N_CLIPS
    assert_same(episodes(out), episodes(reference))
    assert TrajectoryStore(out).episode_ids == TrajectoryStore(reference).episode_ids


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL], ids=["sigterm", "kill-9"])
def test_a_stopped_pool_job_leaves_no_workers_and_resumes(corpus, reference, tmp_path, sig):
    """Issue 17: killing the parent of `retarget --workers 2` left its workers blocked."""
    out = tmp_path / "ds"
    code = (
        "from videodex.retarget.pipeline import retarget\n"
        "from videodex.retarget.pipeline_clip import ClipPipelineConfig\n"
        "from videodex.retarget.wrist import WristConfig\n"
        "if __name__ == '__main__':\n"
        "    cfg = ClipPipelineConfig(detector='synthetic', camera='static', gravity='random', "
        "wrist=WristConfig(anchor='paper-fit'))\n"
        f"    retarget({str(corpus.videos)!r}, {str(corpus.annotations)!r}, 'pick', 'leap', "
        f"{str(out)!r}, workers=2, config=cfg, progress=False, report=False, flush_every=1)\n"
    )
    err_path = tmp_path / "stderr.txt"  # a file: leaked workers would hold a pipe open
    with open(err_path, "w") as err_file:
        proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.DEVNULL,
                                stderr=err_file)  # fmt: skip
    workers: list[int] = []
    try:
        deadline = time.monotonic() + 300
        while published(out) < 1 and proc.poll() is None and time.monotonic() < deadline:
            workers = children(proc.pid)
            time.sleep(0.02)
        workers = sorted(set(workers) | set(children(proc.pid)))
        assert proc.poll() is None, f"job ended before the signal: {err_path.read_text()}"
        proc.send_signal(sig)  # the parent only, as `kill` does: not its process group
        code_, err = proc.wait(60), err_path.read_text()
        assert code_ == (143 if sig == signal.SIGTERM else -signal.SIGKILL), err[-2000:]
        if sig == signal.SIGTERM:
            assert "stopped by SIGTERM" in err and "rerun the same command" in err
        deadline = time.monotonic() + 5
        while any(alive(p) for p in workers) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert len(workers) >= 2 and not [p for p in workers if alive(p)], "workers leaked"
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait()
        for p in workers:
            if alive(p):
                os.kill(p, signal.SIGKILL)
    partial = TrajectoryStore(out).episode_ids
    assert 1 <= len(partial) <= N_CLIPS
    if sig == signal.SIGTERM:  # every clip that finished was published before exiting
        assert len(partial) == published(out)
    s = retarget(corpus.videos, corpus.annotations, "pick", "leap", out, workers=1, config=FAST,
                 progress=False, report=False)  # fmt: skip
    assert s.ok == N_CLIPS and s.skipped == len(partial)
    assert_same(episodes(out), episodes(reference))


def test_cli_checkpoint_flags(corpus, tmp_path):
    from typer.testing import CliRunner

    from videodex.cli import app

    out = tmp_path / "ds"
    args = ["retarget", "--videos", str(corpus.videos), "--annotations", str(corpus.annotations),
            "--task", "pick", "--out", str(out), "--detector", "synthetic", "--camera", "static",
            "--gravity", "random", "--anchor", "paper-fit", "--workers", "1",
            "--limit", "2"]  # fmt: skip
    res = CliRunner().invoke(app, [*args, "--checkpoint-every", "0"])
    assert res.exit_code == 2 and "--checkpoint-every" in res.output
    res = CliRunner().invoke(app, [*args, "--checkpoint-every", "1", "--checkpoint-seconds", "5"])
    assert res.exit_code == 0, res.output
    assert len((out / LOG_FILE).read_text().splitlines()) == 2  # both clips, ok or failed
