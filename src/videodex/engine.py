"""Ray, set up one way for every command that runs on it (`retarget --engine ray`, `sim eval
--engine ray`, `experiment --engine ray`): joined at an address (or `RAY_ADDRESS`), else a local
instance with its session files in a temp dir of our own and auth off (a local instance needs
none). An address that does not answer is refused in one line before Ray is asked to connect
(Ray itself would wait about a minute).
"""

from __future__ import annotations

import os
import socket
import tempfile
from pathlib import Path
from typing import Any

from videodex.errors import VideodexError


class ClusterError(VideodexError, ValueError):
    """Ray is missing, or the cluster address does not answer."""


def check_address(address: str, timeout_s: float = 2.0) -> None:
    """Refuse an address that does not answer: "host:port" must accept a TCP connection
    ("auto" and "ray://" client addresses are left to Ray)."""
    if address == "auto":
        return
    hostport = address.removeprefix("ray://")
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit():
        raise ClusterError(f"--address {address!r}: expected HOST:PORT (e.g. 10.0.0.5:6379)")
    try:
        with socket.create_connection((host or "127.0.0.1", int(port)), timeout=timeout_s):
            pass
    except OSError as e:
        raise ClusterError(
            f"--address {address}: no Ray cluster answers there ({e.strerror or e}); start one "
            "with `ray start --head` or leave --address out for a local instance"
        ) from e


def init_ray(address: str | None, num_cpus: int | None) -> Any:
    """Ray, initialised: joined at `address` / RAY_ADDRESS, else a local instance."""
    try:
        import ray
    except ImportError as e:  # pragma: no cover - ray is pinned
        raise ClusterError("--engine ray needs the `ray` package; use --engine local") from e
    if ray.is_initialized():
        return ray
    address = address or os.environ.get("RAY_ADDRESS")
    os.environ.setdefault("RAY_AUTH_MODE", "disabled")
    if address:
        check_address(address)
        ray.init(address=address, log_to_driver=False, ignore_reinit_error=True)
    else:
        tmp = Path(tempfile.gettempdir()) / f"videodex-ray-{os.getuid()}"
        ray.init(num_cpus=num_cpus, ignore_reinit_error=True, log_to_driver=False,
                 include_dashboard=False, _temp_dir=str(tmp))  # fmt: skip
    return ray
