"""``radarviz export``: the inference form as ONNX (checked against PyTorch), INT8 models, and every
backend x precision measured on the same held-out frames.

    radarviz export --checkpoint CKPT [--out DIR] [--calib-frames N] [--eval-frames M] [--data SOURCE]
                    [--backend torch,openvino,onnxruntime] [--precision fp32,bf16,int8]
                    [--ray auto|ADDRESS|local]

Writes into DIR (default ``exports/<checkpoint stem>``), atomically (temp folder, then rename):
``model.onnx`` (the inference form of :mod:`core.inference.deploy`: batch norm folded, heads as
convs + DepthToSpace; opset 17, dynamic batch axis, input x, outputs cls / reg / occ),
``model_int8.onnx`` (ONNX Runtime QDQ int8, what TensorRT takes for explicit int8) when the
onnxruntime backend is measured, ``model_int8_openvino.xml/.bin`` (NNCF int8 IR) when openvino is,
and ``export.json`` with the ONNX parity check, every setting's latency (median forward through
:func:`core.inference.load_session`), its output parity against PyTorch fp32 and its vehicle AP /
F-score / free-space IoU on the held-out frames.

Inputs for the parity check, calibration and held-out evaluation are *real* frames: the ``--data``
source (default: the synthetic world, ``synthetic:urban:seed=201``) prepared as for training, the
first N frames for calibration (inputs only), the following M labelled frames held out.

``--ray``: each backend x precision is one Ray task (:func:`measure_setting`: build, INT8 calibration,
latency, parity, metrics), the model and frames sent once through Ray's object store, the int8 files
sent back as bytes; the folder is written by this process as without Ray. A calibration is not split
over tasks: each backend's calibrator needs every calibration frame in one process (torch.ao's
histogram observers re-bin as their range grows, ONNX Runtime's ``quantize_static`` and NNCF's
``nncf.quantize`` read the whole data set through their own reader, with no merge of partial
statistics), so a split would change the int8 model. Latencies measured in tasks that run side by side
share the node; export.json names the cluster (``cluster``).
"""

from __future__ import annotations

import argparse
import json
import sys
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable
from typing import Sequence as Seq

import numpy as np
import torch
from torch import nn

from core.cli import run_cli
from core.errors import DataError
from core.fsio import atomic_write
from core.inference.deploy import OPSET, OUTPUTS, write_onnx
from core.model.net import NVRadarNet

if TYPE_CHECKING:
    from core.inference import InferenceSession

__all__ = ["add_arguments", "run", "quantize_int8", "export_onnx", "check_onnx", "onnx_int8", "correlation",
           "OPSET"]


class _DictOut(nn.Module):
    def __init__(self, inner: nn.Module) -> None:
        super().__init__()
        self.inner = inner

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        return dict(zip(OUTPUTS, self.inner(x)))


def quantize_int8(model: NVRadarNet, calib_inputs: Seq[torch.Tensor]) -> nn.Module:
    """The PyTorch backend's INT8 model (:func:`core.inference.torch_backend.quantize_int8`: torch.ao
    FX static quantization of the inference form, oneDNN kernels, logit convs fp32), calibrated on
    ``calib_inputs`` (each (1,5,H,W) float, real rasterised frames), as a module returning the
    {"cls", "reg", "occ"} dict of float logits. The input model is not modified."""
    from core.inference.torch_backend import quantize_int8 as _q

    return _DictOut(_q(model, list(calib_inputs))).eval()


def correlation(a: torch.Tensor | np.ndarray, b: torch.Tensor | np.ndarray) -> float:
    """Pearson correlation of two arrays, flattened."""
    a = np.asarray(a, np.float64).ravel()
    b = np.asarray(b, np.float64).ravel()
    a, b = a - a.mean(), b - b.mean()
    den = np.sqrt((a * a).sum() * (b * b).sum())
    return float((a * b).sum() / den) if den > 0 else float("nan")


# --------------------------------------------------------------------------------------------- ONNX

def export_onnx(model: NVRadarNet, path: str | Path, size: int, opset: int = OPSET) -> Path:
    """Write the inference form of ``model`` as ONNX (:func:`core.inference.deploy.write_onnx`) and
    run the ONNX checker on it."""
    import onnx

    path = write_onnx(model, path, size, opset)
    onnx.checker.check_model(str(path))
    return path


def _ort_session(path: str | Path, threads: int | None = None) -> Any:
    from core.inference.onnxruntime_backend import ort_session

    return ort_session(path, threads)


def check_onnx(model: NVRadarNet, path: str | Path, inputs: Seq[torch.Tensor]) -> dict:
    """Run ONNX Runtime and PyTorch (the eager NVRadarNet) on the same inputs; max relative error per
    output (|a - b|max / |b|max) and whether all are within 1e-4."""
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
    the convs that write logits stay fp32 (:func:`core.inference.onnxruntime_backend.quantize_qdq`)."""
    from core.inference.onnxruntime_backend import quantize_qdq

    return quantize_qdq(fp32_path, out_path, [np.asarray(x, np.float32) for x in calib_inputs])


# ---------------------------------------------------------------------------------------------- CLI

def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--checkpoint", required=True, metavar="CKPT", help="checkpoint path or 'bundled'")
    p.add_argument("--out", default=None, metavar="DIR", help="output folder (default exports/<stem>)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output folder")
    p.add_argument("--data", default="synthetic:urban:seed=201", metavar="SOURCE",
                   help="frames for the parity check, calibration and held-out evaluation")
    p.add_argument("--calib-frames", type=int, default=16, metavar="N", help="calibration frames (inputs only)")
    p.add_argument("--eval-frames", type=int, default=16, metavar="M", help="held-out frames for F-score / AP")
    p.add_argument("--backend", default=None, metavar="B[,B...]",
                   help="inference backends to measure (default: every one available: torch, openvino, onnxruntime)")
    p.add_argument("--precision", default="fp32,bf16,int8", metavar="P[,P...]",
                   help="precisions to measure where a backend offers them")
    p.add_argument("--repeats", type=int, default=10, help="timed repetitions per latency")
    p.add_argument("--threads", type=int, default=None, help="torch / OpenVINO / ONNX Runtime threads")
    p.add_argument("--ray", default=None, metavar="auto|ADDRESS|local",
                   help="measure each backend x precision as a Ray task there (--threads CPUs each, default 1)")


def _time(fn: Callable[[], object], repeats: int) -> dict:
    from core.timing import time_fn

    t = time_fn("x", fn, repeats=repeats, warmup=2)
    return {"median_ms": t.median_ms, "p10_ms": t.p10_ms, "p90_ms": t.p90_ms, "repeats": t.repeats}


def _settings(args: argparse.Namespace) -> list[tuple[str, str]]:
    from core.inference import BACKENDS, checked_backends

    precs = [x.strip().lower() for x in str(args.precision).split(",") if x.strip()]
    if args.backend is None:
        names = [n for n, b in BACKENDS.items() if b.available()[0]]
    else:
        names = checked_backends(args.backend)
    out = [(n, p) for n in names for p in precs if p in BACKENDS[n].precisions()]
    if ("torch", "fp32") not in out:
        out.insert(0, ("torch", "fp32"))  # the reference of every comparison
    return out


def run(args: argparse.Namespace) -> int:
    from core.fsio import atomic_dir, check_replaceable
    from core.inference.choice import TOLERANCE
    from core.runio import load_model, open_data, prepared_frames
    from core.timing import matmul_gflops, print_table

    if args.threads:
        torch.set_num_threads(args.threads)
    model, cfg, ckpt = load_model(args.checkpoint)  # DataError (exit 2) before anything is written
    out = Path(args.out) if args.out else Path("exports") / ckpt.stem
    check_replaceable(out, args.overwrite, kind="onnx")
    if args.calib_frames < 1 or args.eval_frames < 1:
        raise DataError("--calib-frames and --eval-frames must be at least 1")
    from core.cluster.connect import parse_spec

    args.cluster = parse_spec(args.ray)
    settings = _settings(args)
    seq, src = open_data(args.data)
    n_need = args.calib_frames + args.eval_frames
    frames = list(prepared_frames(seq, cfg, range(min(len(seq), n_need)), src))
    if len(frames) < 2:
        raise DataError(f"needs at least 2 labelled frames, found {len(frames)}", path=src)
    n_cal = min(args.calib_frames, max(1, len(frames) // 2))
    calib, held = frames[:n_cal], frames[n_cal:]
    print(f"frames: {len(calib)} calibration + {len(held)} held out from {src}", flush=True)
    size = cfg.grid.size_px
    cal = [f.x[None] for f in calib]
    report: dict = {"checkpoint": str(ckpt), "input": [1, cfg.model.in_channels, size, size], "opset": OPSET,
                    "data": src, "cluster": None if args.cluster is None else args.cluster.label, "calib_frames": len(calib), "held_out_frames": len(held), "latency_ms": {},
                    "metrics": {}, "parity": {}}
    with atomic_dir(out, args.overwrite, kind="onnx") as tmp:
        onnx_path = export_onnx(model, tmp / "model.onnx", size)
        parity = check_onnx(model, onnx_path, [torch.from_numpy(f.x)[None] for f in held[:3]])
        report["onnx_parity"] = parity
        print(f"onnx: max relative error {max(parity['max_rel_err'].values()):.2e} "
              f"({'ok' if parity['ok'] else 'ABOVE 1e-4'})", flush=True)
        for name, m in zip((f"{b} {p}" for b, p in settings), _measure_all(args, settings, model, cfg, cal, held)):
            for key in ("build_s", "latency_ms", "parity", "metrics"):
                report.setdefault(key, {})[name] = m[key]
            for fname, data in m["files"].items():
                atomic_write(tmp / fname, data)
        report["matmul_gflops"] = matmul_gflops()
        rows = _compare_rows(report)
        int8 = [k for k in report["metrics"] if k.endswith(" int8")]
        ok = [k for k in int8 if report["metrics"][k]["passes"]]
        if ok:
            report["int8_choice"] = min(ok, key=lambda k: report["latency_ms"][k]["median_ms"])
        from core.metrics.report import to_jsonable

        atomic_write(tmp / "export.json", json.dumps(to_jsonable(report), indent=1))
    print_table(f"export {ckpt.name} at {size}x{size} ({len(held)} held-out frames; relative errors against "
                f"PyTorch fp32 eager; matmul {report['matmul_gflops']:.0f} GFLOP/s in this run)", rows,
                ["setting", "median ms", "p10-p90 ms", "cls rel", "reg rel", "occ rel", "vehicle AP", "vehicle F",
                 "fs IoU", "parity"])
    if "int8_choice" in report:
        print(f"int8: {report['int8_choice']} is the fastest that keeps vehicle AP, F and free-space IoU "
              f"within {TOLERANCE} of fp32")
    elif int8:
        print(f"int8: no int8 setting keeps vehicle AP, F and free-space IoU within {TOLERANCE} of fp32")
    print(f"export: {out}", flush=True)
    return 0


def measure_setting(setting: tuple[str, str], *, model: NVRadarNet, cfg: Any, cal: list[np.ndarray], held: list,
                    repeats: int, threads: int | None) -> dict:
    """One backend x precision, whole: its session built (int8: calibrated on *all* of ``cal`` in this
    process, as one calibration must be), the median latency of ``repeats`` forwards of ``cal[0]``,
    its parity against PyTorch fp32 and its metrics on ``held``; the int8 files it built. The same
    function runs in this process or as a Ray task (``--ray``): the settings are independent, so the
    split is exact (latencies aside: tasks measured side by side share the node)."""
    import time

    from core.runio import compared_forward, evaluate_frames, pooled_f

    if threads:
        torch.set_num_threads(threads)
    backend, precision = setting
    t0 = time.perf_counter()
    fwd, acc, _ = compared_forward(model, backend, precision, cal if precision == "int8" else None)
    build_s = time.perf_counter() - t0
    latency = _time(partial(fwd.session.run, cal[0]), repeats)
    with torch.inference_mode():
        res = evaluate_frames(fwd, held, cfg)
    d = res["detection"]
    return {"build_s": build_s, "latency_ms": latency, "parity": acc.result(),
            "metrics": {"vehicle_ap": d["ap"]["vehicle"], "vehicle_fscore": d["fscore"]["vehicle"],
                        "vehicle_f": pooled_f(d, "vehicle"), "map": d["map"], "freespace_iou": res["freespace"]["iou"]},
            "files": _artifacts(fwd.session)}


def _measure_all(args: argparse.Namespace, settings: list[tuple[str, str]], model: NVRadarNet, cfg: Any,
                 cal: list[np.ndarray], held: list) -> list[dict]:
    """:func:`measure_setting` of every setting, in order: here one after another, or (``--ray``) one Ray
    task each with ``--threads`` CPUs (default 1), model and frames sent once through the object store."""
    shared = {"model": model, "cfg": cfg, "cal": cal, "held": held, "repeats": args.repeats, "threads": args.threads}
    if args.cluster is None:
        out = []
        for setting in settings:
            out.append(measure_setting(setting, **shared))
            print(f"{' '.join(setting)}: {out[-1]['latency_ms']['median_ms']:.1f} ms", flush=True)
        return out
    from core.cluster.tasks import map_tasks

    shared["threads"] = args.threads or 1
    out, times = map_tasks(args.cluster, measure_setting, settings, num_cpus=args.threads or 1, shared=shared,
                           progress=lambda d, n: print(f"export: {d}/{n} settings measured on ray "
                                                       f"{args.cluster.label}", flush=True))
    print(f"export: {times.tasks} Ray tasks in {times.wall_s:.1f} s (latencies measured side by side)", flush=True)
    return out


def _compare_rows(report: dict) -> list[dict]:
    """Mark each setting's metrics as passing against torch fp32 (``passes``); -> the table rows."""
    from core.inference.choice import passes

    ref = report["metrics"]["torch fp32"]
    rows = []
    for name, m in report["metrics"].items():
        lat, par = report["latency_ms"][name], report["parity"][name]
        m["passes"] = passes(m, ref)
        rows.append({"setting": name, "median ms": lat["median_ms"],
                     "p10-p90 ms": f"{lat['p10_ms']:.1f}-{lat['p90_ms']:.1f}",
                     "cls rel": par["heads"]["cls"]["rel"], "reg rel": par["heads"]["reg"]["rel"],
                     "occ rel": par["heads"]["occ"]["rel"], "vehicle AP": m["vehicle_ap"],
                     "vehicle F": m["vehicle_f"], "fs IoU": m["freespace_iou"],
                     "parity": "pass" if m["passes"] else "FAIL"})
    return rows


def _artifacts(session: InferenceSession) -> dict[str, bytes]:
    """The int8 model files a session built, by file name (ONNX QDQ for TensorRT / ONNX Runtime,
    OpenVINO IR): bytes, so a Ray task can send them back to the driver that writes the folder."""
    import tempfile

    from core.inference.onnxruntime_backend import OnnxRuntimeSession
    from core.inference.openvino_backend import OpenVINOSession

    if session.precision != "int8":
        return {}
    if isinstance(session, OnnxRuntimeSession):
        return {"model_int8.onnx": session.onnx_bytes}
    if isinstance(session, OpenVINOSession):
        import openvino as ov

        with tempfile.TemporaryDirectory(prefix="radarviz-ov-") as t:
            ov.save_model(session.ov_model, str(Path(t) / "model_int8_openvino.xml"))
            return {p.name: p.read_bytes() for p in sorted(Path(t).iterdir())}
    return {}


def main(argv: list[str] | None = None) -> int:
    return run_cli("export", add_arguments, run, __doc__, argv)


if __name__ == "__main__":
    sys.exit(main())
