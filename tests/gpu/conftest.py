"""GPU tests (marker ``gpu``): every test here is skipped, with the reason, where no CUDA device is usable.

``make gpu-check`` runs them with the GPU benchmark and prints one table (tests/gpu/check.py); the CPU
suite collects them too and skips them.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from core.bench.gpu import no_cuda_reason

NO_CUDA = no_cuda_reason()
ROOT = Path(__file__).resolve().parents[2]
DEMO = ROOT / "sessions" / "demo"


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if "tests/gpu/" in str(item.fspath).replace("\\", "/"):
            item.add_marker(pytest.mark.gpu)
            if NO_CUDA is not None:
                item.add_marker(pytest.mark.skip(reason=f"no GPU: {NO_CUDA}"))


@pytest.fixture(scope="session")
def demo_frames():
    """Eight labelled frames of the demo drive, prepared as for evaluation (every 20th frame)."""
    from core.model import load_checkpoint
    from core.model.checkpoint import bundled_checkpoint
    from core.runio import open_data, prepared_frames

    _, cfg = load_checkpoint(bundled_checkpoint())
    seq, name = open_data(str(DEMO))
    return cfg, list(prepared_frames(seq, cfg, range(0, len(seq), 20), name))[:8]
