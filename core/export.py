"""``radarviz export``: ONNX export (checked against PyTorch) and INT8 static post-training quantization.

    radarviz export --checkpoint CKPT [--out DIR] [--calib-frames N] [--eval-frames M] [--data SOURCE]
                    [--backend torch|onnxruntime|both]

Writes into DIR (default ``exports/<checkpoint stem>``), atomically (temp folder, then rename):
``model.onnx`` (opset 17, dynamic batch axis, outputs cls / reg / occ), ``model_int8.onnx`` when the
ONNX Runtime quantizer is measured, and ``export.json`` with the parity check, latencies and the fp32
vs INT8 F-score / AP on the same held-out frames.

Inputs for the parity check, calibration and held-out evaluation are *real* frames: the ``--data``
source (default: the synthetic world, ``synthetic:urban:seed=201``) prepared as for training, the
first N frames for calibration (inputs only), the following M labelled frames held out.

INT8 (:func:`quantize_int8`): torch.ao FX graph mode static quantization (x86 / oneDNN kernels) of
the encoder (conv + batch norm + ReLU fused, per-channel weights, histogram observers on the
activations), with every head kept in fp32: the quantized ConvTranspose2d of this torch build gives
wrong outputs, and the heads are < 5 % of the FLOPs. The same calibration frames also drive ONNX
Runtime's ``quantize_static`` (QDQ, per-channel, transposed convs excluded) when the backend is
``onnxruntime`` or ``both``; the faster of the two that keeps accuracy is reported.
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
import time
from pathlib import Path
from typing import Callable, Sequence as Seq

import numpy as np
import torch
from torch import nn

from core.cli import run_cli
from core.errors import DataError

__all__ = ["add_arguments", "run", "quantize_int8", "export_onnx", "check_onnx", "onnx_int8",
           "EncoderPart", "Int8Model", "correlation", "OPSET"]

OPSET = 17
OUTPUTS = ("cls", "reg", "occ")


class EncoderPart(nn.Module):
    """The encoder of an NVRadarNet: x (B,5,H,W) -> (f4 (B,c2,H/4,W/4), f16 (B,c6,H/16,W/16)).

    A traceable module (no input checks) sharing the model's layers; what FX quantizes.
    """

    def __init__(self, net: nn.Module) -> None:
        super().__init__()
        self.stem, self.block2, self.block3 = net.stem, net.block2, net.block3
        self.block4, self.block5, self.block6 = net.block4, net.block5, net.block6

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        f4 = self.block3(self.block2(self.stem(x)))
        f16 = self.block6(self.block5(self.block4(f4)))
        return f4, f16


def heads(net: nn.Module, f4: torch.Tensor, f16: torch.Tensor) -> dict[str, torch.Tensor]:
    """The three heads of an NVRadarNet on float encoder features (as NVRadarNet.forward)."""
    o = net.occ_mid(net.occ_up1(f16) + net.occ_skip(f4))
    return {"cls": net.cls_head(f16), "reg": net.reg_head(f16), "occ": net.occ_up2(o)}


class Int8Model(nn.Module):
    """INT8 encoder (a converted FX GraphModule) + fp32 heads; same call and output dict as NVRadarNet."""

    def __init__(self, net: nn.Module, q_encoder: nn.Module) -> None:
        super().__init__()
        self.net = net
        self.q_encoder = q_encoder
        self.cfg = getattr(net, "cfg", None)

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        if hasattr(self.net, "check_input"):
            self.net.check_input(x)
        f4, f16 = self.q_encoder(x)
        return heads(self.net, f4, f16)


def quantize_int8(model: nn.Module, calib_inputs: Seq[torch.Tensor], backend: str = "x86") -> Int8Model:
    """Static post-training INT8 quantization of ``model``'s encoder, calibrated on ``calib_inputs``
    (each (B,5,H,W) float, real rasterised frames); heads stay fp32. Returns a callable model giving the
    same {"cls", "reg", "occ"} dict of float logits. The input model is not modified."""
    import copy

    from torch.ao.quantization import get_default_qconfig_mapping
    from torch.ao.quantization.quantize_fx import convert_fx, prepare_fx

    if not calib_inputs:
        raise DataError("INT8 calibration needs at least one input frame")
    net = copy.deepcopy(model).eval().float()
    torch.backends.quantized.engine = backend
    enc = EncoderPart(net).eval()
    qmap = get_default_qconfig_mapping(backend)
    example = (calib_inputs[0],)
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # torch.ao deprecation notices; the API is what this torch offers
        prepared = prepare_fx(enc, qmap, example)
        for x in calib_inputs:
            prepared(x)
        q_enc = convert_fx(prepared)
    return Int8Model(net, q_enc).eval()


def correlation(a: torch.Tensor | np.ndarray, b: torch.Tensor | np.ndarray) -> float:
    """Pearson correlation of two arrays, flattened."""
    a = np.asarray(a, np.float64).ravel()
    b = np.asarray(b, np.float64).ravel()
    a, b = a - a.mean(), b - b.mean()
    den = np.sqrt((a * a).sum() * (b * b).sum())
    return float((a * b).sum() / den) if den > 0 else float("nan")


# --------------------------------------------------------------------------------------------- ONNX

class _TupleOut(nn.Module):
    def __init__(self, net: nn.Module) -> None:
        super().__init__()
        self.net = net

    def forward(self, x: torch.Tensor):
        f4, f16 = EncoderPart(self.net)(x)
        out = heads(self.net, f4, f16)
        return out["cls"], out["reg"], out["occ"]


def export_onnx(model: nn.Module, path: str | Path, size: int, opset: int = OPSET) -> Path:
    """Write ``model`` as ONNX: input "x" (B,5,size,size) with a dynamic batch axis, outputs cls/reg/occ."""
    path = Path(path)
    wrapper = _TupleOut(model).eval()
    c = getattr(getattr(model, "cfg", None), "in_channels", 5)
    x = torch.zeros(1, c, size, size)
    dyn = {"x": {0: "batch"}, **{k: {0: "batch"} for k in OUTPUTS}}
    # the TorchScript exporter: the torch.export-based one needs onnxscript, which is not a dependency here
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.onnx.export(wrapper, (x,), str(path), input_names=["x"], output_names=list(OUTPUTS),
                          opset_version=opset, dynamic_axes=dyn, dynamo=False, do_constant_folding=True)
    import onnx

    onnx.checker.check_model(str(path))
    return path


def _ort_session(path: str | Path, threads: int | None = None):
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.log_severity_level = 3
    if threads:
        so.intra_op_num_threads = threads
    return ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])


def check_onnx(model: nn.Module, path: str | Path, inputs: Seq[torch.Tensor]) -> dict:
    """Run ONNX Runtime and PyTorch on the same inputs; max relative error per output
    (|a - b|max / |b|max) and whether all are within 1e-4."""
    sess = _ort_session(path)
    worst = {k: 0.0 for k in OUTPUTS}
    for x in inputs:
        with torch.no_grad():
            ref = model(x)
        got = sess.run(list(OUTPUTS), {"x": x.numpy()})
        for k, g in zip(OUTPUTS, got):
            r = ref[k].numpy()
            rel = float(np.abs(g - r).max() / max(np.abs(r).max(), 1e-12))
            worst[k] = max(worst[k], rel)
    return {"max_rel_err": worst, "ok": all(v <= 1e-4 for v in worst.values()), "n_inputs": len(inputs)}


def onnx_int8(fp32_path: str | Path, out_path: str | Path, calib_inputs: Seq[torch.Tensor]) -> Path:
    """ONNX Runtime static quantization (QDQ, per-channel weights) calibrated on ``calib_inputs``;
    ConvTranspose nodes (the heads) stay fp32."""
    import onnx
    from onnxruntime.quantization import (CalibrationDataReader, QuantFormat, QuantType, quantize_static)
    from onnxruntime.quantization.shape_inference import quant_pre_process

    class Reader(CalibrationDataReader):
        def __init__(self) -> None:
            self._it = iter([{"x": x.numpy()} for x in calib_inputs])

        def get_next(self):
            return next(self._it, None)

    m = onnx.load(str(fp32_path))
    exclude = [n.name for n in m.graph.node if n.op_type == "ConvTranspose"]
    pre = Path(out_path).with_suffix(".pre.onnx")
    try:
        quant_pre_process(str(fp32_path), str(pre), skip_symbolic_shape=True)
        src = pre
    except Exception:  # pre-processing is an optimisation only
        src = Path(fp32_path)
    quantize_static(str(src), str(out_path), Reader(), quant_format=QuantFormat.QDQ, per_channel=True,
                    activation_type=QuantType.QInt8, weight_type=QuantType.QInt8, nodes_to_exclude=exclude)
    pre.unlink(missing_ok=True)
    return Path(out_path)


# ---------------------------------------------------------------------------------------------- CLI

def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--checkpoint", required=True, metavar="CKPT", help="checkpoint path or 'bundled'")
    p.add_argument("--out", default=None, metavar="DIR", help="output folder (default exports/<stem>)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output folder")
    p.add_argument("--data", default="synthetic:urban:seed=201", metavar="SOURCE",
                   help="frames for the parity check, calibration and held-out evaluation")
    p.add_argument("--calib-frames", type=int, default=16, metavar="N", help="calibration frames (inputs only)")
    p.add_argument("--eval-frames", type=int, default=16, metavar="M", help="held-out frames for F-score / AP")
    p.add_argument("--backend", choices=("torch", "onnxruntime", "both"), default="both",
                   help="INT8 quantizers to build and measure")
    p.add_argument("--repeats", type=int, default=10, help="timed repetitions per latency")
    p.add_argument("--threads", type=int, default=None, help="torch / ONNX Runtime threads")


def _time(fn: Callable[[], object], repeats: int) -> dict:
    from core.bench.common import time_fn

    t = time_fn("x", fn, repeats=repeats, warmup=2)
    return {"median_ms": t.median_ms, "p10_ms": t.p10_ms, "p90_ms": t.p90_ms, "repeats": t.repeats}


def run(args: argparse.Namespace) -> int:
    from core.bench.common import matmul_gflops, print_table
    from core.evaluate import atomic_dir, check_out_dir, evaluate_frames, load_model, open_data, prepared_frames

    if args.threads:
        torch.set_num_threads(args.threads)
    model, cfg, ckpt = load_model(args.checkpoint)  # DataError (exit 2) before anything is written
    out = Path(args.out) if args.out else Path("exports") / ckpt.stem
    check_out_dir(out, args.overwrite)
    if args.calib_frames < 1 or args.eval_frames < 1:
        raise DataError("--calib-frames and --eval-frames must be at least 1")
    seq, src = open_data(args.data)
    n_need = args.calib_frames + args.eval_frames
    frames = list(prepared_frames(seq, cfg, range(min(len(seq), n_need)), src))
    if len(frames) < 2:
        raise DataError(f"needs at least 2 labelled frames, found {len(frames)}", path=src)
    n_cal = min(args.calib_frames, max(1, len(frames) // 2))
    calib, held = frames[:n_cal], frames[n_cal:]
    print(f"frames: {len(calib)} calibration + {len(held)} held out from {src}", flush=True)
    size = cfg.grid.size_px
    xs_cal = [torch.from_numpy(f.x)[None] for f in calib]
    report: dict = {"checkpoint": str(ckpt), "input": [1, cfg.model.in_channels, size, size], "opset": OPSET,
                    "data": src, "calib_frames": len(calib), "held_out_frames": len(held)}
    rows = []
    with atomic_dir(out, args.overwrite) as tmp:
        onnx_path = export_onnx(model, tmp / "model.onnx", size)
        parity = check_onnx(model, onnx_path, [torch.from_numpy(f.x)[None] for f in held[:3]])
        report["onnx_parity"] = parity
        print(f"onnx: max relative error {max(parity['max_rel_err'].values()):.2e} "
              f"({'ok' if parity['ok'] else 'ABOVE 1e-4'})", flush=True)
        x1 = xs_cal[0]
        fwd_fp32 = lambda: model(x1)  # noqa: E731
        variants: dict[str, Callable] = {}
        with torch.inference_mode():
            report["latency_ms"] = {"fp32 torch": _time(fwd_fp32, args.repeats)}
        variants["fp32 torch"] = lambda x: model(x)  # noqa: E731
        if args.backend in ("torch", "both"):
            t0 = time.perf_counter()
            q = quantize_int8(model, xs_cal)
            report["torch_int8_build_s"] = time.perf_counter() - t0
            with torch.inference_mode():
                report["latency_ms"]["int8 torch.ao"] = _time(lambda: q(x1), args.repeats)
            variants["int8 torch.ao"] = lambda x: q(x)  # noqa: E731
        sess32 = _ort_session(onnx_path, args.threads)
        report["latency_ms"]["fp32 onnxruntime"] = _time(lambda: sess32.run(None, {"x": x1.numpy()}), args.repeats)
        if args.backend in ("onnxruntime", "both"):
            q_path = onnx_int8(onnx_path, tmp / "model_int8.onnx", xs_cal)
            sess8 = _ort_session(q_path, args.threads)
            report["latency_ms"]["int8 onnxruntime"] = _time(lambda: sess8.run(None, {"x": x1.numpy()}), args.repeats)

            def ort8(x, s=sess8):
                return {k: torch.from_numpy(v) for k, v in zip(OUTPUTS, s.run(list(OUTPUTS), {"x": x.numpy()}))}
            variants["int8 onnxruntime"] = ort8
        report["matmul_gflops"] = matmul_gflops()
        # accuracy on the held-out frames, and output correlation with fp32
        metrics = {}
        with torch.inference_mode():
            ref_out = [model(torch.from_numpy(f.x)[None]) for f in held[:4]]
        for name, fwd in variants.items():
            with torch.inference_mode():
                res = evaluate_frames(fwd, held, cfg)
                corr = {k: min(correlation(fwd(torch.from_numpy(f.x)[None])[k], r[k].detach())
                               for f, r in zip(held[:4], ref_out)) for k in OUTPUTS} if ref_out else {}
            d = res["detection"]
            metrics[name] = {"vehicle_ap": d["ap"]["vehicle"], "vehicle_fscore": d["fscore"]["vehicle"],
                             "vehicle_fscore_all": _pooled_f(d, "vehicle"), "map": d["map"],
                             "freespace_iou": res["freespace"]["iou"], "corr_with_fp32": corr}
            lat = report["latency_ms"].get(name, {})
            rows.append({"variant": name, "median ms": lat.get("median_ms", float("nan")),
                         "p10-p90 ms": f"{lat.get('p10_ms', float('nan')):.1f}-{lat.get('p90_ms', float('nan')):.1f}",
                         "vehicle AP": d["ap"]["vehicle"], "vehicle F": _pooled_f(d, "vehicle"),
                         "min corr": min(corr.values()) if corr else float("nan")})
        rows.append({"variant": "fp32 onnxruntime", "median ms": report["latency_ms"]["fp32 onnxruntime"]["median_ms"]})
        report["metrics"] = metrics
        int8 = [k for k in report["latency_ms"] if k.startswith("int8")]
        if int8:
            ok = [k for k in int8 if abs(metrics[k]["vehicle_ap"] - metrics["fp32 torch"]["vehicle_ap"]) <= 0.01
                  or np.isnan(metrics[k]["vehicle_ap"])]
            pick = min(ok or int8, key=lambda k: report["latency_ms"][k]["median_ms"])
            report["int8_choice"] = pick
        from core.metrics.report import to_jsonable

        (tmp / "export.json").write_text(json.dumps(to_jsonable(report), indent=1))
    print_table(f"export {ckpt.name} at {size}x{size} ({len(held)} held-out frames; matmul "
                f"{report['matmul_gflops']:.0f} GFLOP/s in this run)", rows,
                ["variant", "median ms", "p10-p90 ms", "vehicle AP", "vehicle F", "min corr"])
    if "int8_choice" in report:
        print(f"int8: using {report['int8_choice']} (fastest that keeps vehicle AP within 0.01 of fp32)")
    print(f"export: {out}", flush=True)
    return 0


def _pooled_f(det: dict, cls: str) -> float:
    """F-score of one class over all range bins (from the TP/FP/FN counts)."""
    c = det["counts"][cls]
    tp = sum(v["tp"] for v in c.values())
    fp = sum(v["fp"] for v in c.values())
    fn = sum(v["fn"] for v in c.values())
    return 2 * tp / (2 * tp + fp + fn) if tp + fp + fn else float("nan")


def main(argv: list[str] | None = None) -> int:
    return run_cli("export", add_arguments, run, __doc__, argv)


if __name__ == "__main__":
    sys.exit(main())
