"""The training run folder: taking it over safely (``_prepare_out``) and resuming its metrics log
(``_truncate_metrics``). Rank 0 calls these before the first step (core.train)."""

from __future__ import annotations

from pathlib import Path

from core.errors import DataError
from core.fsio import (
    OWNED_MARKER,
    RUN_KIND,
    atomic_write,
    check_output_place,
    clean_stale_temps,
    is_owned,
    make_folders,
    mark_owned,
    owned_kind,
    remove_created,
)
from core.parsers import loads_json

__all__ = ["RUN_FILES", "_prepare_out", "_truncate_metrics"]

# what a training run writes into its out folder (an unmarked folder holding only these is a run of an
# earlier radarviz and may be taken over)
RUN_FILES = ("config.toml", "checkpoint.pt", "model.pt", "metrics.jsonl", "cache", "checkpoint.pt.tmp",
             "model.pt.tmp", "config.toml.tmp", OWNED_MARKER)


def _run_temp(name: str) -> bool:
    """A temp file core.fsio.atomic_path leaves for one of a run's files (``.checkpoint.pt.<pid>.<tid>.tmp``)."""
    return name.startswith(".") and name.endswith(".tmp") and any(name.startswith(f".{f}.") for f in RUN_FILES)


def _prepare_out(out: Path) -> None:
    """Create / take over the run folder (rank 0): a new or empty folder, one radarviz marked, or an
    unmarked one holding only a run's files gets the marker; anything else (a dot-entry such as .git,
    a folder radarviz marked as another kind) is refused (DataError), so the marker never lands on a
    folder of someone else's and a report folder never holds checkpoints. Temp files a killed run left are removed."""
    if out.is_symlink() or (out.exists() and not out.is_dir()):
        raise DataError("exists and is not a folder; choose another --out", path=out)
    kind = owned_kind(out)
    if kind is not None and kind != RUN_KIND:
        raise DataError(f"is a {kind or 'non-run'} folder radarviz wrote, not a training run; choose a new --out",
                        path=out)
    if out.is_dir() and kind is None:  # dot-entries count (a .git is someone's), except a killed run's temps
        other = sorted(p.name for p in out.iterdir() if p.name not in RUN_FILES and not _run_temp(p.name))
        if other:
            raise DataError(f"is not a training folder radarviz wrote (no {OWNED_MARKER} marker; holds "
                            f"{', '.join(other[:3])}{' ...' if len(other) > 3 else ''}); choose a new --out",
                            path=out)
    check_output_place(out / "config.toml")  # a run writes inside its folder (which may already exist)
    created = make_folders(out)
    try:
        if not is_owned(out):
            mark_owned(out, RUN_KIND)
    except DataError:
        remove_created(created)  # a read-only or full disk leaves no empty run folder behind
        raise
    for name in ("checkpoint.pt", "model.pt", "config.toml", "metrics.jsonl"):
        clean_stale_temps(out / name)
        legacy = out / f"{name}.tmp"  # the temp name of earlier versions
        if legacy.is_file():
            legacy.unlink()


def _truncate_metrics(path: Path, step: int) -> None:
    """Keep the lines of metrics.jsonl up to ``step`` (a resume from ``step`` logs the later ones
    again); a torn or unreadable line ends what is kept."""
    if not path.is_file():
        return
    kept: list[str] = []
    for line in path.read_text(errors="replace").splitlines(keepends=True):
        try:
            rec = loads_json(line, path)
        except DataError:
            break
        if not line.endswith("\n") or not isinstance(rec, dict) or not isinstance(rec.get("step"), int):
            break
        if rec["step"] > step:
            break
        kept.append(line)
    text = "".join(kept)
    if text != path.read_text(errors="replace"):
        atomic_write(path, text)
