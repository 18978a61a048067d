"""The frame cache of the app: one least-recently-used cache bounded in bytes for every stage's
results (:class:`ByteLRU`), the byte estimate of a cached value (:func:`footprint`), and the glibc
setting that gives freed frames back to the operating system (:func:`return_large_frees_to_os`)."""

from __future__ import annotations

import ctypes
import sys
from collections import Counter, OrderedDict
from typing import Any

import numpy as np

__all__ = ["ByteLRU", "SmallLRU", "footprint", "nbytes", "return_large_frees_to_os"]


def footprint(value: Any, *, max_depth: int = 8) -> dict[Any, int]:
    """Estimated memory of ``value`` as {owner: bytes}: numpy arrays count their whole base buffer
    (a view keeps it alive), torch tensors their storage, other objects ``sys.getsizeof``; walks
    dataclasses, dicts, lists / tuples / sets and objects' ``__dict__`` / ``__slots__`` (``max_depth``
    levels). Owners are identities, so a buffer shared by several values is counted once by
    :class:`ByteLRU` however many entries hold it."""
    out: dict[Any, int] = {}
    stack: list[tuple[Any, int]] = [(value, 0)]
    seen: set[int] = set()
    while stack:
        obj, depth = stack.pop()
        if id(obj) in seen:
            continue
        seen.add(id(obj))
        if isinstance(obj, np.ndarray):
            root = obj
            while isinstance(root.base, np.ndarray):
                root = root.base
            if root.base is None:
                out[id(root)] = int(root.nbytes)
            else:  # an array over a foreign buffer (bytes, mmap, torch): at least its own extent
                out[id(root.base)] = max(out.get(id(root.base), 0), int(root.nbytes))
            continue
        if _is_tensor(obj):
            storage = obj.untyped_storage()
            out[("storage", storage.data_ptr())] = int(storage.nbytes())
            continue
        out[id(obj)] = sys.getsizeof(obj)
        if depth >= max_depth or isinstance(obj, (str, bytes, bytearray, int, float, complex, bool, type(None),
                                                  type, _FunctionType, _ModuleType)):
            continue
        if isinstance(obj, dict):
            children = [*obj.keys(), *obj.values()]
        elif isinstance(obj, (list, tuple, set, frozenset)):
            children = list(obj)
        else:
            children = list(getattr(obj, "__dict__", {}).values())
            for name in getattr(type(obj), "__slots__", ()):
                if hasattr(obj, name):
                    children.append(getattr(obj, name))
        stack.extend((c, depth + 1) for c in children)
    return out


def nbytes(value: Any) -> int:
    """Estimated bytes of ``value`` (see :func:`footprint`)."""
    return sum(footprint(value).values())


_FunctionType, _ModuleType = type(footprint), type(sys)


def _is_tensor(obj: Any) -> bool:
    torch = sys.modules.get("torch")
    return torch is not None and isinstance(obj, torch.Tensor)


def return_large_frees_to_os(threshold_bytes: int = 1 << 20) -> bool:
    """Have glibc's malloc give every block of ``threshold_bytes`` or more its own mmap, so a freed
    frame array goes back to the OS (Linux; False where unavailable).

    glibc starts at 128 KiB but raises that threshold to the size of each large block freed (up to
    32 MiB), after which the frame arrays (0.5-15 MiB) come from the heap arenas of the server's many
    threads, and what an evicted cache entry frees stays in the process, so the server grows past its
    cache budget (docs/app.md, "Measurements behind the design"). A fixed threshold stops the raising."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    return bool(mallopt(-3, int(threshold_bytes)))  # -3: M_MMAP_THRESHOLD


class ByteLRU:
    """One least-recently-used cache over every stage, bounded by the bytes of what it holds.

    Entries are ``(stage, key) -> value``; each value's :func:`footprint` is taken on ``put``, and a
    buffer shared by several entries (a frame's LiDAR in the source frame and the corrected frame)
    is counted once. After a put, the least recently used entries of any stage go until the total
    is within ``max_bytes``; a value larger than the whole budget is not kept. Not thread safe (the
    Pipeline calls it under its lock).
    """

    def __init__(self, max_bytes: int) -> None:
        self.max_bytes = int(max_bytes)
        self.data: OrderedDict[tuple, tuple[Any, tuple]] = OrderedDict()  # (stage, key) -> (value, owners)
        self._owners: dict[Any, list[int]] = {}  # owner -> [entries holding it, bytes]
        self.bytes = 0
        self.evictions = 0

    def __len__(self) -> int:
        return len(self.data)

    def get(self, stage: str, key: tuple) -> tuple[bool, Any]:
        k = (stage, key)
        hit = self.data.get(k)
        if hit is None:
            return False, None
        self.data.move_to_end(k)
        return True, hit[0]

    def put(self, stage: str, key: tuple, value: Any) -> None:
        k = (stage, key)
        if k in self.data:
            self._drop(k)
        fp = footprint(value)
        new = sum(n for o, n in fp.items() if o not in self._owners)
        if new > self.max_bytes:
            return
        while self.data and self.bytes + new > self.max_bytes:
            self._drop(next(iter(self.data)))
            self.evictions += 1
            new = sum(n for o, n in fp.items() if o not in self._owners)
        for owner, n in fp.items():
            ref = self._owners.get(owner)
            if ref is None:
                self._owners[owner] = [1, n]
                self.bytes += n
            else:
                ref[0] += 1
        self.data[k] = (value, tuple(fp))

    def _drop(self, k: tuple) -> None:
        _, owners = self.data.pop(k)
        for owner in owners:
            ref = self._owners[owner]
            ref[0] -= 1
            if ref[0] == 0:
                del self._owners[owner]
                self.bytes -= ref[1]

    def clear(self) -> None:
        self.data.clear()
        self._owners.clear()
        self.bytes = 0

    def stage_counts(self) -> Counter:
        """Entries per stage."""
        return Counter(stage for stage, _ in self.data)


class SmallLRU:
    """A small count-bounded LRU for tables shared by every frame (not frame data)."""

    def __init__(self, size: int) -> None:
        self.size, self.data = size, OrderedDict[Any, Any]()

    def get(self, key: Any) -> tuple[bool, Any]:
        if key in self.data:
            self.data.move_to_end(key)
            return True, self.data[key]
        return False, None

    def put(self, key: Any, value: Any) -> None:
        self.data[key] = value
        self.data.move_to_end(key)
        while len(self.data) > self.size:
            self.data.popitem(last=False)
