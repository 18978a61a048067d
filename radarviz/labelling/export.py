"""A session's corrected labels written out as JSON, nuScenes or KITTI (``radarviz export-labels``).

The labels are the source's labels with the session's journal (labels.journal) applied.

``--format json``: our ``radarviz-label-corrections/1`` schema, documented once in ``core.sources.relabel``
(which reads it back for ``train --labels`` / ``eval --labels``). ``ignore`` = kept out of training
and evaluation; ``edited`` = touched by an edit.

``--format nuscenes``:

* ``--output FILE.json``: a nuScenes ``sample_annotation``-like table (a JSON list): per box
  ``token, sample_token (<sequence>-<frame>), instance_token (track), translation`` (world, m),
  ``size`` [width, length, height] (nuScenes order), ``rotation`` (w, x, y, z), ``category_name``,
  ``num_lidar_pts, num_radar_pts, prev, next``, plus ``radarviz_ignore`` and ``radarviz_key``.
* ``--output DIR``: a complete nuScenes-format folder through core.sources.nuscenes.write (the project's
  nuScenes writer) with the corrected labels; ignored labels are listed in ``DIR/radarviz_ignored.json``.
  The folder is built beside DIR and renamed into place, with radarviz's owned-folder marker.

``--format kitti --output DIR``: ``DIR/label_2/NNNNNN.txt`` per frame (KITTI object format, the frame
index as the file number), ``DIR/calib/NNNNNN.txt`` and ``DIR/radarviz_kitti.json`` (per frame: time,
world_from_rig, and per line the label key, track id and class); the camera-frame conventions are in
core.sources.labelfiles.kitti and the README. Built beside DIR and renamed into place, with the marker.

An existing output is an error (exit 2) unless ``--overwrite`` is given, and even then only a file or
folder export-labels wrote is replaced (our JSON format / the marker in core.fsio). Labels with a
non-finite number are refused before anything is written.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from core import geometry
from core.errors import DataError
from core.fsio import atomic_dir, atomic_write, check_output_place, check_replaceable
from core.parsers import loads_json
from core.sources.relabel import FrameCorrection, corrections_doc, is_corrections_doc, load_corrected_labels
from core.types import Boxes, Sequence

if TYPE_CHECKING:
    from radarviz.labelling.journal import LabelStore

NUSCENES_CATEGORY = {0: "vehicle.car", 1: "human.pedestrian.adult", 2: "vehicle.bicycle"}


def open_labels(session_dir: str | Path):
    """(Session, Sequence, LabelStore) of a session folder; the store replays its journal."""
    from radarviz.labelling.journal import LabelStore
    from radarviz.session import Session

    session = Session.load(session_dir)
    seq = session.open_sequence()
    store = LabelStore(session.dir, frame_source(seq), n_frames=len(seq))
    return session, seq, store


def frame_source(seq: Sequence) -> Callable[[int], tuple[Any, np.ndarray]]:
    """EditModel source for a Sequence: i -> (frame.boxes, frame.world_from_rig)."""
    def source(i: int):
        f = seq[i]
        return f.boxes, f.world_from_rig
    return source


def corrected_frames(seq: Sequence, store: LabelStore) -> list[tuple[int, float, np.ndarray, Any]]:
    """(index, t, world_from_rig, Corrected) for every frame."""
    out = []
    for i in range(len(seq)):
        f = seq[i]
        out.append((i, float(f.t), np.asarray(f.world_from_rig), store.corrected(i)))
    return out


def _edited_keys(store: LabelStore) -> set[str]:
    keys = set()
    for e in store.model.applied:
        keys.add(e.key)
    return keys


def to_json_doc(session_name: str, seq: Sequence, store: LabelStore) -> dict[str, Any]:
    """The session's corrections as a radarviz-label-corrections/1 document (core.sources.relabel)."""
    edited = _edited_keys(store)
    edited_tracks = {e.track for e in store.model.applied if e.scope == "track"}
    done = corrected_frames(seq, store)
    frames = [FrameCorrection(i, t, T, cur.boxes, list(cur.keys),
                              [k in edited or int(tid) in edited_tracks for k, tid in zip(cur.keys, cur.boxes.track_id)])
              for i, t, T, cur in done]
    deleted = [k for _, _, _, cur in done for k in cur.deleted]
    return corrections_doc(frames, session=session_name, sequence=getattr(seq, "name", ""), deleted=deleted,
                           journal_warnings=list(store.warnings))


def load_labels_json(path: str | Path) -> dict[int, Boxes]:
    """Read our JSON back: frame index -> Boxes (rig frame; ignore flags set). DataError on bad files.

    The reader lives in core (``core.sources.relabel.load_corrected_labels``, also used by
    ``radarviz train/eval --labels``); this returns its CorrectedLabels mapping.
    """
    return load_corrected_labels(path)


def to_nuscenes_table(seq: Sequence, store: LabelStore) -> list[dict[str, Any]]:
    """sample_annotation-like rows (world frame) with prev / next linked along each track."""
    rows: list[dict[str, Any]] = []
    last_of_track: dict[int, dict] = {}
    name = getattr(seq, "name", "seq")
    for i, t, T, cur in corrected_frames(seq, store):
        b = cur.boxes
        if len(b) == 0:
            continue
        w = b.transformed(T)
        for j, key in enumerate(cur.keys):
            tid = int(b.track_id[j])
            token = f"{name}-{i}-{key}"
            q = geometry.rot_to_quat(geometry.rot_z(float(w.yaw[j])))
            row = {"token": token, "sample_token": f"{name}-{i}",
                   "instance_token": f"{name}-track-{tid}" if tid >= 0 else f"{name}-{key}",
                   "translation": [float(v) for v in w.center[j]],
                   "size": [float(b.size[j, 1]), float(b.size[j, 0]), float(b.size[j, 2])],
                   "rotation": [float(v) for v in q], "category_name": NUSCENES_CATEGORY[int(b.label[j])],
                   "attribute_tokens": [], "visibility_token": "",
                   "num_lidar_pts": int(b.num_lidar_pts[j]), "num_radar_pts": int(b.num_radar_pts[j]),
                   "prev": "", "next": "", "radarviz_ignore": bool(b.ignore[j]), "radarviz_key": key,
                   "timestamp_us": int(round(t * 1e6))}
            if tid >= 0 and tid in last_of_track:
                row["prev"] = last_of_track[tid]["token"]
                last_of_track[tid]["next"] = token
            if tid >= 0:
                last_of_track[tid] = row
            rows.append(row)
    return rows


class _CorrectedSequence:
    """A Sequence view whose frames carry the corrected labels (for core.sources.nuscenes.write)."""

    def __new__(cls, seq: Sequence, store: LabelStore) -> Any:
        from core.types import Sequence

        class View(Sequence):
            def __init__(self) -> None:
                self.name, self.sensors, self.times = seq.name, seq.sensors, seq.times
                self.pose_times, self.pose_matrices = seq.pose_times, seq.pose_matrices

            def frame(self, i: int):
                import dataclasses
                f = seq[i]
                return dataclasses.replace(f, boxes=store.corrected(i).boxes)

            def radar_between(self, t0: float, t1: float):
                return seq.radar_between(t0, t1)

        return View()


def check_finite_labels(seq: Sequence, store: LabelStore) -> None:
    """DataError naming the frame and label key of the first non-finite centre, size, yaw or velocity
    (nothing is written with a non-finite number)."""
    for i, _, T, cur in corrected_frames(seq, store):
        if not np.all(np.isfinite(T)):
            raise DataError(f"frame {i}: world_from_rig has a non-finite value; nothing written")
        b = cur.boxes
        if len(b) == 0:
            continue
        bad = ~(np.isfinite(b.center).all(1) & np.isfinite(b.size).all(1) & np.isfinite(b.yaw)
                & np.isfinite(b.velocity).all(1))
        if bad.any():
            j = int(np.flatnonzero(bad)[0])
            raise DataError(f"frame {i}, label {cur.keys[j]}: a non-finite centre, size, yaw or velocity; "
                            "nothing written")


def _is_our_file(path: Path, fmt: str) -> bool:
    """True when ``path`` is a JSON file export-labels wrote: a radarviz-label-corrections/1 document, or a
    nuScenes-like annotation table whose rows all carry ``radarviz_key``."""
    try:
        doc = loads_json(path.read_bytes(), path)
    except (OSError, DataError):
        return False
    if isinstance(doc, dict):
        return is_corrections_doc(doc)
    return (isinstance(doc, list) and len(doc) > 0
            and all(isinstance(r, dict) and "radarviz_key" in r for r in doc))


def check_output(output: str | Path, fmt: str, overwrite: bool) -> None:
    """Refuse an existing ``output`` unless ``overwrite`` is set and radarviz wrote it (DataError, nothing
    touched). A file output must be our JSON; a folder output must hold radarviz's marker."""
    output = Path(output)
    if not (output.exists() or output.is_symlink()):
        check_output_place(output)
        return
    if not overwrite:
        raise DataError("exists (pass --overwrite to replace it)", path=output)
    file_output = fmt == "json" or output.suffix == ".json"
    if file_output:
        if output.is_symlink() or not output.is_file() or not _is_our_file(output, fmt):
            raise DataError("exists and is not a labels file radarviz wrote; not replacing it", path=output)
    else:
        check_replaceable(output, overwrite, kind="export")


def write_labels(session_dir: str | Path, fmt: str, output: str | Path, overwrite: bool = False) -> Path:
    """Export a session's corrected labels to ``output`` (see the module doc). An existing output is
    replaced only with ``overwrite`` and only when radarviz wrote it; DataError otherwise, before any work."""
    output = Path(output)
    check_output(output, fmt, overwrite)
    session, seq, store = open_labels(session_dir)
    try:
        check_finite_labels(seq, store)
        if fmt == "json":
            _write_json(output, to_json_doc(session.name, seq, store))
        elif fmt == "kitti":
            write_kitti(output, session.name, seq, store, overwrite)
        elif output.suffix == ".json":
            _write_json(output, to_nuscenes_table(seq, store))
        else:
            from core.sources.nuscenes import write as nus_write

            ignored = [{"frame": i, "key": k} for i, _, _, cur in corrected_frames(seq, store)
                       for k, ig in zip(cur.keys, cur.boxes.ignore) if ig]
            with atomic_dir(output, overwrite, kind="export") as tmp:
                nus_write(_CorrectedSequence(seq, store), tmp)
                _write_json(tmp / "radarviz_ignored.json", ignored)
    finally:
        store.close()
    return output


def write_kitti(output: Path, session_name: str, seq: Sequence, store: LabelStore, overwrite: bool) -> None:
    """label_2 / calib text files per frame and radarviz_kitti.json (core.sources.labelfiles.kitti)."""
    from core.sources.labelfiles.kitti import calib_text, kitti_lines

    with atomic_dir(output, overwrite, kind="export") as tmp:
        (tmp / "label_2").mkdir()
        (tmp / "calib").mkdir()
        frames = []
        for i, t, T, cur in corrected_frames(seq, store):
            b = cur.boxes
            atomic_write(tmp / "label_2" / f"{i:06d}.txt", kitti_lines(b))
            atomic_write(tmp / "calib" / f"{i:06d}.txt", calib_text())
            frames.append({"index": i, "file": f"{i:06d}", "t": t, "world_from_rig": np.asarray(T).tolist(),
                           "keys": list(cur.keys), "track_id": [int(v) for v in b.track_id],
                           "class_id": [int(v) for v in b.label]})
        _write_json(tmp / "radarviz_kitti.json", {"format": "radarviz-kitti/1", "session": session_name,
                                                  "sequence": getattr(seq, "name", ""),
                                                  "camera": "virtual, at the rig origin looking along rig +x",
                                                  "frames": frames})


def _write_json(path: Path, obj: Any) -> None:
    """Atomic JSON write; a non-finite number is a DataError (JSON has none; nothing is written)."""
    try:
        text = json.dumps(obj, indent=1, allow_nan=False)
    except ValueError as e:
        raise DataError(f"refusing to write a non-finite number ({e})", path=path) from None
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, text)
