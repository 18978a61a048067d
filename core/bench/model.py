"""``radarviz bench model``: the NVRadarNet forward pass on every backend x precision, against the floor.

Rows (800x800, full width, batch 1; ``--quick``: 256x256, width 0.25): the eager PyTorch fp32
forward of :class:`core.model.NVRadarNet` (the reference), every (backend, precision) that
:func:`core.inference.available` offers here through :func:`core.inference.load_session` (the same
sessions the app, ``radarviz eval`` and ``radarviz export`` run), the bundled demo model on the same
settings (800x800 only), and one bf16 channels-last training step (forward + loss + backward + AdamW).

The floor of a row is the network's FLOPs (analytic conv FLOPs, :func:`core.model.count_flops`)
over the GEMM peak of its precision measured in the same run (:func:`core.bench.common.matmul_peaks`:
fp32 and bf16 ``torch.mm``, int8 oneDNN quantized linear; 4096^3, before and after the rows, the
higher of the two). ``x floor`` = median / floor: 1.0 is the machine's matmul speed.
"""

from __future__ import annotations

import argparse
import warnings
from functools import partial
from typing import Any, Callable

import numpy as np
import torch

from core.bench.common import Timing, matmul_peaks, print_table, time_fn, write_json
from core.config import Config, Grid, ModelConfig, TrainConfig
from core.labels.targets import make_targets
from core.model import NVRadarNet, count_flops, count_parameters
from core.model.loss import NVRadarNetLoss, collate_targets
from core.model.net import to_channels_last
from core.types import Boxes

__all__ = ["main", "run_bench", "floor_dtype", "contention", "precision_note"]


def floor_dtype(precision: str) -> str:
    """The GEMM peak a precision is held against (fp16 on a GPU has no CPU floor: bf16 stands in)."""
    return {"fp32": "fp32", "bf16": "bf16", "fp16": "bf16", "int8": "int8"}[precision]


def precision_note(session: Any, cpu: Any = None) -> str:
    """What a session's precision really is on this CPU, for its row: "" when native; for OpenVINO
    what its convolutions ran at (its runtime model: "bf16 requested, ran f32" when the hint was
    dropped); "emulated" / "no VNNI" where the CPU lacks the instructions (core.inference.machine)."""
    from core.inference.machine import cpu_info, not_native

    cpu = cpu or cpu_info()
    why = not_native(session.backend, session.precision, cpu, cuda=session.device != "cpu")
    ran = session.conv_precisions() if hasattr(session, "conv_precisions") else {}
    want = {"bf16": {"bf16"}, "int8": {"u8", "i8"}, "fp32": {"f32"}}.get(session.precision, set())
    got = sum(n for p, n in ran.items() if p in want)
    total = sum(ran.values())
    if ran and session.precision != "fp32" and got == 0:
        return f"{session.precision} requested, ran {'/'.join(sorted(ran))}"
    parts = [f"{got} of {total} convs {'/'.join(sorted(want & set(ran)))}"] if ran and got < total else []
    if why is not None:
        parts.append("emulated: no AVX512_BF16 / AMX" if session.precision == "bf16" else "no VNNI / AMX: 16-bit pair sums")
    return "; ".join(parts)


def _frames(size: int, n: int, seed: int = 0) -> list[np.ndarray]:
    """n inputs (1,5,size,size) with about 10 000 * (size/800)^2 occupied pixels, as accumulated frames."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        x = np.zeros((1, 5, size, size), np.float32)
        idx = rng.integers(0, size, (max(200, int(10000 * (size / 800) ** 2)), 2))
        x[0][:, idx[:, 0], idx[:, 1]] = rng.random((5, len(idx)), dtype=np.float32)
        out.append(x)
    return out


def _targets(size: int, extent: float, seed: int = 0) -> dict[str, torch.Tensor]:
    rng = np.random.default_rng(seed)
    n = 30
    b = Boxes(center=np.c_[rng.uniform(-0.9 * extent, 0.9 * extent, (n, 2)), np.full(n, 0.8)],
              size=np.tile([4.5, 1.9, 1.6], (n, 1)), yaw=rng.uniform(-3, 3, n), label=rng.integers(0, 3, n))
    grid = Grid(size_px=size, extent_m=extent)
    occ = rng.integers(0, 4, (size // 2, size // 2)).astype(np.uint8)
    return collate_targets([make_targets(b, grid, freespace=occ)])


def _session_rows(label: str, model: NVRadarNet, x: np.ndarray, calib: list[np.ndarray], flops: float,
                  repeats: int, settings: list[tuple[str, str]]) -> list[tuple[str, str, Timing]]:
    """(label, precision, Timing) per setting; a setting that fails to build is reported, not fatal."""
    from core.inference import load_session

    out: list[tuple[str, str, Timing]] = []
    for backend, precision in settings:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                s = load_session(model, backend=backend, precision=precision,
                                 calib=calib if precision == "int8" else None)
        except Exception as e:  # noqa: BLE001 - one backend's failure must not hide the others
            print(f"{label} {backend} {precision}: not timed ({type(e).__name__}: {e})")
            continue
        t = time_fn(f"{label} {s.name}", partial(s.run, x), repeats=repeats, warmup=2, flops=flops)
        t.extra["note"] = precision_note(s)
        out.append((label, precision, t))
        del s
    return out


class _BusyPython:
    """A thread that runs pure Python (it holds the GIL between the interpreter's switch points), as
    the app's drawing does while the network stage runs on the prefetch thread."""

    def __enter__(self) -> "_BusyPython":
        import threading

        self._stop = threading.Event()

        def spin() -> None:
            while not self._stop.is_set():
                s = 0
                for i in range(20000):
                    s += i

        self._t = threading.Thread(target=spin, daemon=True)
        self._t.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._t.join()


def contention(model: NVRadarNet, x: np.ndarray, calib: list[np.ndarray], repeats: int = 5
               ) -> list[dict[str, Any]]:
    """The app's network stage pieces alone and beside a busy Python thread: eager PyTorch (the
    interpreter between layers), sessions (one native call), and the logits' reduction with torch ops
    (each op gives the GIL up and waits to get it back) against NumPy (core.inference.outputs)."""
    from core.config import Grid
    from core.inference import available, load_session
    from core.inference.outputs import reduce
    from core.model import decode

    grid = Grid(size_px=x.shape[-1], extent_m=100.0 * x.shape[-1] / 800)
    xt = torch.from_numpy(x)
    cases: list[tuple[str, Callable[[], object]]] = [("forward torch fp32 eager", partial(model, xt))]
    offered = available()
    for b, p in (("torch", "fp32"), ("openvino", "int8"), ("torch", "int8")):
        if (b, p) in offered:
            s = load_session(model, backend=b, precision=p, calib=calib if p == "int8" else None)
            cases.append((f"forward {s.name} session", partial(s.run, x)))
    with torch.inference_mode():
        out = {k: v.numpy() for k, v in model(xt).items()}
    ot = {k: torch.from_numpy(v) for k, v in out.items()}

    def reduce_torch() -> list[Boxes]:
        prob = torch.softmax(ot["cls"][0], 0)
        prob[1:].max(0)
        torch.softmax(ot["occ"][0], 0)[1]
        return decode(ot, grid, thresholds=(0.05,) * 3, max_boxes=4000)

    cases += [("reduce with torch ops", reduce_torch), ("reduce in NumPy", partial(reduce, out, grid, 0.05, 4000))]
    rows: list[dict[str, Any]] = []
    with torch.inference_mode():
        for name, fn in cases:
            alone = time_fn(name, fn, repeats=repeats, warmup=1)
            with _BusyPython():
                busy = time_fn(name, fn, repeats=repeats, warmup=1)
            rows.append({"case": name, "alone_ms": alone.median_ms, "busy_python_ms": busy.median_ms,
                         "slowdown": busy.median_ms / alone.median_ms})
    return rows


def run_bench(size: int = 800, width: float = 1.0, repeats: int = 5, *, demo: bool = True,
              train: bool = True) -> dict[str, Any]:
    from core.inference import available
    from core.inference.machine import cpu_info, not_native

    cpu = cpu_info()

    torch.manual_seed(0)
    cfg = Config(grid=Grid(size_px=size, extent_m=100.0 * size / 800), model=ModelConfig(width=width, input_size=size))
    model = NVRadarNet(cfg.model).eval()
    flops = float(count_flops(model, size))
    frames = _frames(size, 5)
    x, calib = frames[0], frames[1:]
    settings = available()
    peaks_before = matmul_peaks()
    timed: list[tuple[str, str, Timing]] = []
    with torch.inference_mode():
        xt = torch.from_numpy(x)
        timed.append(("full", "fp32", time_fn("full torch fp32 eager (reference)", partial(model, xt),
                                              repeats=repeats, warmup=2, flops=flops)))
    timed += _session_rows("full", model, x, calib, flops, repeats, settings)
    extra: dict[str, Any] = {}
    if demo and size == 800:
        from core.model import bundled_checkpoint, load_checkpoint

        path = bundled_checkpoint()
        if path.is_file():
            dm, dcfg = load_checkpoint(path)
            dm.eval()
            if dcfg.grid.size_px == size:
                dflops = float(count_flops(dm, size))
                extra["demo"] = {"width": dcfg.model.width, "gflops": dflops / 1e9}
                timed += _session_rows(f"demo (width {dcfg.model.width:g})", dm, x, calib, dflops, repeats, settings)
                extra["contention"] = contention(dm, x, calib, repeats)
    t_tr = None
    if train:
        xcl = torch.from_numpy(x).contiguous(memory_format=torch.channels_last)
        net = to_channels_last(NVRadarNet(cfg.model).train())
        crit = NVRadarNetLoss(TrainConfig(), cfg.freespace)
        opt = torch.optim.AdamW(list(net.parameters()) + list(crit.parameters()), lr=1e-4)
        tg = _targets(size, cfg.grid.extent_m)

        def step() -> None:
            with torch.autocast("cpu", dtype=torch.bfloat16):
                loss, _ = crit(net(xcl), tg)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
        t_tr = time_fn("full train step bf16 channels-last", step, repeats=max(3, repeats // 2), warmup=2,
                       flops=3 * flops)
        t_tr.extra["note"] = "emulated: no AVX512_BF16 / AMX" if not_native("torch", "bf16", cpu) else ""
    peaks_after = matmul_peaks()
    peaks = {k: max(peaks_before[k], peaks_after[k]) for k in peaks_before}
    ref_ms = timed[0][2].median_ms
    ov_bf16 = {lab: t.median_ms for lab, p, t in timed if t.name.endswith("openvino bf16")}
    rows: list[dict[str, Any]] = []
    for label, precision, t in timed + ([("full", "bf16", t_tr)] if t_tr is not None else []):
        f = t.extra["flops"]
        g = f / (t.median_ms * 1e-3) / 1e9
        dt = floor_dtype(precision)
        floor_ms = f / (peaks[dt] * 1e9) * 1e3
        r = {"case": t.name, "median_ms": t.median_ms, "p10_ms": t.p10_ms, "p90_ms": t.p90_ms, "GFLOP/s": g,
             "floor": f"{floor_ms:.1f} ({dt})", "floor_ms": floor_ms, "x_floor": t.median_ms / floor_ms,
             "note": t.extra.get("note", "")}
        if label == "full" and t is not t_tr:
            r["speedup_vs_eager"] = ref_ms / t.median_ms
        if precision == "bf16" and label in ov_bf16 and t is not t_tr:
            r["vs_openvino_bf16"] = t.median_ms / ov_bf16[label]
        rows.append(r)
    return {"size": size, "width": width, "batch": 1, "params": count_parameters(model),
            "forward_gflops": flops / 1e9, "matmul_gflops": peaks, "matmul_before": peaks_before,
            "matmul_after": peaks_after, "rows": rows, "timings": [t for _, _, t in timed] + ([t_tr] if t_tr else []),
            "torch_threads": torch.get_num_threads(), "cpu": cpu.label(), **extra}


def main(args: argparse.Namespace) -> int:
    quick = bool(getattr(args, "quick", False))
    repeats = getattr(args, "repeats", None) or (2 if quick else 7)
    size, width = (256, 0.25) if quick else (800, 1.0)
    res = run_bench(size, width, repeats, train=not quick)
    mb, ma = res["matmul_before"], res["matmul_after"]
    title = (f"NVRadarNet {size}x{size}, width {width}, batch 1: {res['params'] / 1e6:.2f} M params, "
             f"{res['forward_gflops']:.1f} GFLOP forward; {res['torch_threads']} threads; matmul GFLOP/s "
             f"before / after: fp32 {mb['fp32']:.0f}/{ma['fp32']:.0f}, bf16 {mb['bf16']:.0f}/{ma['bf16']:.0f}, "
             f"int8 {mb['int8']:.0f}/{ma['int8']:.0f} (floors from the higher); CPU {res.get('cpu', '?')}")
    if "demo" in res:
        title += f"; demo model width {res['demo']['width']:g}, {res['demo']['gflops']:.1f} GFLOP"
    print_table(title, res["rows"], ["case", "median_ms", "p10_ms", "p90_ms", "GFLOP/s", "floor", "x_floor",
                                     "vs_openvino_bf16", "speedup_vs_eager", "note"])
    if "contention" in res:
        print_table("the demo model's network stage alone and beside a busy Python thread (as the app's drawing "
                    "thread): medians in ms", res["contention"], ["case", "alone_ms", "busy_python_ms", "slowdown"])
    write_json(getattr(args, "json", None), {k: v for k, v in res.items()})
    return 0
