"""Shared small renders for the synth tests (rendered once per session: rendering is the cost)."""

import pytest

from videodex.synth import SynthConfig, render_corpus
from videodex.synth.clip import render_clip

SHORT = SynthConfig(action_s=1.0, pre_roll_s=0.5, post_s=0.1)


@pytest.fixture(scope="session")
def short_clip():
    """A 1.6 s pick clip (24 frames) in memory."""
    return render_clip(3, "pick", SHORT)


@pytest.fixture(scope="session")
def short_corpus(tmp_path_factory):
    """Two short pick clips written as a corpus."""
    out = tmp_path_factory.mktemp("synth") / "corpus"
    return render_corpus("pick", 2, 0, out, SHORT, progress=False)
