"""`retarget` gives bit-identical episodes whatever the worker count or the caller's BLAS
threads (issue 17, item 5: `--workers 2` and `--workers 1` differed by 1.2e-7)."""

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from videodex.data.store import TrajectoryStore
from videodex.retarget.pipeline import retarget, select_clips
from videodex.retarget.pipeline_clip import ClipPipelineConfig, process_clip
from videodex.retarget.wrist import WristConfig

# the synthetic detector, vanishing-point gravity and odometry: BLAS-heavy, fast
CFG = ClipPipelineConfig(
    detector="synthetic", wrist=WristConfig(anchor="paper-fit", scale_method="fixed")
)


def test_a_clip_does_not_depend_on_the_callers_blas_threads(short_corpus):
    clip = select_clips(short_corpus.videos, short_corpus.annotations, "pick")[0]
    out = []
    for n in (1, 2):  # a 2-thread OpenBLAS sums in another order: 6e-8 apart before the fix
        with threadpool_limits(limits=n):
            res = process_clip(clip, CFG)
        assert res.ok, res.message
        out.append(res.trajectory)
    np.testing.assert_array_equal(out[0].wrist, out[1].wrist)
    np.testing.assert_array_equal(out[0].hand, out[1].hand)


@pytest.mark.slow
def test_one_and_two_workers_give_the_same_bits(short_corpus, tmp_path):
    c = short_corpus
    stores = {}
    for w in (1, 2):
        out = tmp_path / f"w{w}"
        s = retarget(c.videos, c.annotations, "pick", "leap", out, workers=w, config=CFG,
                     progress=False, report=False)  # fmt: skip
        assert s.ok >= 1, s.reasons
        stores[w] = TrajectoryStore(out)
    a, b = stores[1], stores[2]
    assert sorted(a.episode_ids) == sorted(b.episode_ids)
    for i, eid in enumerate(a.episode_ids):
        j = b.episode_ids.index(eid)
        for name in ("wrist", "hand", "state", "image"):
            np.testing.assert_array_equal(a.item(i)[name], b.item(j)[name], err_msg=f"{eid} {name}")
