"""Test support for the Ray tests: a task wrapper that kills its worker process on the first attempt.

Ray workers import task functions by module name, so this lives in an importable module (the tests'
ray.init puts the repository root on the workers' PYTHONPATH); production code never refers to it.
"""

from __future__ import annotations

import importlib
import os
from typing import Any


def die_once(item: Any, *, target: str, marker: str, **shared: Any) -> Any:
    """``target`` ("module:function") on ``item``; the first call of all (the one that creates ``marker``)
    ends its worker process at once instead, as a killed or crashed worker would."""
    try:
        fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        mod, name = target.split(":")
        return getattr(importlib.import_module(mod), name)(item, **shared)
    os.write(fd, str(os.getpid()).encode())
    os.close(fd)
    os._exit(1)


def fail_for_source(item: Any, *, target: str, source: int, **shared: Any) -> Any:
    """``target`` ("module:function") on ``item``, except for the items of ``source`` (``item.source``):
    those raise, as an interrupted driver would leave them unfinished."""
    if item.source == source:
        raise RuntimeError(f"stopped at source {source}")
    mod, name = target.split(":")
    return getattr(importlib.import_module(mod), name)(item, **shared)
