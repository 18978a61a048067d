"""Training data: (input features, targets) for frames of any Sequence source, with a disk cache.

A frame is prepared once -- accumulate the radar (``core.preprocess.accumulate``), rasterise it
(``rasterize``), propagate and clean the labels (``core.labels.propagate``) and build the free-space
states (``core.labels.freespace_target`` at ``grid.scaled(2)``) -- and stored as one compressed
``.npz`` in the cache folder, keyed by the source (and, for the synthetic world, a fingerprint of its code), the frame index and every config section the
preparation reads (grid, norm, accum, labels, freespace). Later epochs (and other processes: DataLoader
workers, DDP ranks) only read the file; head targets (``core.labels.targets.make_targets``) are rebuilt
on load because they are cheap and depend only on the grid.

Sources are source specs (the dicts of ``core.sources.open_source``) or Sequence objects; specs are
opened lazily in whichever process needs a frame that is not cached yet.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any, Callable, Collection, Iterable, Mapping

import numpy as np
import torch
from torch.utils.data import Dataset

from core.config import Config, FeatureNorm, to_dict
from core.errors import DataError
from core.fsio import atomic_path, atomic_write, clean_stale_temps
from core.labels.targets import Targets, make_targets
from core.progress import ProgressBar
from core.types import Boxes, Sequence

__all__ = ["FrameDataset", "prepare_frame", "collate", "mirror_y", "crop_targets", "synthetic_specs", "CACHE_VERSION"]

CACHE_VERSION = 2  # bump when the stored layout or the preparation changes
_BOX_FIELDS = ("center", "size", "yaw", "label", "track_id", "velocity", "ignore")


def synthetic_specs(scenarios: Iterable[str], seeds: Iterable[int], duration_s: float, rig: str) -> list[dict]:
    """Source specs for every (scenario, seed) of the synthetic world."""
    return [{"kind": "synthetic", "scenario": s, "seed": int(k), "duration_s": float(duration_s), "rig": rig}
            for s in scenarios for k in seeds]


def prepare_frame(seq: Sequence, index: int, cfg: Config) -> dict[str, np.ndarray]:
    """The expensive, cacheable part of one training sample (numpy arrays, see module docstring).

    features (5, H, W) f16 in [0, 1]; occ (H/2, W/2) u8 free-space states; boxes_* the labels moved to
    the radar frame time; kept (M,) bool from propagation.
    """
    from core.labels.freespace import freespace_target
    from core.labels.propagate import propagate
    from core.preprocess import accumulate, rasterize

    frame = seq[index]
    points = accumulate(seq, index, cfg.accum)
    features, _ = rasterize(points, cfg.grid, cfg.norm, doppler=cfg.accum.doppler)
    boxes = frame.boxes if frame.boxes is not None else Boxes.empty()
    prop = propagate(boxes, points, cfg.labels)
    moved = prop.boxes_moved if prop.boxes_moved is not None else boxes
    occ = freespace_target(frame.lidar, moved, cfg.grid.scaled(2), cfg.freespace, drivable=frame.drivable)
    out: dict[str, np.ndarray] = {"features": features.astype(np.float16), "occ": np.asarray(occ, np.uint8),
                                  "kept": np.asarray(prop.kept, bool)}
    for f in _BOX_FIELDS:
        out[f"boxes_{f}"] = np.asarray(getattr(moved, f))
    return out


def mirror_y(d: dict[str, np.ndarray], norm: FeatureNorm) -> dict[str, np.ndarray]:
    """The prepared frame mirrored about the rig x axis (y -> -y): rows flipped, boxes' y and yaw negated.

    Doppler, elevation, RCS and age do not change under the mirror; the azimuth channel (sensor frame)
    changes sign, i.e. a -> lo + hi - a in normalised units -- exact for a rig whose radars are mounted
    symmetrically about x (paper8, nuScenes5), and still a plausible input otherwise.
    """
    out = dict(d)
    f = d["features"][:, ::-1, :].copy()
    lo, hi = norm.azimuth
    a = f[3].astype(np.float32)
    occupied = f.any(axis=0)
    az = a * (hi - lo) + lo
    f[3] = np.where(occupied, np.clip((-az - lo) / (hi - lo), 0.0, 1.0), 0.0).astype(f.dtype)
    out["features"] = f
    out["occ"] = d["occ"][::-1, :].copy()
    c = d["boxes_center"].copy()
    c[:, 1] *= -1
    out["boxes_center"] = c
    out["boxes_yaw"] = -d["boxes_yaw"]
    v = d["boxes_velocity"].copy()
    v[:, 1] *= -1
    out["boxes_velocity"] = v
    return out


def crop_targets(t: Targets, r0: int, c0: int, size: int) -> Targets:
    """Targets of the input window rows r0.., cols c0.. (input pixels, multiples of 4) of size x size.

    Objects cut by the window keep their pixels inside it (their regression still points at the true
    centre); ``boxes`` is left as is (the full frame's labels).
    """
    a, b, n = r0 // 4, c0 // 4, size // 4
    o, p, m = r0 // 2, c0 // 2, size // 2
    return Targets(cls=t.cls[a:a + n, b:b + n].copy(), obj=t.obj[a:a + n, b:b + n].copy(),
                   reg=t.reg[:, a:a + n, b:b + n].copy(), ignore=t.ignore[a:a + n, b:b + n].copy(),
                   occ=t.occ[o:o + m, p:p + m].copy(), boxes=t.boxes)


def _to_stored(d: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Features are sparse (a few % of pixels hold detections): store flat indices + values."""
    out = dict(d)
    f = d["features"]
    flat = f.reshape(f.shape[0], -1)
    idx = np.flatnonzero(flat.any(axis=0)).astype(np.int32)
    out.pop("features")
    out["features_shape"] = np.asarray(f.shape, np.int64)
    out["features_idx"] = idx
    out["features_val"] = flat[:, idx].astype(np.float16)
    return out


def _from_stored(z: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    if "features" in z:
        return z
    shape = tuple(int(v) for v in z.pop("features_shape"))
    idx, val = z.pop("features_idx"), z.pop("features_val")
    f = np.zeros((shape[0], shape[1] * shape[2]), np.float16)
    f[:, idx] = val
    z["features"] = f.reshape(shape)
    return z


def _boxes_from(d: Mapping[str, np.ndarray]) -> Boxes:
    return Boxes(**{f: d[f"boxes_{f}"] for f in _BOX_FIELDS})


def _source_key(source: Mapping[str, Any] | Sequence) -> str:
    if isinstance(source, Sequence):
        return f"seq:{source.name}"
    return json.dumps(dict(source), sort_keys=True, default=str)


def _code_version(source: Mapping[str, Any] | Sequence) -> str:
    """A fingerprint of the code that generates a source's data: the synthetic world's package sources
    (a changed world must not reuse frames prepared from the old one); '' for recordings."""
    if isinstance(source, Mapping) and source.get("kind") == "synthetic":
        from core.sources.synthetic.sequence import world_fingerprint

        return world_fingerprint()
    return ""


class FrameDataset(Dataset):
    """Frames of several sources as training samples.

    sources: source specs (open_source dicts) or Sequence objects. frame_stride: use every n-th frame
    (adjacent 10 Hz frames are nearly identical). cache_dir: where prepared frames go (None: no
    cache). prepare: the preparation function (tests pass fakes). flip: augment by mirroring about the
    x axis with probability 1/2 (see :func:`mirror_y`). crop: train on random crop x crop windows
    (multiples of 16 px, so the 1/16 feature grid stays aligned; the model is fully convolutional and
    runs on the whole grid at inference). labels: source index -> corrected labels
    (``core.sources.relabel.CorrectedLabels``, from ``--labels FILE``): that source's frames carry them
    (``with_labels``) and the cache key of each relabelled frame includes the hash of its boxes, so
    frames prepared with other labels are not reused. Item i -> dict with
    "features" (5, H, W) f32 tensor, "targets" (a core.labels.targets.Targets), "key" str.
    """

    def __init__(self, sources: Collection[Mapping[str, Any] | Sequence], cfg: Config, *,
                 cache_dir: str | Path | None = None, frame_stride: int = 1, base_dir: str | Path | None = None,
                 prepare: Callable[[Sequence, int, Config], dict] = prepare_frame, flip: bool = False,
                 crop: int | None = None, labels: Mapping[int, Any] | None = None) -> None:
        if not sources:
            raise DataError("no training sources given")
        self.cfg = cfg
        self.sources = list(sources)
        self.cache_dir = None if cache_dir is None else Path(cache_dir)
        self.base_dir = base_dir
        self.prepare = prepare
        self.flip = flip
        if crop is not None and (crop % 16 or not 16 <= crop <= cfg.grid.size_px):
            raise DataError(f"crop {crop} px must be a multiple of 16 between 16 and grid.size_px = {cfg.grid.size_px}")
        self.crop = crop
        self.labels = dict(labels or {})
        bad = [k for k in self.labels if not 0 <= k < len(self.sources)]
        if bad:
            raise DataError(f"labels given for source {bad[0]} but there are {len(self.sources)} sources")
        self._seqs: dict[int, Sequence] = {}
        self._versions: dict[int, str] = {}
        cfg_part = {k: to_dict(getattr(cfg, k)) for k in ("grid", "norm", "accum", "labels", "freespace")}
        self._cfg_hash = hashlib.sha1(json.dumps([CACHE_VERSION, cfg_part], sort_keys=True).encode()).hexdigest()[:12]
        self.items: list[tuple[int, int]] = []
        for si in range(len(self.sources)):
            n = self._n_frames(si)
            past = sorted(i for i in self.labels.get(si, {}) if i >= n)
            if past:
                raise DataError(f"frame index {past[0]} is past the end of source {si} ({n} frames)",
                                path=getattr(self.labels[si], "path", None))
            self.items += [(si, fi) for fi in range(0, n, max(1, int(frame_stride)))]

    # -- sources --------------------------------------------------------------------------------
    def sequence(self, si: int) -> Sequence:
        src = self.sources[si]
        if si not in self._seqs:
            if isinstance(src, Sequence):
                seq = src
            else:
                from core.sources import open_source

                seq_cache = None if self.cache_dir is None else self.cache_dir / "sources"
                seq = open_source(src, base_dir=self.base_dir, cache_dir=seq_cache)
            if si in self.labels:
                from core.sources.relabel import with_labels

                seq = with_labels(seq, self.labels[si])
            self._seqs[si] = seq
        return self._seqs[si]

    def _n_frames(self, si: int) -> int:
        src = self.sources[si]
        if isinstance(src, Sequence):
            return len(self.sequence(si)) if si in self.labels else len(src)
        index = None if self.cache_dir is None else self.cache_dir / "lengths.json"
        key = _source_key(src)
        known = _read_lengths(index)
        if isinstance(known.get(key), int) and known[key] >= 0:
            return int(known[key])
        n = len(self.sequence(si))
        if index is not None:
            index.parent.mkdir(parents=True, exist_ok=True)
            known = _read_lengths(index)
            known[key] = n
            atomic_write(index, json.dumps(known, indent=1))
        return n

    # -- cache ----------------------------------------------------------------------------------
    def cache_path(self, i: int) -> Path | None:
        if self.cache_dir is None:
            return None
        si, fi = self.items[i]
        src = self.sources[si]
        if si not in self._versions:
            self._versions[si] = _code_version(src)
        key = f"{_source_key(src)}|{self._versions[si]}|{fi}|{self._cfg_hash}"
        digest = getattr(self.labels.get(si), "digests", {}).get(fi)
        if digest is not None:  # a relabelled frame: keyed on its corrected boxes
            key += f"|labels:{digest}"
        h = hashlib.sha1(key.encode()).hexdigest()[:20]
        return self.cache_dir / "frames" / f"{h}.npz"

    def raw(self, i: int) -> dict[str, np.ndarray]:
        """The prepared arrays of item i (from the cache when there)."""
        path = self.cache_path(i)
        if path is not None and path.exists():
            try:
                with np.load(path) as z:
                    return _from_stored({k: z[k] for k in z.files})
            except (OSError, ValueError, EOFError, KeyError):
                pass  # a partly written or damaged file: prepare again
        si, fi = self.items[i]
        d = self.prepare(self.sequence(si), fi, self.cfg)
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            with atomic_path(path) as tmp, open(tmp, "wb") as f:  # a file object: no ".npz" appended
                # allow_pickle: the default, named so that no array of the mapping can be taken for it
                np.savez_compressed(f, allow_pickle=True, **_to_stored(d))
        return d

    def prepare_all(self, progress: bool = False, workers: int = 1) -> None:
        """Fill the cache for every item (call once before training, in the main process).

        workers > 1 prepares whole sources in parallel processes (each sequence is opened once).
        """
        if self.cache_dir is not None:
            _clean_cache_temps(self.cache_dir)
        todo = [i for i in range(len(self)) if (p := self.cache_path(i)) is None or not p.exists()]
        if not todo:
            return
        by_source: dict[int, list[int]] = {}
        for i in todo:
            by_source.setdefault(self.items[i][0], []).append(i)
        bar = ProgressBar(len(todo), "preparing frames", mode=None if progress else "off")
        if workers > 1 and len(by_source) > 1 and self.cache_dir is not None:
            import multiprocessing as mp

            with mp.get_context("spawn").Pool(min(workers, len(by_source))) as pool:
                for n in pool.imap_unordered(_prepare_items, [(self, idx) for idx in by_source.values()]):
                    bar.update(n)
        else:
            for idx in by_source.values():
                for i in idx:
                    self.raw(i)
                    bar.update(1)
                self._seqs.clear()  # one generated sequence in memory at a time
        bar.close()

    # -- Dataset --------------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, i: int) -> dict[str, Any]:
        d = self.raw(i)
        if self.flip and float(torch.rand(())) < 0.5:  # torch RNG: seeded per DataLoader worker
            d = mirror_y(d, self.cfg.norm)
        targets = make_targets(_boxes_from(d), self.cfg.grid, freespace=d["occ"], kept=d["kept"])
        feats = d["features"]
        if self.crop is not None and self.crop < self.cfg.grid.size_px:
            steps = (self.cfg.grid.size_px - self.crop) // 16 + 1
            r0, c0 = (16 * int(v) for v in torch.randint(0, steps, (2,)))
            feats = feats[:, r0:r0 + self.crop, c0:c0 + self.crop]
            targets = crop_targets(targets, r0, c0, self.crop)
        si, fi = self.items[i]
        return {"features": torch.from_numpy(feats.astype(np.float32)), "targets": targets,
                "key": f"{si}:{fi}"}

    def __getstate__(self) -> dict:  # worker processes reopen sources lazily
        state = dict(self.__dict__)
        state["_seqs"] = {}
        return state


def _read_lengths(index: Path | None) -> dict[str, Any]:
    """The cache's frame counts per source; an unreadable or damaged index counts as empty."""
    if index is None or not index.is_file():
        return {}
    try:
        known = json.loads(index.read_text())
    except (OSError, ValueError):
        return {}
    return known if isinstance(known, dict) else {}


def _clean_cache_temps(cache_dir: Path) -> None:
    """Remove the temp files a killed preparation left in the cache (core.fsio's, of dead processes)."""
    for folder in (cache_dir, cache_dir / "frames"):
        if not folder.is_dir():
            continue
        targets = {p.name[1:].rsplit(".", 3)[0] for p in folder.glob(".*.tmp")}
        for name in targets:
            clean_stale_temps(folder / name)


def _prepare_items(job: tuple[FrameDataset, list[int]]) -> int:
    ds, idx = job
    for i in idx:
        ds.raw(i)
    return len(idx)


def collate(items: list[dict[str, Any]]) -> dict[str, Any]:
    """Batch: "features" (B, 5, H, W), "targets" dict of tensors for the loss, "boxes" list of kept labels."""
    from core.model.loss import collate_targets

    return {"features": torch.stack([it["features"] for it in items]),
            "targets": collate_targets([it["targets"] for it in items]),
            "boxes": [it["targets"].boxes for it in items], "keys": [it["key"] for it in items]}
