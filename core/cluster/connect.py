"""Which Ray cluster a command runs on, and the context that joins it (and leaves it clean).

The forms of ``--ray`` (and of the session's ``[cluster] address``):

* ``local``: a cluster of this machine started for the command on 127.0.0.1 and stopped after it;
* ``auto``: the cluster already running on this machine (``ray start --head``), as Ray finds it;
* ``HOST:PORT`` or ``ray://HOST:PORT``: that cluster's head.

Ray core only: the dashboard is never started by us. Ray is imported only inside :func:`ray_cluster`.
"""

from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass
from typing import Any, Iterator

from core.errors import DataError

INSTALL_HINT = "Ray is not installed here: pip install 'radarviz[ray]'"


@dataclass(frozen=True)
class ClusterSpec:
    """Where to run. ``address`` is None for a cluster started here (``local``), else what ray.init takes.
    ``num_cpus`` caps a local cluster (None: all of this machine's CPUs)."""

    address: str | None = None
    num_cpus: int | None = None

    @property
    def label(self) -> str:
        """How reports name it: ``local`` or the address."""
        return "local" if self.address is None else self.address


def parse_spec(value: str | None, num_cpus: int | None = None) -> ClusterSpec | None:
    """``--ray`` as given (None: no Ray, run in-process). DataError for an empty or malformed address."""
    if value is None:
        return None
    v = value.strip()
    if v == "local":
        return ClusterSpec(None, num_cpus)
    if v == "auto" or v.startswith("ray://"):
        return ClusterSpec(v, num_cpus)
    host, sep, port = v.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise DataError(f"--ray {value!r}: expected local, auto, HOST:PORT or ray://HOST:PORT")
    return ClusterSpec(v, num_cpus)


_H2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + b"\x00\x00\x00\x04\x00\x00\x00\x00\x00"  # + empty SETTINGS


def check_reachable(spec: ClusterSpec, timeout_s: float = 5.0) -> None:
    """For ``HOST:PORT`` / ``ray://HOST:PORT``: DataError unless a gRPC server answers there within
    ``timeout_s`` (a Ray head's GCS and its Ray Client server are gRPC: to the HTTP/2 preface they
    reply with a SETTINGS frame), so that a wrong address fails in seconds with one line -- ray.init
    would retry it for ever, printing a warning every few seconds. ``local`` and ``auto``: nothing to
    check (``auto`` with no cluster on this machine fails at once in ray.init)."""
    import socket

    if spec.address is None or spec.address == "auto":
        return
    host, _, port = spec.address.removeprefix("ray://").rpartition(":")
    hint = "start one with `ray start --head` or give another address"
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s) as s:
            s.settimeout(timeout_s)
            s.sendall(_H2_PREFACE)
            head = b""
            while len(head) < 9 and (chunk := s.recv(9 - len(head))):
                head += chunk
    except TimeoutError:
        raise DataError(f"--ray {spec.label}: something is there but it does not answer as a Ray head; "
                        f"{hint}") from None
    except OSError as e:
        raise DataError(f"--ray {spec.label}: no Ray head answers there ({e.strerror or type(e).__name__}); "
                        f"{hint}") from None
    if len(head) < 9 or head[3] != 0x04:  # an HTTP/2 frame header whose type is SETTINGS
        raise DataError(f"--ray {spec.label}: the server there is not a Ray head (no gRPC reply); {hint}")


def import_ray() -> Any:
    """The ray module, or a DataError saying how to install it."""
    try:
        import ray
    except ImportError:
        raise DataError(INSTALL_HINT) from None
    return ray


@contextlib.contextmanager
def ray_cluster(spec: ClusterSpec) -> Iterator[Any]:
    """Join (or start, for ``local``) the cluster; yield the ray module; shut down what was started here.

    A cluster already initialised in this process (a test's ``ray.init``) is used as it is and left
    running. The local cluster listens on 127.0.0.1 only and starts no dashboard."""
    ray = import_ray()
    if ray.is_initialized():
        yield ray
        return
    check_reachable(spec)
    kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False,
                              "configure_logging": False}
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    if spec.address is None:
        kwargs.update(num_cpus=spec.num_cpus, _node_ip_address="127.0.0.1")
    else:
        kwargs.pop("include_dashboard")
        kwargs["address"] = spec.address
    try:
        ray.init(**kwargs)
    except (ConnectionError, RuntimeError, ValueError) as e:
        raise DataError(f"--ray {spec.label}: cannot join the cluster ({e})") from None
    try:
        yield ray
    finally:
        ray.shutdown()
