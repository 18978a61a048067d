"""Shared pieces of the fuzz suite: count the cases each reader ran and check how each case ended.

Every fuzz test hands a mutated input to one reader through :func:`outcome` (the fixture ``fuzz``).
A case may end in a DataError, in a reported skip (a ``SkippedRecordWarning`` the reader emitted), or in
data; data is walked and must hold no non-finite float. Any other exception, and any other warning
(a numpy RuntimeWarning from garbage values, say), fails the test. The terminal summary
prints, per reader, how many cases ran, how each ended, and the time spent.
"""

from __future__ import annotations

import dataclasses
import math
import time
import warnings
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from core.errors import DataError, SkippedRecordWarning

_COUNTS: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))
_TIME: dict[str, float] = defaultdict(float)


def assert_finite(value: Any, where: str = "output") -> None:
    """Fail when ``value`` (arrays, dataclasses, dicts, sequences, floats) holds a NaN or inf."""
    if isinstance(value, np.ndarray):
        if value.dtype.kind in "fc" and value.size and not np.isfinite(value).all():
            raise AssertionError(f"non-finite values in {where}")
    elif isinstance(value, float):
        if not math.isfinite(value):
            raise AssertionError(f"non-finite value in {where}")
    elif dataclasses.is_dataclass(value) and not isinstance(value, type):
        for f in dataclasses.fields(value):
            assert_finite(getattr(value, f.name), f"{where}.{f.name}")
    elif isinstance(value, dict):
        for k, v in value.items():
            assert_finite(v, f"{where}[{k!r}]")
    elif isinstance(value, list | tuple):
        for i, v in enumerate(value):
            assert_finite(v, f"{where}[{i}]")
    elif hasattr(value, "detach") and hasattr(value, "isfinite"):       # a torch tensor
        if value.is_floating_point() and not bool(value.isfinite().all()):
            raise AssertionError(f"non-finite values in {where}")


def outcome(reader: str, fn: Callable[[], Any], check: Callable[[Any], None] | None = None) -> str:
    """Run one fuzz case of ``reader``; return "error", "skip" or "data" (see the module docstring).

    ``check`` receives the data of a case that ended in data, to walk what a lazy reader returns
    (frames of a sequence, ...); it defaults to :func:`assert_finite` on the return value.
    """
    t0 = time.perf_counter()
    kind = "data"
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            value = fn()
            (check or assert_finite)(value)
        others = [w for w in caught if not issubclass(w.category, SkippedRecordWarning | DeprecationWarning)]
        if others:
            raise AssertionError(f"{reader}: a warning that is not a reported skip: "
                                 f"{others[0].category.__name__}: {others[0].message}")
        if any(issubclass(w.category, SkippedRecordWarning) for w in caught):
            kind = "skip"
    except DataError:
        kind = "error"
    finally:
        _TIME[reader] += time.perf_counter() - t0
    _COUNTS[reader][kind] += 1
    return kind


@pytest.fixture
def fuzz() -> Callable[..., str]:
    return outcome


def pytest_terminal_summary(terminalreporter: Any) -> None:
    if not _COUNTS:
        return
    tr = terminalreporter
    tr.section("fuzz cases per reader")
    total = 0
    for reader in sorted(_COUNTS):
        c = _COUNTS[reader]
        n = sum(c.values())
        total += n
        tr.write_line(f"{reader:<24} {n:6d} cases  ({c['error']} DataError, {c['skip']} reported skip, "
                      f"{c['data']} data)  {_TIME[reader]:7.1f} s")
    tr.write_line(f"{'all readers':<24} {total:6d} cases  {sum(_TIME.values()):7.1f} s")


def mutated_bag(bag: Path, how: str, pos: float, bit: int, n: int) -> None:
    """Damage a bag in place: its storage file (the bag itself, or the .mcap / .db3 in a ROS 2 bag
    folder) truncated at ``pos`` (0..1 of its length), one ``bit`` flipped there, or ``n`` bytes
    overwritten there (``how``: "truncate", "flip", "overwrite")."""
    f = bag if bag.is_file() else next(q for q in sorted(bag.iterdir()) if q.suffix in (".mcap", ".db3"))
    b = bytearray(f.read_bytes())
    i = min(int(pos * len(b)), len(b) - 1)
    if how == "truncate":
        b = b[:i]
    elif how == "flip":
        b[i] ^= 1 << bit
    else:
        b[i:i + n] = bytes([(bit * 37 + k * 101) % 256 for k in range(len(b[i:i + n]))])
    f.write_bytes(bytes(b))
