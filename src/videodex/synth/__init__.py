"""videodex.synth: synthetic egocentric human videos with ground truth (issue 6).

`render_corpus(task, n_clips, seed, out_dir, config)` renders a MuJoCo human arm and hand doing
one of the seven tasks in a random textured kitchen, seen from a moving head camera, into an
EPIC-KITCHENS-layout folder that `videodex retarget --detector synthetic` reads like real data
(see `videodex.synth.corpus` for the layout and ground truth).
"""

from videodex.synth.config import SYNTH_TASKS, ImuConfig, SynthConfig

_CORPUS = ("CorpusSummary", "SynthError", "load_ground_truth", "render_corpus")


def __getattr__(name: str):
    # the renderer (MuJoCo, PyAV) loads on first use: `videodex.synth.epic_csv` stays light
    if name in _CORPUS:
        from videodex.synth import corpus

        return getattr(corpus, name)
    raise AttributeError(f"module 'videodex.synth' has no attribute {name!r}")


__all__ = [
    "SYNTH_TASKS",
    "CorpusSummary",
    "ImuConfig",
    "SynthConfig",
    "SynthError",
    "load_ground_truth",
    "render_corpus",
]
