"""Device and precision end to end: the one resolver (`videodex.policy.device`), the experiment's
--device / --precision, the resolved choice in the run's config, and the stage keys (unchanged
for a CPU fp32 run). CUDA is faked where only the resolver's logic is tested; the real CUDA
path is tests/policy/test_cuda.py."""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import pickle
import re
from pathlib import Path

import pytest
import torch
from typer.testing import CliRunner

from videodex.cli import app
from videodex.data.trajectory import Task
from videodex.experiments import run as run_mod
from videodex.experiments import stages
from videodex.experiments.cache import StageCache, stage_key
from videodex.experiments.recipe import SCALES, EncoderInit, Recipe
from videodex.experiments.run import resolve_scale, run_table
from videodex.experiments.tables import Row, Table
from videodex.policy import device as dev
from videodex.policy.config import Method, TrainConfig, from_dict, to_dict
from videodex.policy.device import Compute, Device, DeviceError, Precision, resolve

runner = CliRunner()
NO_CUDA = pytest.mark.skipif(torch.cuda.is_available(), reason="needs a machine without CUDA")
FLAGS = "fpu vme de pse tsc msr pae mce cx8 apic sep avx avx2 fma"


def _cpuinfo(tmp_path: Path, monkeypatch, extra: str | None) -> None:
    """Point the probe at a fake /proc/cpuinfo (extra: a flag to add; None: no file at all)."""
    path = tmp_path / "cpuinfo"
    if extra is not None:
        path.write_text(f"processor\t: 0\nmodel name\t: Fake CPU\nflags\t\t: {FLAGS} {extra}\n\n")
    monkeypatch.setattr(dev, "CPUINFO", path)


def _fake_cuda(monkeypatch, *, count: int = 1, bf16: bool = True) -> None:
    """A machine with `count` GPUs (with or without native bf16), as far as the resolver asks."""
    cuda = torch.cuda
    monkeypatch.setattr(cuda, "is_available", lambda: True)
    monkeypatch.setattr(cuda, "device_count", lambda: count)
    monkeypatch.setattr(cuda, "current_device", lambda: 0)
    monkeypatch.setattr(cuda, "get_device_name", lambda d=None: "Fake GPU")
    monkeypatch.setattr(cuda, "is_bf16_supported", lambda including_emulation=True: bf16)
    monkeypatch.setattr(cuda, "device", lambda d: contextlib.nullcontext())


# ------------------------------------------------------------------------------ the resolver
@pytest.mark.parametrize(
    ("flag", "device", "precision", "want"),
    [
        ("", "auto", "auto", ("cpu", "fp32")),  # an AVX2-only CPU: bf16 would be emulated
        (None, "auto", "auto", ("cpu", "fp32")),  # no /proc/cpuinfo (macOS)
        ("avx512_bf16", "auto", "auto", ("cpu", "fp32")),  # CPU auto: the tables' numbers
        ("amx_bf16", "cpu", "auto", ("cpu", "fp32")),
        ("avx512_bf16", "cpu", "fp32", ("cpu", "fp32")),  # explicit values are kept
        ("", "cpu", "bf16", ("cpu", "bf16")),
        ("", "cpu", "fp32", ("cpu", "fp32")),
    ],
)
def test_resolver_on_the_cpu(tmp_path, monkeypatch, flag, device, precision, want):
    _cpuinfo(tmp_path, monkeypatch, flag)
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    c = resolve(device, precision)
    assert (c.device, c.precision.value) == want
    if precision == "auto":
        assert c.why.startswith("auto: ") and (flag or "no avx512_bf16") in c.why
    if (flag, precision) == ("", "bf16"):
        assert "emulated" in c.why  # asked for: kept, with the warning in the printed line
    if flag and precision == "auto":
        assert "--precision bf16 would run 2-3x faster" in c.why


@pytest.mark.parametrize(
    ("count", "bf16", "device", "precision", "want"),
    [
        (1, True, "auto", "auto", ("cuda:0", "bf16")),
        (1, False, "auto", "auto", ("cuda:0", "fp32")),  # pre-Ampere: no native bf16
        (1, True, "cuda", "fp32", ("cuda:0", "fp32")),
        (2, True, "cuda:1", "auto", ("cuda:1", "bf16")),
        (1, True, "cpu", "fp32", ("cpu", "fp32")),
    ],
)
def test_resolver_with_a_fake_gpu(tmp_path, monkeypatch, count, bf16, device, precision, want):
    _cpuinfo(tmp_path, monkeypatch, "")
    _fake_cuda(monkeypatch, count=count, bf16=bf16)
    c = resolve(device, precision)
    assert (c.device, c.precision.value) == want


def test_resolver_refuses_what_the_machine_lacks(tmp_path, monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    for request in ("cuda", "cuda:1"):
        with pytest.raises(DeviceError, match=f"^device {request}: no CUDA GPU here"):
            resolve(request, "auto")
    _fake_cuda(monkeypatch, count=2, bf16=False)
    with pytest.raises(DeviceError, match=r"^device cuda:2: this machine has 2 CUDA GPU"):
        resolve("cuda:2")
    with pytest.raises(DeviceError, match=r"^precision bf16: GPU Fake GPU does not support"):
        resolve("cuda", "bf16")
    with pytest.raises(ValueError, match=re.escape("'gpu' is not a device: auto | cpu | cuda")):
        resolve("gpu")
    e = pickle.loads(pickle.dumps(DeviceError("device", "cuda", "no GPU")))  # across processes
    assert (str(e), e.value) == ("device cuda: no GPU", "cuda")


def test_one_device_enum_with_gpu_indices():
    d = Device("cuda:1")
    assert d is Device("cuda:01") and d == "cuda:1" and d.type == "cuda"
    assert pickle.loads(pickle.dumps(d)) is d
    assert [m.value for m in Device] == ["auto", "cpu", "cuda"]  # the choices stay three
    cfg = TrainConfig(device="cuda:1", bf16=True)
    assert cfg.device is d and cfg.precision is Precision.BF16
    assert from_dict(TrainConfig, to_dict(cfg)) == cfg and to_dict(cfg)["device"] == "cuda:1"
    with pytest.raises(ValueError, match="resolved"):
        Compute("cpu", "auto")
    with pytest.raises(ValueError, match="resolved"):
        Compute("auto", "fp32")
    assert Compute().to_dict() == {"device": "cpu", "precision": "fp32"}


# ------------------------------------------------------------------------------ stage keys
def test_compute_key_is_empty_for_cpu_fp32():
    assert stages.compute_key(Compute("cpu", "fp32")) == {}
    assert stages.compute_key(Compute("cpu", "bf16")) == {"precision": "bf16"}
    assert stages.compute_key(Compute("cuda:0", "fp32")) == {"device": "cuda"}
    # the GPU's index is not part of it: cuda:0 and cuda:1 share a cache
    assert stages.compute_key(Compute("cuda:1", "bf16")) == stages.compute_key(
        Compute("cuda:0", "bf16")
    )


def _asked_keys(monkeypatch, tmp_path, compute: Compute | None) -> list[tuple[str, str]]:
    """(stage, key hash) of every stage table1 asks for (quick, pick, BC-NDP + VideoDex), the
    code digest held fixed so that only what the keys hold counts; nothing runs."""
    asked: list[tuple[str, str]] = []

    class Asked(StageCache):
        def full_key(self, stage, key):
            return {**key, "code_version": "fixed"}

        def run(self, stage, key, fn):
            asked.append((stage, stage_key(self.full_key(stage, key))))
            return self.path(stage, key)

        def summary(self, stage, key):
            return {"successes": 0, "n": 0, "success_rate": 0.0, "outcomes": []}

    monkeypatch.setattr(run_mod, "StageCache", Asked)
    run_table("table1", tmp_path / "t", resolve_scale("quick"), cache_root=tmp_path / "c",
              tasks=(Task.PICK,), rows=("BC-NDP", "VideoDex"), diagnose=False,
              compute=compute)  # fmt: skip
    return asked


# What the run above asked for before --device / --precision existed (the digest of its list,
# computed at 9800d89, the commit before them): a CPU fp32 run must ask for the same keys, so that
# existing caches stay valid. A change here invalidates every user's cache: change the keys
# only on purpose, and then this digest (the failure message prints the new one).
# Changed on purpose in session 9: human datasets stored in clip order (HUMAN_DATASET_VERSION 3),
# a policy's key naming its visual prior's stage (two priors shared one key), the localiser in
# the visual prior's code version.
CPU_FP32_KEYS = "936d3c8b5daa2fea"


def test_stage_keys_of_a_cpu_fp32_run_are_unchanged(monkeypatch, tmp_path):
    asked = _asked_keys(monkeypatch, tmp_path, Compute("cpu", "fp32"))
    digest = hashlib.sha256(json.dumps(asked).encode()).hexdigest()[:16]
    assert digest == CPU_FP32_KEYS, f"stage keys changed: {digest}\n{asked}"
    bf16 = dict(_asked_keys(monkeypatch, tmp_path, Compute("cpu", "bf16")))
    fp32 = dict(asked)
    # bf16 makes other policies (and so other evaluations, another visual prior); the data
    # stages are the same
    assert bf16["robot-demos"] == fp32["robot-demos"]
    assert bf16["human-dataset"] == fp32["human-dataset"]
    for stage in ("visual-prior", "policy", "eval"):
        assert bf16[stage] != fp32[stage], stage


# ------------------------------------------------------------------------- the command line
@NO_CUDA
def test_experiment_refuses_cuda_without_it_before_any_work(tmp_path):
    out, cache = tmp_path / "out", tmp_path / "cache"
    res = runner.invoke(app, ["experiment", "table1", "--smoke", "--device", "cuda", "--out",
                              str(out), "--cache", str(cache)])  # fmt: skip
    assert res.exit_code == 2, res.output
    errors = [line for line in res.output.splitlines() if "error: " in line]
    assert errors == [errors[0]] and "--device cuda: no CUDA GPU here" in errors[0], res.output
    assert "Traceback" not in res.output
    assert not out.exists() and not cache.exists()  # refused before anything was made


def test_experiment_resolves_prints_once_and_passes_the_choice(tmp_path, monkeypatch):
    seen = {}

    def fake_run_table(table, out, scale, **kw):
        seen.update(kw)
        return []

    monkeypatch.setattr(run_mod, "run_table", fake_run_table)
    res = runner.invoke(app, ["experiment", "table1", "--smoke", "--device", "cpu", "--precision",
                              "bf16", "--out", str(tmp_path / "o")])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert seen["compute"] == Compute("cpu", "bf16")
    assert [line for line in res.output.splitlines() if line.startswith("compute: ")] == [
        line for line in res.output.splitlines() if "compute:" in line
    ]
    assert res.output.count("compute: cpu, bf16") == 1, res.output


def test_train_keeps_bf16_as_a_deprecated_alias(tmp_path):
    from videodex.data import toy
    from videodex.data.trajectory import Source
    from videodex.policy import checkpoint

    toy.generate(str(tmp_path / "ds"), 4, source=Source.ROBOT, size=32)
    res = runner.invoke(app, ["train", "--out", str(tmp_path / "run"), "--method", "bc-ndp",
                              "--finetune", str(tmp_path / "ds"), "--smoke", "--device", "cpu",
                              "--bf16"])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "`train --bf16` is deprecated, use --precision bf16" in res.output
    assert res.output.count("compute: cpu, bf16") == 1
    saved = checkpoint.load(tmp_path / "run" / "policy.pt")["train_config"]
    assert (saved.device, saved.bf16) == (Device.CPU, True)  # the resolved choice, saved
    res = runner.invoke(app, ["train", "--out", str(tmp_path / "r2"), "--finetune",
                              str(tmp_path / "ds"), "--bf16", "--precision", "fp32"])  # fmt: skip
    assert res.exit_code == 2 and "--bf16: contradicts --precision fp32" in res.output


# ------------------------------------------------------------------ a real (smallest) run
@pytest.mark.slow
def test_the_resolved_choice_is_saved_in_the_run(tmp_path, monkeypatch):
    """The smallest table (robot-only, 3 demos, 2 episodes) with precision bf16 on a CPU that
    has avx512_bf16 (faked): config.json, the policy's stage key and its checkpoint say bf16."""
    _cpuinfo(tmp_path, monkeypatch, "avx512_bf16")
    recipe = Recipe(method=Method.BC_NDP, encoder_init=EncoderInit.RANDOM, encoder="tiny")
    table = Table("t", "tiny", (Task.PICK,), ("train",), (Row("BC-NDP", recipe),))
    scale = dataclasses.replace(SCALES["quick"], workers=1, robot_demos=3, eval_episodes=2)
    compute = resolve("cpu", "bf16")
    recs = run_table(table, tmp_path / "t", scale, cache_root=tmp_path / "cache", compute=compute)
    assert recs[0].error is None, recs[0].error
    config = json.loads((tmp_path / "t" / "config.json").read_text())
    assert config["compute"] == {"device": "cpu", "precision": "bf16"}
    (policy,) = (tmp_path / "cache" / "policy").glob("*/key.json")
    assert json.loads(policy.read_text())["precision"] == "bf16"
    assert "device" not in json.loads(policy.read_text())  # cpu: the default, left out
    from videodex.policy import checkpoint

    saved = checkpoint.load(policy.parent / "policy.pt")["train_config"]
    assert (saved.device, saved.bf16) == (Device.CPU, True)
