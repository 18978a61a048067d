"""The sweep folder: ``sweep.json`` (format ``radarviz-sweep/1``) and ``sweep.png`` (the curves).

sweep.json = {"format": "radarviz-sweep/1", "param": NAME, "values": [...], "current": value in the
checkpoint's config, "metrics": [one run dict per value, the keys of a radarviz eval report.json run
plus "value" (and "labels" for label clean-up)], "best": {"value", "metric", "metric_name", "goal"},
"meta": {...}}. NaN is written as null (``core.metrics.report.to_jsonable``).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from core.errors import DataError
from core.fsio import atomic_dir
from core.sweep.curves import curves

__all__ = ["FORMAT", "sweep_record", "write_sweep_dir", "read_sweep", "plot_sweep"]

FORMAT = "radarviz-sweep/1"


def sweep_record(name: str, values: list, runs: list[dict], best: dict, current: float | None = None, meta: dict | None = None) -> dict:
    from core.metrics.report import to_jsonable

    return to_jsonable({"format": FORMAT, "param": name, "values": list(values), "current": current,
                        "metrics": runs, "best": best, "meta": meta or {}})


def plot_sweep(record: dict, path: Path) -> Path:
    """One panel per curve family (see ``core.sweep.curves``), the current and best values marked."""
    from core.metrics.plots import _plt

    plt = _plt()
    fams = curves(record)
    fig, axes = plt.subplots(1, len(fams), figsize=(4.6 * len(fams), 3.6), squeeze=False)
    xs = record["values"]
    for ax, (title, lines) in zip(axes[0], fams.items()):
        for label, ys in lines.items():
            ax.plot(xs, [math.nan if y is None else y for y in ys], marker="o", ms=3, label=label)
        cur, best = record.get("current"), record["best"].get("value")
        if cur is not None:
            ax.axvline(cur, color="0.4", ls="--", lw=1, label=f"current {cur:g}")
        if best is not None:
            ax.axvline(best, color="tab:red", ls=":", lw=1.5, label=f"best {best:g}")
        ax.set_title(title, fontsize=9)
        ax.set_xlabel(record["param"])
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_sweep_dir(out: str | Path, record: dict, overwrite: bool = False) -> Path:
    """sweep.json + sweep.png into a new folder (``core.fsio.atomic_dir``, marked as radarviz's)."""
    out = Path(out)
    with atomic_dir(out, overwrite, kind="sweep") as tmp:
        (tmp / "sweep.json").write_text(json.dumps(record, indent=1) + "\n")
        plot_sweep(record, tmp / "sweep.png")
    return out


def read_sweep(path: str | Path) -> dict:
    """A sweep.json (or the folder holding one); DataError naming the file if it is not one."""
    path = Path(path)
    if path.is_dir():
        path = path / "sweep.json"
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise DataError(f"cannot read sweep record: {type(e).__name__}: {e}", path=path) from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise DataError(f"not a {FORMAT} record", path=path)
    for k in ("param", "values", "metrics", "best"):
        if k not in data:
            raise DataError(f"missing key {k!r}", path=path)
    if len(data["values"]) != len(data["metrics"]):
        raise DataError("values and metrics differ in length", path=path)
    return data



