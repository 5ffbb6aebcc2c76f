"""Reading weights files of the public formats and mapping them onto our encoders' keys.

Formats (`WeightsFormat`), all read from a local file with `torch.load(map_location="cpu",
weights_only=True)` (no arbitrary pickles unless `trust_pickle=True`); nothing is downloaded:

- "r3m": R3M's `model.pt`, `{"r3m": state_dict, ...}` saved from a DataParallel wrapper, keys
  `module.convnet.<torchvision resnet18 key>`; the language heads (`module.lang_enc.*`,
  `module.lang_rew.*`, ...: every key not under `module.convnet.`) are dropped. R3M's own forward
  takes 0-255 images, divides by 255 and applies the ImageNet normalisation; our encoders take
  [0, 1] images and apply the same normalisation inside, so the R3M weights see exactly the
  preprocessing they were trained with (R3M additionally resizes to 256 and centre-crops 224
  when given another size; callers choose their size with `compute_features(size=...)`).
- "torchvision": a plain torchvision `resnet18` / `vgg16` state dict; `fc.*` / `classifier.*`
  heads are dropped, and a `module.` DataParallel prefix is stripped.
- "mae": MAE / MVP / timm ViT, `{"model": state_dict}` or the plain state dict; the MAE decoder
  (`decoder_*`, `mask_token`) and classification heads (`head.*`, `fc_norm.*`) are dropped; a
  `pos_embed` for another grid size is resized bicubically to the encoder's grid.
- "videodex": our own `save_encoder` file `{"format": "videodex-encoder", "name", "arch",
  "state_dict"}`, or a plain `Encoder.state_dict()`.

Missing `num_batches_tracked` BatchNorm counters (absent from old torchvision files) are taken
from the encoder; every other difference raises `WeightsMismatchError` naming the keys.
"""

from __future__ import annotations

import hashlib
import logging
import pickle
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from videodex.policy.encoders.base import (
    Encoder,
    EncoderName,
    EncoderWeightsError,
    WeightsFileNotFoundError,
    WeightsFormat,
    WeightsFormatError,
    WeightsMismatchError,
)
from videodex.policy.encoders.vit import resize_pos_embed

log = logging.getLogger(__name__)

VIDEODEX_FORMAT_TAG = "videodex-encoder"
_R3M_PREFIXES = ("module.convnet.", "convnet.")
_MAE_DROP_PREFIXES = ("decoder", "mask_token", "head.", "fc_norm.")
_SHOW = 10

#: Which encoders each file format can initialise.
FORMAT_ENCODERS: dict[WeightsFormat, frozenset[EncoderName]] = {
    WeightsFormat.R3M: frozenset({EncoderName.RESNET18}),
    WeightsFormat.TORCHVISION: frozenset({EncoderName.RESNET18, EncoderName.VGG16}),
    WeightsFormat.MAE: frozenset({EncoderName.VIT}),
    WeightsFormat.VIDEODEX: frozenset(EncoderName),
}


def file_sha256(path: Path) -> str:
    """Hex sha256 of a file's bytes, read in 1 MiB chunks."""
    digest = hashlib.sha256()
    with path.open("rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def read_weights_file(path: str | Path, *, trust_pickle: bool = False) -> Any:
    """`torch.load` a local weights file on CPU; typed errors for missing or unreadable files.

    With `trust_pickle=False` only tensors and plain containers are unpickled (weights_only).
    """
    path = Path(path).expanduser()
    if not path.is_file():
        raise WeightsFileNotFoundError(f"encoder weights file not found: {path}")
    try:
        return torch.load(path, map_location="cpu", weights_only=not trust_pickle)
    except pickle.UnpicklingError as exc:
        if "weights only" not in str(exc).lower():
            raise EncoderWeightsError(f"cannot read encoder weights file {path}: {exc}") from exc
        raise EncoderWeightsError(
            f"{path} holds Python objects besides tensors and was not unpickled (weights_only): "
            "re-save only its state dict, or pass trust_pickle=True for a file you trust. "
            f"Reason: {str(exc).splitlines()[0]}"
        ) from exc
    except Exception as exc:
        raise EncoderWeightsError(f"cannot read encoder weights file {path}: {exc}") from exc


def _is_state_dict(obj: Any) -> bool:
    return (
        isinstance(obj, Mapping) and bool(obj) and all(isinstance(v, Tensor) for v in obj.values())
    )


def detect_format(obj: Any) -> WeightsFormat:
    """Guess the `WeightsFormat` of a loaded weights object from its structure and key names."""
    if isinstance(obj, Mapping):
        if obj.get("format") == VIDEODEX_FORMAT_TAG:
            return WeightsFormat.VIDEODEX
        if "r3m" in obj:
            return WeightsFormat.R3M
        if "model" in obj and isinstance(obj["model"], Mapping):
            return WeightsFormat.MAE
        if _is_state_dict(obj):
            keys = [str(k) for k in obj]
            if any(k.startswith(_R3M_PREFIXES) for k in keys):
                return WeightsFormat.R3M
            if "patch_embed.proj.weight" in obj or "cls_token" in obj:
                return WeightsFormat.MAE
            stripped = {k.removeprefix("module.") for k in keys}
            if "layer1.0.conv1.weight" in stripped and ("fc.weight" in stripped):
                return WeightsFormat.TORCHVISION
            if "features.0.weight" in stripped and any(
                k.startswith("classifier.") for k in stripped
            ):
                return WeightsFormat.TORCHVISION
            return WeightsFormat.VIDEODEX
    raise WeightsFormatError(
        "cannot tell the weights format: expected a state dict, {'r3m': ...}, {'model': ...} or a "
        f"videodex encoder file; got {_describe(obj)}. Pass weights_format explicitly."
    )


def _describe(obj: Any) -> str:
    if isinstance(obj, Mapping):
        keys = list(obj)[:_SHOW]
        return f"a {type(obj).__name__} with {len(obj)} keys, first {keys}"
    return f"a {type(obj).__name__}"


def _tensors_only(obj: Any, what: str) -> dict[str, Tensor]:
    if not isinstance(obj, Mapping):
        raise WeightsFormatError(f"{what}: expected a state dict (mapping), got {_describe(obj)}")
    bad = [str(k) for k, v in obj.items() if not isinstance(v, Tensor)]
    if bad:
        raise WeightsFormatError(f"{what}: non-tensor entries {bad[:_SHOW]} ({len(bad)} in all)")
    return {str(k): v for k, v in obj.items()}


def _strip_common_prefix(sd: dict[str, Tensor], prefix: str) -> dict[str, Tensor]:
    if sd and all(k.startswith(prefix) for k in sd):
        return {k.removeprefix(prefix): v for k, v in sd.items()}
    return sd


def convert_state_dict(
    obj: Any, fmt: WeightsFormat, encoder: Encoder
) -> tuple[dict[str, Tensor], dict[str, Any]]:
    """Map a loaded weights object of format `fmt` onto `encoder`'s key names.

    Returns (state_dict, info) where info holds what the file says besides the tensors
    (videodex files: "name", "arch"). Heads the encoder lacks are dropped as documented above.
    """
    if encoder.name not in FORMAT_ENCODERS[fmt]:
        allowed = sorted(n.value for n in FORMAT_ENCODERS[fmt])
        raise WeightsFormatError(
            f"weights format {fmt.value!r} cannot initialise a {encoder.name.value} encoder "
            f"(it holds weights for {allowed})"
        )
    info: dict[str, Any] = {}
    if fmt is WeightsFormat.R3M:
        raw = obj["r3m"] if isinstance(obj, Mapping) and "r3m" in obj else obj
        raw = _tensors_only(raw, "r3m checkpoint['r3m']")
        sd = {}
        for key, value in raw.items():
            for prefix in _R3M_PREFIXES:
                if key.startswith(prefix):
                    sd[key.removeprefix(prefix)] = value
                    break
        if not sd:
            raise WeightsMismatchError(
                f"r3m checkpoint has no keys under 'module.convnet.' (first keys: "
                f"{list(raw)[:_SHOW]})",
                missing=list(encoder.state_dict()),
                unexpected=list(raw),
                mismatched=[],
            )
        sd = {k: v for k, v in sd.items() if not k.startswith("fc.")}
    elif fmt is WeightsFormat.TORCHVISION:
        sd = _strip_common_prefix(_tensors_only(obj, "torchvision state dict"), "module.")
        head = "fc." if encoder.name is EncoderName.RESNET18 else "classifier."
        sd = {k: v for k, v in sd.items() if not k.startswith(head)}
    elif fmt is WeightsFormat.MAE:
        raw = obj["model"] if isinstance(obj, Mapping) and "model" in obj else obj
        sd = _strip_common_prefix(_tensors_only(raw, "mae checkpoint"), "module.")
        sd = {k: v for k, v in sd.items() if not k.startswith(_MAE_DROP_PREFIXES)}
    else:
        raw = obj
        if isinstance(obj, Mapping) and obj.get("format") == VIDEODEX_FORMAT_TAG:
            info = {"name": obj.get("name"), "arch": dict(obj.get("arch") or {})}
            raw = obj.get("state_dict")
        sd = _tensors_only(raw, "videodex encoder state dict")
    return sd, info


def load_state_dict_checked(
    encoder: Encoder, sd: Mapping[str, Tensor], *, source: str, fmt: WeightsFormat
) -> None:
    """Copy `sd` into `encoder`, strictly, with an error that names every difference.

    A ViT `pos_embed` of another square grid is resized to the encoder's grid first; missing
    BatchNorm `num_batches_tracked` counters keep the encoder's values. Raises
    `WeightsMismatchError` listing (first 10 of, with counts) missing keys, unexpected keys
    and shape mismatches.
    """
    own = encoder.state_dict()
    sd = dict(sd)
    pos = sd.get("pos_embed")
    if fmt is WeightsFormat.MAE and pos is not None and "pos_embed" in own:
        want = own["pos_embed"].shape
        if pos.ndim == 3 and pos.shape != want and pos.shape[-1] == want[-1]:
            grid = getattr(encoder, "grid", None)
            if grid is not None:
                log.info(
                    "resizing pos_embed %s -> %s from %s", tuple(pos.shape), tuple(want), source
                )
                sd["pos_embed"] = resize_pos_embed(pos, (grid, grid))
    for key, value in own.items():
        if key.endswith("num_batches_tracked") and key not in sd:
            sd[key] = value
    missing = [k for k in own if k not in sd]
    unexpected = [k for k in sd if k not in own]
    mismatched = [
        (k, tuple(sd[k].shape), tuple(own[k].shape))
        for k in own
        if k in sd and sd[k].shape != own[k].shape
    ]
    if missing or unexpected or mismatched:
        lines = [f"weights {source} (format {fmt.value}) do not match the {encoder.name} encoder:"]
        if missing:
            lines.append(f"  missing {len(missing)} keys: {', '.join(missing[:_SHOW])}")
        if unexpected:
            lines.append(f"  unexpected {len(unexpected)} keys: {', '.join(unexpected[:_SHOW])}")
        if mismatched:
            shown = ", ".join(f"{k} file {a} vs encoder {b}" for k, a, b in mismatched[:_SHOW])
            lines.append(f"  {len(mismatched)} shape mismatches: {shown}")
        raise WeightsMismatchError(
            "\n".join(lines), missing=missing, unexpected=unexpected, mismatched=mismatched
        )
    encoder.load_state_dict(sd, strict=True)
