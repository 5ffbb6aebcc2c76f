"""Frozen-encoder features of image arrays, and an on-disk cache for them.

`compute_features` runs an encoder over uint8 images in batches, without gradients or
augmentation. `FeatureCache` stores such arrays on disk under a key that hashes everything the
features depend on: the encoder identity (name, weights file and its sha256, arch), a digest of
the encoder's actual tensors (so two random inits, or an encoder changed in memory, never share
an entry), the input size, the autocast dtype, and the caller's content key (e.g. a dataset
fingerprint). Files are written atomically (temp file + `os.replace`); a file that is corrupt
or does not match its key or shape is recomputed with a logged warning.
"""

from __future__ import annotations

import hashlib
import json
import logging
import zipfile
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from videodex.data.atomic import atomic_open
from videodex.errors import VideodexError
from videodex.policy.device import DeviceError, resolve_device
from videodex.policy.encoders import Encoder

log = logging.getLogger(__name__)

CACHE_VERSION = 1


class FeatureError(VideodexError, ValueError):
    """Images or arguments that `compute_features` / `FeatureCache` cannot use."""


def _resolve_device(device: str | torch.device) -> torch.device:
    """A torch.device as given, or a request ("auto", "cuda", ...) resolved by the one resolver
    (`videodex.policy.device`: a GPU this machine lacks is a DeviceError, not a torch crash)."""
    if isinstance(device, torch.device):
        return device
    try:
        return torch.device(resolve_device(device))
    except ValueError as e:
        if isinstance(e, DeviceError):
            raise
        return torch.device(device)  # another torch device string ("cpu:0", "mps")


def _check_images(images: np.ndarray) -> None:
    if not isinstance(images, np.ndarray) or images.dtype != np.uint8:
        kind = images.dtype if isinstance(images, np.ndarray) else type(images).__name__
        raise FeatureError(f"images must be a uint8 numpy array (N, H, W, 3), got {kind}")
    if images.ndim != 4 or images.shape[-1] != 3:
        raise FeatureError(f"images must have shape (N, H, W, 3), got {images.shape}")


def images_to_tensor(
    images: np.ndarray, *, size: int | None = None, device: str | torch.device = "cpu"
) -> torch.Tensor:
    """(N, H, W, 3) uint8 RGB -> (N, 3, S, S) float32 in [0, 1] on `device`.

    With `size`, images are resized to size x size (bilinear, antialiased); else kept H x W.
    """
    _check_images(images)
    t = torch.from_numpy(np.ascontiguousarray(images)).to(_resolve_device(device))
    t = t.permute(0, 3, 1, 2).float().div_(255.0)
    if size is not None and t.shape[-2:] != (size, size):
        t = F.interpolate(
            t, size=(size, size), mode="bilinear", align_corners=False, antialias=True
        )
    return t


def compute_features(
    encoder: Encoder,
    images: np.ndarray,
    *,
    batch_size: int = 64,
    device: str | torch.device = "cpu",
    size: int | None = None,
    bf16: bool = False,
    channels_last: bool = False,
) -> np.ndarray:
    """Encode uint8 images in batches: (N, H, W, 3) uint8 -> (N, out_dim) float32.

    Runs in eval mode (BatchNorm running statistics, so a feature does not depend on its batch
    mates) under `torch.inference_mode`; the encoder's train/eval mode is restored afterwards.
    The encoder is moved to `device` in place ("cpu", "cuda", "auto"). `size` resizes every
    image to size x size first; `bf16` runs under bf16 autocast (features returned as float32).
    `channels_last` converts the encoder (in place) and the inputs to that memory format, which
    CPU oneDNN convolutions run faster, notably in bf16 (see benchmarks/encoders.py).
    """
    _check_images(images)
    if batch_size < 1:
        raise FeatureError(f"batch_size must be >= 1, got {batch_size}")
    dev = _resolve_device(device)
    out = np.empty((images.shape[0], encoder.out_dim), dtype=np.float32)
    was_training = encoder.training
    encoder.to(dev)
    if channels_last:
        encoder.to(memory_format=torch.channels_last)
    encoder.eval()
    try:
        with torch.inference_mode(), torch.autocast(dev.type, torch.bfloat16, enabled=bf16):
            for start in range(0, images.shape[0], batch_size):
                batch = images_to_tensor(images[start : start + batch_size], size=size, device=dev)
                if channels_last:
                    batch = batch.contiguous(memory_format=torch.channels_last)
                out[start : start + len(batch)] = encoder(batch).float().cpu().numpy()
    finally:
        encoder.train(was_training)
    return out


def encoder_digest(encoder: Encoder) -> str:
    """sha256 over the names, dtypes, shapes and bytes of every tensor in `encoder.state_dict()`."""
    digest = hashlib.sha256()
    for key, value in encoder.state_dict().items():
        t = value.detach().cpu().contiguous()
        digest.update(f"{key}|{t.dtype}|{tuple(t.shape)}|".encode())
        digest.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
    return digest.hexdigest()


class FeatureCache:
    """Features of frozen encoders on disk: `<root>/<key>.npz` with the features and their key.

    Use `get_or_compute(encoder, content_key, images_fn, size=...)`: a hit loads the array,
    a miss calls `images_fn()` (so images are decoded only when needed), encodes, stores.
    `hits` and `misses` count the calls of this instance.
    """

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root).expanduser()
        self.hits = 0
        self.misses = 0

    def key(
        self,
        encoder: Encoder,
        content_key: str | Sequence[str],
        *,
        size: int | None = None,
        bf16: bool = False,
        channels_last: bool = False,
    ) -> tuple[str, dict]:
        """(hex key, the JSON-able description it hashes) for one cache entry."""
        parts = [content_key] if isinstance(content_key, str) else list(content_key)
        if not parts or not all(isinstance(p, str) for p in parts):
            raise FeatureError(f"content_key must be a str or a non-empty str sequence: {parts!r}")
        desc = {
            "version": CACHE_VERSION,
            "encoder": encoder.identity.to_dict(),
            "encoder_digest": encoder_digest(encoder),
            "out_dim": encoder.out_dim,
            "size": size,
            "bf16": bf16,
            "channels_last": channels_last,
            "content": parts,
        }
        blob = json.dumps(desc, sort_keys=True, separators=(",", ":")).encode()
        return hashlib.sha256(blob).hexdigest()[:32], desc

    def path(self, key: str) -> Path:
        """File of a cache key."""
        return self.root / f"{key}.npz"

    def get_or_compute(
        self,
        encoder: Encoder,
        content_key: str | Sequence[str],
        images_fn: Callable[[], np.ndarray],
        *,
        size: int | None = None,
        batch_size: int = 64,
        device: str | torch.device = "cpu",
        bf16: bool = False,
        channels_last: bool = False,
    ) -> np.ndarray:
        """(N, out_dim) float32 features of `images_fn()`'s (N, H, W, 3) uint8 images, cached.

        `content_key` must change whenever the images do (e.g. a dataset fingerprint). The
        other arguments are those of `compute_features`; all but batch_size and device are
        part of the key (they change the numbers).
        """
        key, desc = self.key(
            encoder, content_key, size=size, bf16=bf16, channels_last=channels_last
        )
        path = self.path(key)
        if path.exists():
            cached = self._load(path, key, encoder.out_dim)
            if cached is not None:
                self.hits += 1
                return cached
        self.misses += 1
        features = compute_features(
            encoder,
            images_fn(),
            batch_size=batch_size,
            device=device,
            size=size,
            bf16=bf16,
            channels_last=channels_last,
        )
        self._store(path, key, desc, features)
        return features

    def _load(self, path: Path, key: str, out_dim: int) -> np.ndarray | None:
        try:
            with np.load(path, allow_pickle=False) as data:
                features = data["features"]
                meta = json.loads(str(data["meta"]))
            problem = None
            if meta.get("key") != key:
                problem = f"key {meta.get('key')} != {key}"
            elif features.dtype != np.float32 or features.ndim != 2:
                problem = f"dtype/ndim {features.dtype}/{features.ndim}"
            elif features.shape != (meta.get("n"), out_dim):
                problem = f"shape {features.shape} != ({meta.get('n')}, {out_dim})"
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
            problem = f"unreadable ({type(exc).__name__}: {exc})"
        if problem is None:
            return features
        log.warning(
            "feature cache file %s is corrupt or mismatched (%s); recomputing", path, problem
        )
        return None

    def _store(self, path: Path, key: str, desc: dict, features: np.ndarray) -> None:
        self.root.mkdir(parents=True, exist_ok=True)
        meta = json.dumps({"key": key, "n": int(features.shape[0]), **desc}, sort_keys=True)
        with atomic_open(path) as f:
            np.savez(f, features=features, meta=np.array(meta))
