"""Where the networks run and in which precision: one resolver for every torch stage.

A request is a `Device` (auto | cpu | cuda | cuda:N) and a `Precision` (auto | fp32 | bf16);
`resolve` turns it into a `Compute`, the concrete choice every stage of a run uses and saves in
its config. It refuses a device this machine does not have, before any work starts.

`Precision.AUTO` is mixed precision where a GPU computes it natively, fp32 on a CPU:

- CUDA: bf16 when the GPU computes it natively (Ampere and later), else fp32.
- CPU: fp32, so that a CPU run gives the numbers the project's tables were measured with,
  whatever the CPU. `--precision bf16` is the user's choice there: with `avx512_bf16` or
  `amx_bf16` in /proc/cpuinfo (Cooper Lake, Sapphire Rapids and later, Zen 4) oneDNN's bf16
  convolutions run 2-3x faster than fp32, and the line auto prints says so; without them (AVX2
  only) bf16 is emulated and about 15x slower. No /proc/cpuinfo (macOS, Windows) reads as no
  native bf16.

bf16 is autocast (mixed precision): weights, optimiser state, the loss and the NDP rollout stay
fp32; the encoder's forward pass runs in bf16 (`TrainConfig.bf16`, `VisualPretrainConfig.bf16`,
`compute_features(bf16=...)`). It changes the numbers, so the caches that hold results key on it
(the frozen-feature cache, the experiments' stage keys).

Importing this module does not import torch (the command line imports it for `--help`).
"""

from __future__ import annotations

import dataclasses
import enum
import logging
import re
from pathlib import Path

from videodex.errors import VideodexError

log = logging.getLogger(__name__)

CPUINFO = Path("/proc/cpuinfo")
CPU_BF16_FLAGS = ("avx512_bf16", "amx_bf16")  # native bf16 arithmetic on x86
_CUDA_N = re.compile(r"cuda:(\d+)")


class DeviceError(VideodexError, ValueError):
    """A device or precision this machine cannot run. `str(e)`: "<what> <value>: <reason>"."""

    def __init__(self, what: str, value: str, reason: str) -> None:
        super().__init__(f"{what} {value}: {reason}")
        self.what, self.value, self.reason = what, value, reason

    def __reduce__(self) -> tuple[type[DeviceError], tuple[str, str, str]]:
        return type(self), (self.what, self.value, self.reason)  # pickles across processes


class Device(enum.StrEnum):
    """Where a network runs: auto (cuda when torch sees a GPU, else cpu), cpu, cuda (the
    current GPU) or cuda:N (GPU N; made on first use, `Device("cuda:1")`, equal to its string
    like every member)."""

    AUTO = "auto"
    CPU = "cpu"
    CUDA = "cuda"

    @classmethod
    def _missing_(cls, value: object) -> Device | None:
        m = _CUDA_N.fullmatch(value) if isinstance(value, str) else None
        if m is None:
            return None
        text = f"cuda:{int(m.group(1))}"
        member = str.__new__(cls, text)
        member._name_, member._value_ = f"CUDA_{int(m.group(1))}", text
        return cls._value2member_map_.setdefault(text, member)  # one object per value

    @property
    def type(self) -> str:
        """The kind: "auto", "cpu" or "cuda" (a cuda:N without its index)."""
        return self.value.partition(":")[0]

    def resolve(self) -> str:
        """The torch device string (`resolve_device`)."""
        return resolve_device(self)


class Precision(enum.StrEnum):
    """The arithmetic of the networks' forward pass: auto (module docstring), fp32, or bf16
    autocast."""

    AUTO = "auto"
    FP32 = "fp32"
    BF16 = "bf16"


def parse_device(value: Device | str) -> Device:
    """A `Device` from its text, or a ValueError listing the choices."""
    try:
        return Device(value)
    except ValueError:
        raise ValueError(f"{value!r} is not a device: auto | cpu | cuda | cuda:N") from None


def resolve_device(device: Device | str) -> str:
    """The torch device, "cpu" or "cuda:N", of a request. auto: the current GPU when torch sees
    one, else cpu; cuda: the current GPU. Raises DeviceError for a GPU this machine lacks."""
    d = parse_device(device)
    if d is Device.CPU:
        return "cpu"
    import torch

    if not torch.cuda.is_available():
        if d is Device.AUTO:
            return "cpu"
        build = "a CPU-only build" if torch.version.cuda is None else "built for CUDA"
        raise DeviceError("device", d.value, f"no CUDA GPU here (torch {torch.__version__}, "
                          f"{build}); use cpu or auto")  # fmt: skip
    if d in (Device.AUTO, Device.CUDA):
        return f"cuda:{torch.cuda.current_device()}"
    index, count = int(d.value.partition(":")[2]), torch.cuda.device_count()
    if index >= count:
        raise DeviceError("device", d.value, f"this machine has {count} CUDA GPU(s): "
                          f"cuda:0..cuda:{count - 1}")  # fmt: skip
    return d.value


def cpu_bf16_flag(cpuinfo: str | Path | None = None) -> str | None:
    """The first flag of `CPU_BF16_FLAGS` (native bf16 arithmetic) in the `flags` line of
    /proc/cpuinfo (`cpuinfo`: another file, for tests), or None: none there, or no such file."""
    try:
        text = Path(cpuinfo or CPUINFO).read_text()
    except OSError:
        return None
    for line in text.splitlines():
        key, _, value = line.partition(":")
        if key.strip() == "flags":
            have = set(value.split())
            return next((f for f in CPU_BF16_FLAGS if f in have), None)
    return None


def _cuda_native_bf16(device: str) -> bool:
    """Whether GPU `device` ("cuda:N") computes bf16 natively (torch >= 2.3 reports emulated
    bf16 as supported unless asked not to)."""
    import torch

    with torch.cuda.device(device):
        try:
            return torch.cuda.is_bf16_supported(including_emulation=False)
        except TypeError:  # an older torch: no emulation to exclude
            return torch.cuda.is_bf16_supported()


def resolve_precision(precision: Precision | str, device: str) -> tuple[Precision, str]:
    """(fp32 or bf16, why) for a request on a resolved `device` ("cpu" or "cuda:N"); `why`
    says what auto found ("" for an explicit choice). Raises DeviceError for bf16 on a GPU
    without it; bf16 on a CPU without native bf16 is kept (it was asked for), with a warning in
    `why` and the log."""
    p = Precision(precision)
    on_cuda = device.startswith("cuda")
    if on_cuda:
        import torch

        has = _cuda_native_bf16(device)
        where = f"GPU {torch.cuda.get_device_name(device)}"
        found = f"{where} computes bf16" if has else f"{where} has no native bf16"
    else:
        flag = cpu_bf16_flag()
        has, where = flag is not None, "this CPU"
        found = f"{where} has {flag}" if has else f"no {'/'.join(CPU_BF16_FLAGS)} on {where}"
    if p is Precision.AUTO and not on_cuda:  # CPU: fp32 (module docstring)
        hint = "; --precision bf16 would run 2-3x faster" if has else ""
        return Precision.FP32, f"auto: fp32 on the CPU ({found}{hint})"
    if p is Precision.AUTO:
        return (Precision.BF16 if has else Precision.FP32), f"auto: {found}"
    if p is Precision.BF16 and not has:
        if on_cuda:
            raise DeviceError("precision", "bf16", f"{where} does not support bf16; use fp32")
        why = f"{found}: emulated, about 15x slower than fp32"
        log.warning("precision bf16: %s", why)
        return p, why
    return p, ""


@dataclasses.dataclass(frozen=True)
class Compute:
    """A resolved choice: device "cpu" or "cuda:N" and precision fp32 or bf16 (never auto).
    `why`: what auto found, for the line a command prints (not part of the choice)."""

    device: str = "cpu"
    precision: Precision = Precision.FP32
    why: str = dataclasses.field(default="", compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "precision", Precision(self.precision))
        if self.precision is Precision.AUTO:
            raise ValueError("Compute.precision must be resolved (fp32 or bf16), got auto")
        if parse_device(self.device) is Device.AUTO:
            raise ValueError("Compute.device must be resolved (cpu or cuda:N), got auto")

    @property
    def bf16(self) -> bool:
        return self.precision is Precision.BF16

    @property
    def device_type(self) -> str:
        """The kind, "cpu" or "cuda"."""
        return Device(self.device).type

    def to_dict(self) -> dict[str, str]:
        """What a run config records: {"device": ..., "precision": ...}."""
        return {"device": self.device, "precision": self.precision.value}

    def __str__(self) -> str:
        return f"{self.device}, {self.precision.value}" + (f" ({self.why})" if self.why else "")


def resolve(device: Device | str = Device.AUTO, precision: Precision | str = Precision.AUTO
            ) -> Compute:  # fmt: skip
    """The one resolver: a device and precision request -> `Compute` (module docstring).
    Raises DeviceError for a device or precision this machine cannot run."""
    dev = resolve_device(device)
    p, why = resolve_precision(precision, dev)
    return Compute(dev, p, why)
