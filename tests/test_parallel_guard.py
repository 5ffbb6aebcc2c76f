"""Pool workers die with their parent (kill -9 included); a job's SIGTERM becomes exit 143
(`videodex.engine`)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from proctree import alive, wait_gone

_PARENT = """
import concurrent.futures as cf, multiprocessing as mp, os, sys, time
from videodex.engine import die_with_parent
if __name__ == "__main__":
    pool = cf.ProcessPoolExecutor(2, mp_context=mp.get_context("spawn"),
                                  initializer=die_with_parent, initargs=(os.getpid(), {prctl}))
    futs = [pool.submit(time.sleep, 600) for _ in range(2)]
    while len(pool._processes) < 2 or not all(f.running() for f in futs):
        time.sleep(0.05)
    print(" ".join(map(str, pool._processes)), flush=True)
    time.sleep(600)
"""


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
@pytest.mark.parametrize(
    "sig,prctl",
    [(signal.SIGKILL, True), (signal.SIGTERM, True), (signal.SIGKILL, False)],
    ids=["kill-9", "sigterm", "kill-9-watcher-only"],
)
def test_workers_die_with_their_parent(sig, prctl):
    proc = subprocess.Popen([sys.executable, "-c", _PARENT.format(prctl=prctl)],
                            stdout=subprocess.PIPE, text=True)  # fmt: skip
    try:
        workers = [int(p) for p in proc.stdout.readline().split()]
        assert len(workers) == 2 and all(alive(p) for p in workers)
        proc.send_signal(sig)
        proc.wait(10)
        assert wait_gone(workers, 5.0) == [], "workers outlived their parent"
    finally:
        proc.kill()
        proc.wait()
        for p in workers if "workers" in locals() else []:
            if alive(p):  # a failed run must not leave them behind
                os.kill(p, signal.SIGKILL)


def test_stop_on_signals_exits_143_after_cleanup():
    code = (
        "import time\n"
        "from videodex.engine import stop_on_signals\n"
        "with stop_on_signals():\n"
        "    try:\n"
        "        print('ready', flush=True); time.sleep(30)\n"
        "    finally:\n"
        "        print('flushed', flush=True)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "ready"
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(10) == 143
    assert proc.stdout.read().strip() == "flushed"
