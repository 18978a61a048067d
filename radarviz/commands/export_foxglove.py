"""``radarviz export-foxglove SESSION --output FILE.mcap``: a session's frames as an MCAP file for Foxglove.

    radarviz export-foxglove SESSION --output FILE.mcap [--frames A:B] [--setting "BACKEND PRECISION"]
                             [--topics T1,T2,...] [--overwrite] [--quiet] [--timing]

Each frame A..B-1 is computed by the app's own :class:`radarviz.pipeline.Pipeline` at the parameters the
app opens the session with (the session's config with state.toml's saved thresholds and checkpoint, the
corrected labels of labels.journal, the inference setting the Model tab starts on unless ``--setting``
names another), and :func:`radarviz.foxglove_messages.frame_messages` writes what it computed as
``foxglove.*`` protobuf messages (topics and schemas: that module's docstring, docs/foxglove.md).

Times: every message of frame i has log time = publish time = the entities' timestamps =
``round((t_i + offset) * 1e9)`` ns, ``offset`` the whole seconds :func:`core.sources.ros.writer.ros_time_offset_s`
adds so that no time is negative (the synthetic world starts its pose history before 0: the demo's offset
is 2 s), the same shift ``radarviz`` applies when it writes a ROS bag. The file's ``radarviz`` metadata
record holds the offset, the frames, the session and the inference setting.

Written with ``mcap`` + ``mcap-protobuf-support`` and the published ``foxglove-schemas-protobuf`` (the extra
``pip install 'radarviz[foxglove]'``), zstd chunks, into a temp file beside FILE that is renamed onto it at
the end: a failure or Ctrl-C leaves no partial file. An existing FILE is replaced only with
``--overwrite`` and only when radarviz wrote it (its metadata says so).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from core.errors import DataError
from core.fsio import check_file_replaceable

__all__ = ["add_arguments", "run", "export_foxglove", "is_our_export", "FORMAT", "EXTRA_HINT"]

FORMAT = "radarviz-foxglove/1"
EXTRA_HINT = "pip install 'radarviz[foxglove]'"
PIPELINE_CACHE_MB = 300.0  # frames are visited once, in order: a small cache is enough


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("session", help="session folder (with session.toml)")
    p.add_argument("--output", required=True, metavar="FILE.mcap", help="the MCAP file to write")
    p.add_argument("--frames", default=None, metavar="A:B", help="frames A..B-1 (default: all)")
    p.add_argument("--setting", default=None, metavar="'BACKEND PRECISION'",
                   help="inference setting, e.g. 'torch fp32' (default: the one the app starts on)")
    p.add_argument("--topics", default=None, metavar="T[,T...]",
                   help="only these topics (default: all; see docs/foxglove.md)")
    p.add_argument("--overwrite", action="store_true", help="replace a file export-foxglove wrote")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.add_argument("--timing", action="store_true",
                   help="also measure the fp32 matmul GFLOP/s after the export (the benchmarks' reference)")


def _require_extra() -> None:
    try:
        import foxglove_schemas_protobuf  # noqa: F401
        import mcap  # noqa: F401
        import mcap_protobuf.writer  # noqa: F401
    except ImportError as e:
        raise DataError(f"needs the optional 'foxglove' extra ({e.name or e} is not installed): {EXTRA_HINT}") from None


def is_our_export(path: str | Path) -> bool:
    """True when ``path`` is an MCAP file whose ``radarviz`` metadata record says export-foxglove wrote it."""
    from mcap.reader import make_reader

    try:
        with open(path, "rb") as f:
            for m in make_reader(f).iter_metadata():
                if m.name == "radarviz" and m.metadata.get("format") == FORMAT:
                    return True
    except Exception:  # not an MCAP file, torn, unreadable: not ours
        return False
    return False


def check_output(out: Path, overwrite: bool) -> None:
    """Refuse (DataError, before any work) an output whose folder does not exist (an export creates no
    folders), then as core.fsio.check_file_replaceable: a folder, a place that cannot be written, a file
    that exists without ``overwrite`` or that radarviz export-foxglove did not write."""
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir() and not out.is_dir():
        what = "is not a folder" if parent.exists() else "does not exist"
        raise DataError(f"cannot write: {parent} {what}", path=out)
    check_file_replaceable(out, overwrite, is_our_export, "Foxglove export")


def app_params(session: Any, n_frames: int, setting: str | None) -> tuple[Any, list[str]]:
    """The pipeline Params the app opens ``session`` with, read without touching the folder, and notices:
    the session's config with state.toml's thresholds (a bad state.toml is reported and not used), the
    saved checkpoint else the session's, and ``setting`` or the Model tab's starting setting."""
    from radarviz.inference import available_precisions, default_setting, parse_setting
    from radarviz.pipeline import Params
    from radarviz.session import state as state_file
    from radarviz.session.sync import saved_checkpoint

    notices: list[str] = []
    config, checkpoint = session.config, None
    try:
        saved = state_file.load_state(session.dir)
        config = state_file.check_state(saved, session.dir / state_file.STATE_NAME, config, n_frames=n_frames)
        checkpoint = saved_checkpoint(saved, session.dir)
    except DataError as e:
        notices.append(f"state.toml not used ({e}); exporting with the session's own settings")
    if checkpoint is None:
        ck = session.checkpoint_path()
        checkpoint = None if ck is None else str(ck)
    if checkpoint is None:
        notices.append("no checkpoint: exported without predictions")
        return Params(config=config, checkpoint=None, inference=False), notices
    if setting is None:
        setting, _why = default_setting(checkpoint, measure=False)
    else:
        parse_setting(setting)
        offered = available_precisions()
        if setting not in offered:
            raise DataError(f"--setting {setting!r} is not available here (one of: {', '.join(offered)})")
    return Params(config=config, checkpoint=checkpoint, precision=setting, inference=True), notices


def _topics(text: str | None) -> tuple[str, ...]:
    from radarviz.foxglove_messages import TOPICS

    if text is None:
        return TOPICS
    want = tuple(t.strip() for t in str(text).split(",") if t.strip())
    bad = [t for t in want if t not in TOPICS]
    if bad or not want:
        raise DataError(f"--topics: {bad or 'none given'} not among {', '.join(TOPICS)}")
    return want


def export_foxglove(session_dir: str | Path, output: str | Path, frames: str | None = None, *,
                    setting: str | None = None, topics: str | None = None, overwrite: bool = False,
                    progress: Any = None) -> dict[str, Any]:
    """Write the MCAP file (see the module docstring); returns what was written: ``frames`` (indices),
    ``messages`` (topic -> count), ``bytes``, ``seconds`` / ``cpu_seconds`` (the whole export),
    ``write_seconds`` (of the wall time: building and writing the messages), ``setting``, ``offset_s``,
    ``notices`` (what a user must be told: state.toml not used, journal lines skipped, inference errors)."""
    _require_extra()
    from mcap_protobuf.writer import Writer

    from core.fsio import atomic_path
    from core.sources.ros.writer import ros_time_offset_s
    from radarviz.foxglove_messages import frame_messages
    from radarviz.frame_range import parse_frames
    from radarviz.pipeline import Pipeline
    from radarviz.session import Session
    from radarviz.session.services import attach_labels

    out = Path(output)
    t0, c0 = time.perf_counter(), time.process_time()
    check_output(out, overwrite)
    want = _topics(topics)
    session = Session.load(session_dir)
    counts: dict[str, int] = {}
    net_errors: set[str] = set()
    write_s = 0.0  # of the wall time: building the messages and writing them (the rest is the pipeline)
    with atomic_path(out) as tmp:
        try:
            fh = open(tmp, "wb")
        except OSError as e:
            raise DataError(f"cannot write: {e.strerror or e}", path=out) from None
        with fh:
            seq = session.open_sequence()
            idx = list(parse_frames(frames, len(seq)))
            params, notices = app_params(session, len(seq), setting)
            pipeline = Pipeline(seq, cache_mb=PIPELINE_CACHE_MB)
            try:
                store = attach_labels(pipeline, session.dir)
                if store.warnings:
                    notices.append(f"labels.journal: {len(store.warnings)} line(s) skipped ({store.warnings[0]})")
                offset_s = ros_time_offset_s(seq)
                writer = Writer(fh)
                for k, i in enumerate(idx):
                    r = pipeline.result(i, params)
                    if r.net_error is not None:
                        net_errors.add(r.net_error)
                    ns = int(round((float(r.t) + offset_s) * 1e9))
                    tw = time.perf_counter()
                    for topic, msg in frame_messages(r, ns, list(seq.sensors), want):
                        writer.write_message(topic, msg, log_time=ns, publish_time=ns, sequence=k)
                        counts[topic] = counts.get(topic, 0) + 1
                    write_s += time.perf_counter() - tw
                    if progress is not None:
                        progress(k + 1, len(idx))
                used = params.precision if params.inference else "none"
                writer.add_metadata("radarviz", {
                    "format": FORMAT, "session": str(session.dir), "frames": f"{idx[0]}:{idx[-1] + 1}",
                    "time_offset_s": f"{offset_s:g}", "inference": used,
                    "checkpoint": str(params.checkpoint or ""), "topics": ",".join(want)})
                writer.finish()
            finally:
                pipeline.close()
    notices += [f"inference: {e} (those frames have no predictions)" for e in sorted(net_errors)]
    return {"frames": idx, "messages": counts, "bytes": out.stat().st_size, "seconds": time.perf_counter() - t0,
            "cpu_seconds": time.process_time() - c0, "write_seconds": write_s, "setting": used, "offset_s": offset_s, "notices": notices}


def run(args: argparse.Namespace) -> int:
    def progress(i: int, n: int) -> None:
        if not args.quiet and (i == n or i % 20 == 0):
            print(f"progress: {i}/{n}", flush=True)

    r = export_foxglove(args.session, args.output, args.frames, setting=args.setting, topics=args.topics,
                        overwrite=args.overwrite, progress=progress)
    for n in r["notices"]:
        print(f"radarviz export-foxglove: notice: {n}", file=sys.stderr)
    n_msgs = sum(r["messages"].values())
    print(f"wrote {len(r['frames'])} frames ({len(r['messages'])} topics, {n_msgs} messages, inference "
          f"{r['setting']}, times + {r['offset_s']:g} s) to {args.output}: {r['bytes'] / 1e6:.1f} MB in "
          f"{r['seconds']:.1f} s wall / {r['cpu_seconds']:.1f} s CPU ({r['write_seconds']:.1f} s of the wall "
          f"building and writing messages)", flush=True)
    if args.timing:
        from core.timing import matmul_gflops

        print(f"matmul fp32 {matmul_gflops():.0f} GFLOP/s (4096^3, measured right after the export)", flush=True)
    return 0
