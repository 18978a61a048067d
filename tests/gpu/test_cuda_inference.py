"""CUDA inference sessions against PyTorch fp32 on the CPU: outputs and the metrics that decide.

For fp32 (TF32 off), fp16 and bf16, each with and without a CUDA graph: the demo model on eight
prepared frames of the demo drive through :func:`core.runio.evaluate_frames`, the CUDA session's
vehicle AP, vehicle F-score and free-space IoU within :data:`core.inference.choice.TOLERANCE` of the
CPU run's (the rule ``radarviz eval`` applies to every backend), and its probabilities close to them.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from core.inference.choice import TOLERANCE, passes
from core.inference.parity import ParityAccumulator
from core.runio import SessionForward, evaluate_frames, make_forward, pooled_f

# the largest |p - p_ref| of a foreground class probability or p_occ over the frames, per precision
PROB_BOUND = {"fp32": 1e-3, "fp16": 2e-2, "bf16": 6e-2}


def _entry(result: dict) -> dict:
    return {"vehicle_ap": result["detection"]["ap"]["vehicle"], "vehicle_f": pooled_f(result["detection"], "vehicle"),
            "freespace_iou": result["freespace"]["iou"]}


@pytest.fixture(scope="module")
def cpu_reference(demo_frames):
    from core.model import load_checkpoint
    from core.model.checkpoint import bundled_checkpoint

    model, _ = load_checkpoint(bundled_checkpoint())
    model.eval()
    cfg, frames = demo_frames
    outputs: list[dict[str, np.ndarray]] = []
    fwd = make_forward(model, "fp32")

    def keep(x):
        out = fwd(x)
        outputs.append({k: v.numpy() for k, v in out.items()})
        return out
    return model, evaluate_frames(keep, frames, cfg), outputs


@pytest.mark.parametrize("graph", [True, False], ids=["graph", "eager"])
@pytest.mark.parametrize("precision", ["fp32", "fp16", "bf16"])
def test_cuda_session_matches_cpu_fp32(precision, graph, demo_frames, cpu_reference):
    from core.inference.torch_backend import cuda_session

    model, ref, ref_outputs = cpu_reference
    cfg, frames = demo_frames
    session = cuda_session(model, precision, graph=graph)
    acc = ParityAccumulator()
    seen: list[int] = []

    def fwd(x):
        out = session.run(x.numpy())
        acc.process(ref_outputs[len(seen)], out)
        seen.append(1)
        return {k: torch.from_numpy(v) for k, v in out.items()}

    got = evaluate_frames(SessionForward(fwd, session), frames, cfg)
    par = acc.result()
    assert session.device == "cuda" and session.graphed == graph
    assert par["n_frames"] == len(frames) == got["n_frames"]
    assert par["cls_prob_max_abs"] <= PROB_BOUND[precision], par
    assert par["p_occ_max_abs"] <= PROB_BOUND[precision], par
    e, r = _entry(got), _entry(ref)
    assert passes(e, r), f"{precision} graph={graph}: {e} against CPU fp32 {r} (tolerance {TOLERANCE})"


def test_the_app_settings_run_on_cuda_where_there_is_one():
    """``load_session`` on a CUDA machine: torch bf16 / fp16 are CUDA sessions with a graph, fp32 stays on the CPU."""
    from core.inference import load_session
    from core.model import load_checkpoint
    from core.model.checkpoint import bundled_checkpoint

    model, _ = load_checkpoint(bundled_checkpoint())
    model.eval()
    for p in ("bf16", "fp16"):
        s = load_session(model, backend="torch", precision=p, probs=True)
        out = s.run(np.zeros((1, 5, 800, 800), np.float32))
        assert s.device == "cuda" and set(out) >= {"cls", "reg", "occ", "prob", "p_occ"}
        assert all(np.isfinite(v).all() for v in out.values())
    assert load_session(model, backend="torch", precision="fp32").device == "cpu"
