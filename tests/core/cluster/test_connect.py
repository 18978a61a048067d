"""core.cluster: the --ray forms, and map_tasks on a local cluster (results in item order, shared values)."""

from __future__ import annotations

import pytest

from core.cluster.connect import ClusterSpec, parse_spec
from core.errors import DataError


def test_parse_spec_forms() -> None:
    assert parse_spec(None) is None
    assert parse_spec("local", 2) == ClusterSpec(None, 2)
    assert parse_spec("auto").address == "auto"
    assert parse_spec("10.0.0.5:6379").address == "10.0.0.5:6379"
    assert parse_spec("ray://head:10001").address == "ray://head:10001"
    for bad in ("", "head", "head:", ":6379", "head:99999", "head:port"):
        with pytest.raises(DataError):
            parse_spec(bad)


def test_map_tasks_in_item_order_with_shared_values() -> None:
    pytest.importorskip("ray")
    from core.cluster.tasks import map_tasks

    seen: list[tuple[int, int]] = []
    # a builtin: Ray workers import the task function by name, and a test module is not importable there
    out, times = map_tasks(ClusterSpec(None, 2), pow, list(range(7)), shared={"exp": 3},
                           progress=lambda d, n: seen.append((d, n)))
    assert out == [x ** 3 for x in range(7)]
    assert times.tasks == 7 and seen[-1] == (7, 7)
    assert [d for d, _ in seen] == sorted(d for d, _ in seen)
