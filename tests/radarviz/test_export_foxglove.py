"""radarviz export-foxglove, judged by the official MCAP reader with protobuf decoding (mcap +
mcap-protobuf-support + foxglove-schemas-protobuf): every message decodes with its schema, one message
per topic per frame, clouds and cubes match what the app's Pipeline computes, a few values exactly;
and the bad-input rules (one line, exit 2, no file left behind)."""

import sys
from pathlib import Path

import numpy as np
import pytest

from core import geometry
from radarviz.cli import main as cli
from radarviz.commands import export_foxglove as fx

SESSION_TOML = """[session]
name = "fox"
[source]
kind = "synthetic"
scenario = "urban"
seed = 3
duration_s = 1.0
rig = "nuscenes5"
lidar_beams = 32
[model]
checkpoint = "bundled"
"""


@pytest.fixture(scope="module")
def session(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("fox") / "session"
    d.mkdir()
    (d / "session.toml").write_text(SESSION_TOML)
    return d


@pytest.fixture(scope="module")
def exported(session, tmp_path_factory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("fox_out") / "drive.mcap"
    r = fx.export_foxglove(session, out, "2:6", setting="torch fp32")
    return out, r


def read_back(path: Path) -> tuple[dict[str, list], dict[str, dict]]:
    """topic -> [(log_time, publish_time, schema name, decoded message)], metadata name -> dict."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    msgs: dict[str, list] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            assert channel.message_encoding == "protobuf" and schema.encoding == "protobuf"
            msgs.setdefault(channel.topic, []).append((message.log_time, message.publish_time, schema.name, decoded))
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    return msgs, meta


def pipeline_results(session: Path, frames: range):
    """The app's pipeline on the same session and parameters, computed here independently of the file."""
    from radarviz.pipeline import Params, Pipeline
    from radarviz.session import Session

    s = Session.load(session)
    seq = s.open_sequence()
    p = Pipeline(seq)
    params = Params(config=s.config, checkpoint=str(s.checkpoint_path()), precision="torch fp32")
    try:
        return seq, [p.result(i, params) for i in frames]
    finally:
        p.close()


def cloud_columns(cloud) -> dict[str, np.ndarray]:
    """A decoded foxglove.PointCloud's fields as arrays (PackedElementField numeric types 1..8)."""
    types = {1: "u1", 2: "i1", 3: "<u2", 4: "<i2", 5: "<u4", 6: "<i4", 7: "<f4", 8: "<f8"}
    dt = np.dtype({"names": [f.name for f in cloud.fields], "formats": [types[f.type] for f in cloud.fields],
                   "offsets": [f.offset for f in cloud.fields], "itemsize": cloud.point_stride})
    rec = np.frombuffer(cloud.data, dt)
    return {n: rec[n] for n in dt.names}


def meta_of(entity) -> dict[str, str]:
    return {kv.key: kv.value for kv in entity.metadata}


def test_every_topic_one_message_per_frame_decoded_with_its_schema(exported):
    out, r = exported
    msgs, meta = read_back(out)
    schemas = {"/tf": "foxglove.FrameTransform", "/tf_sensors": "foxglove.FrameTransforms",
               "/radar/points": "foxglove.PointCloud", "/lidar/points": "foxglove.PointCloud",
               "/labels": "foxglove.SceneUpdate", "/predictions": "foxglove.SceneUpdate", "/rdm": "foxglove.SceneUpdate",
               "/occupancy": "foxglove.Grid", "/freespace_target": "foxglove.Grid"}
    assert set(msgs) == set(schemas)
    for topic, rows in msgs.items():
        assert len(rows) == 4, topic  # frames 2..5
        assert {s for _, _, s, _ in rows} == {schemas[topic]}
    assert r["messages"] == {t: 4 for t in schemas} and r["frames"] == [2, 3, 4, 5]
    m = meta["radarviz"]
    assert m["format"] == fx.FORMAT and m["frames"] == "2:6" and m["inference"] == "torch fp32"
    assert fx.is_our_export(out)


def test_clouds_cubes_transforms_and_grids_match_the_pipeline(exported, session):
    out, r = exported
    msgs, meta = read_back(out)
    seq, results = pipeline_results(session, range(2, 6))
    assert sum(len(m[3].entities) for m in msgs["/predictions"]) > 0  # the bundled model detects something here
    offset = float(meta["radarviz"]["time_offset_s"])
    assert offset == 2.0  # the synthetic world's poses start at -1.1 s: shifted by whole seconds
    for k, res in enumerate(results):
        ns = int(round((res.t + offset) * 1e9))
        for topic, rows in msgs.items():
            assert rows[k][0] == rows[k][1] == ns, topic  # log time = publish time = frame time
        # radar: one point per detection the pipeline kept, rcs / doppler / age per point
        cloud = msgs["/radar/points"][k][3]
        assert cloud.frame_id == "rig" and cloud.timestamp.ToNanoseconds() == ns
        cols = cloud_columns(cloud)
        assert len(cols["x"]) == len(res.radar) > 0
        for name in ("rcs", "doppler", "doppler_comp", "age", "azimuth", "elevation"):
            np.testing.assert_array_equal(cols[name], getattr(res.radar, name))
        np.testing.assert_array_equal(np.stack([cols["x"], cols["y"], cols["z"]], 1), res.radar.xyz)
        j = len(res.radar) // 2
        assert cols["rcs"][j] == pytest.approx(float(res.radar.rcs[j])) and cols["doppler"][j] == pytest.approx(
            float(res.radar.doppler[j]))
        lid = cloud_columns(msgs["/lidar/points"][k][3])
        assert len(lid["x"]) == len(res.frame.lidar) and lid["ground"].sum() == res.ground.sum()
        # labels and predictions: one cube each, apart (topics and id prefixes), class colours, metadata
        labels = msgs["/labels"][k][3]
        assert [d.type for d in labels.deletions] == [1]  # the previous frame's boxes go first
        assert len(labels.entities) == len(res.labels) > 0
        assert all(e.id.startswith("label/") and len(e.cubes) == 1 for e in labels.entities)
        preds = msgs["/predictions"][k][3]
        assert len(preds.entities) == (0 if res.preds is None else len(res.preds))
        assert all(e.id.startswith("pred/") and meta_of(e)["kind"] == "prediction" for e in preds.entities)
        for e, score in zip(preds.entities, res.preds.score):
            assert float(meta_of(e)["score"]) == pytest.approx(float(score), rel=1e-3)
        # the ego: world -> rig at the frame time
        tf = msgs["/tf"][k][3]
        assert (tf.parent_frame_id, tf.child_frame_id) == ("world", "rig")
        T = res.frame.world_from_rig
        assert [tf.translation.x, tf.translation.y, tf.translation.z] == pytest.approx(T[:3, 3])
        q = tf.rotation
        np.testing.assert_allclose(geometry.quat_to_rot(np.array([q.w, q.x, q.y, q.z])), T[:3, :3], atol=1e-9)
        assert len(msgs["/tf_sensors"][k][3].transforms) == len(seq.sensors)
        # RDM lines: one point per angle, the predicted one at the pipeline's distances
        rdm = {e.id: e for e in msgs["/rdm"][k][3].entities}
        line = rdm["rdm/pred"].lines[0]
        assert len(line.points) == len(res.rdm_angles) and line.type == 1  # LINE_LOOP
        a, d = float(res.rdm_angles[5]), float(res.rdm_pred[5])
        assert (line.points[5].x, line.points[5].y) == pytest.approx((d * np.cos(a), d * np.sin(a)), abs=1e-4)
        # p_occ grid: the Foxglove grid's rows grow with +y (the BEV's with -y)
        g = msgs["/occupancy"][k][3]
        h, w = res.net.p_occ.shape
        assert g.column_count == w and len(g.data) == h * w * 4 and g.fields[0].name == "p_occ"
        vals = np.frombuffer(g.data, "<f4").reshape(h, w)
        np.testing.assert_allclose(vals[::-1], res.net.p_occ, rtol=0, atol=0.5 / 256 + 1e-7)  # P_OCC_STEP
        assert len(np.unique(vals)) > 20  # a map, not a constant
        ext = res.params.config.grid.extent_m
        assert (g.pose.position.x, g.pose.position.y) == (-ext, -ext) and g.cell_size.x == pytest.approx(2 * ext / w)
        tgt = msgs["/freespace_target"][k][3]
        np.testing.assert_array_equal(np.frombuffer(tgt.data, "u1").reshape(res.target.shape)[::-1], res.target)


def test_a_cube_has_the_label_pose_size_colour_and_metadata(exported, session):
    from radarviz.colors import CLASS_COLORS

    out, _ = exported
    msgs, _ = read_back(out)
    _, (res,) = pipeline_results(session, range(3, 4))
    labels = msgs["/labels"][1][3]  # frame 3
    b = res.labels
    k = int(np.argmax(b.size[:, 0]))  # the longest box: its yaw and length matter
    e = labels.entities[k]
    cube = e.cubes[0]
    assert [cube.pose.position.x, cube.pose.position.y, cube.pose.position.z] == pytest.approx(b.center[k], abs=1e-6)
    assert [cube.size.x, cube.size.y, cube.size.z] == pytest.approx(b.size[k], abs=1e-6)  # length, width, height
    q = cube.pose.orientation
    assert 2 * np.arctan2(q.z, q.w) == pytest.approx(float(b.yaw[k]), abs=1e-6) and q.x == q.y == 0
    rgb = CLASS_COLORS[int(b.label[k])] / 255.0
    assert (cube.color.r, cube.color.g, cube.color.b) == pytest.approx(tuple(rgb))
    m = meta_of(e)
    assert m["track_id"] == str(int(b.track_id[k])) and m["kind"] == "label"
    assert m["class"] == ("vehicle", "pedestrian", "cyclist")[int(b.label[k])]
    assert m["result"] in ("kept", "too few detections", "beyond range (kept)", "ignored", "invalid")
    assert e.frame_id == "rig"


def test_topics_option_and_overwrite_of_its_own_file(session, tmp_path, capsys):
    out = tmp_path / "x.mcap"
    assert cli(["export-foxglove", str(session), "--output", str(out), "--frames", "0:2", "--topics",
                "/tf,/labels", "--setting", "torch fp32", "--quiet"]) == 0
    assert "wrote 2 frames (2 topics" in capsys.readouterr().out
    msgs, _ = read_back(out)
    assert sorted(msgs) == ["/labels", "/tf"]
    assert cli(["export-foxglove", str(session), "--output", str(out), "--frames", "0:1", "--topics", "/tf"]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert cli(["export-foxglove", str(session), "--output", str(out), "--frames", "0:1", "--topics", "/tf",
                "--overwrite", "--quiet"]) == 0
    assert [len(v) for v in read_back(out)[0].values()] == [1]


def _one_line_exit_2(capsys, argv: list[str], needle: str) -> None:
    rc = cli(argv)
    err = capsys.readouterr().err
    assert rc == 2, err
    assert len(err.strip().splitlines()) == 1 and needle in err, err


def test_bad_input_one_line_exit_2_and_no_file(session, tmp_path, capsys):
    out = tmp_path / "o.mcap"
    _one_line_exit_2(capsys, ["export-foxglove", str(tmp_path / "nope"), "--output", str(out)], "nope")
    _one_line_exit_2(capsys, ["export-foxglove", str(session), "--output", str(out), "--frames", "5:99"], "--frames")
    _one_line_exit_2(capsys, ["export-foxglove", str(session), "--output", str(tmp_path / "no" / "o.mcap")],
                     "does not exist")
    (tmp_path / "afile").write_text("x")
    _one_line_exit_2(capsys, ["export-foxglove", str(session), "--output", str(tmp_path / "afile" / "o.mcap")],
                     "is not a folder")
    _one_line_exit_2(capsys, ["export-foxglove", str(session), "--output", str(tmp_path)], "is a folder")
    _one_line_exit_2(capsys, ["export-foxglove", str(session), "--output", str(out), "--topics", "/camera"], "--topics")
    _one_line_exit_2(capsys, ["export-foxglove", str(session), "--output", str(out), "--setting", "tpu fp64"],
                     "--setting")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]  # nothing written, no temp left


def test_refuses_a_file_it_did_not_write(session, tmp_path, capsys):
    out = tmp_path / "someone.mcap"
    out.write_bytes(b"their data")
    for extra in ([], ["--overwrite"]):
        _one_line_exit_2(capsys, ["export-foxglove", str(session), "--output", str(out), *extra], str(out))
    assert out.read_bytes() == b"their data"


def test_unwritable_place_and_a_failure_midway_leave_no_file(session, tmp_path, capsys, monkeypatch):
    import radarviz.foxglove_messages as msgs_mod

    out = tmp_path / "half.mcap"
    real = msgs_mod.frame_messages
    seen = []

    def fails_on_the_second_frame(r, ns, sensors, topics):
        seen.append(r.index)
        if len(seen) == 2:
            raise KeyboardInterrupt  # Ctrl-C halfway through
        return real(r, ns, sensors, topics)

    monkeypatch.setattr(msgs_mod, "frame_messages", fails_on_the_second_frame)
    with pytest.raises(KeyboardInterrupt):
        fx.export_foxglove(session, out, "0:3", setting="torch fp32", topics="/tf")
    assert list(tmp_path.iterdir()) == []
    import core.fsio

    monkeypatch.setattr(core.fsio.os, "access", lambda path, mode: False)  # as a non-root user in a read-only folder
    _one_line_exit_2(capsys, ["export-foxglove", str(session), "--output", str(out)], "not writable")
    assert list(tmp_path.iterdir()) == []


def test_missing_extra_names_the_pip_command(session, tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "mcap_protobuf.writer", None)  # as if the extra were not installed
    _one_line_exit_2(capsys, ["export-foxglove", str(session), "--output", str(tmp_path / "o.mcap")],
                     "pip install 'radarviz[foxglove]'")


def test_every_per_detection_column_travels_and_empty_clouds_decode():
    """Columns a reader adds to RadarPoints (a vendor's SNR, a mapping of extras) reach the cloud by name;
    a frame without detections is an empty cloud with the same fields."""
    import dataclasses

    from core.types import RadarPoints
    from radarviz.foxglove_messages import packed_cloud, radar_columns

    @dataclasses.dataclass
    class WithExtras(RadarPoints):
        snr: np.ndarray | None = None
        extra: dict | None = None

    n = 3
    z = np.arange(n, dtype=np.float32)
    pts = WithExtras(xyz=np.stack([z, z + 1, z + 2], 1), doppler=z - 1, doppler_comp=z, rcs=z * 10, azimuth=z,
                     elevation=z, t=np.zeros(n), sensor=np.array([0, 1, 2], np.uint8), age=z / 10,
                     snr=np.array([7.0, 8.0, 9.0]), extra={"range_var": np.array([0.1, 0.2, 0.3], np.float32)})
    names = [c[0] for c in radar_columns(pts)]
    assert names[:6] == ["x", "y", "z", "rcs", "doppler", "age"] and "t" not in names
    assert {"snr", "range_var", "sensor", "doppler_comp"} <= set(names)
    cols = cloud_columns(packed_cloud(5, "rig", radar_columns(pts)))
    np.testing.assert_array_equal(cols["snr"], [7.0, 8.0, 9.0])
    np.testing.assert_array_equal(cols["range_var"], np.array([0.1, 0.2, 0.3], np.float32))
    np.testing.assert_array_equal(cols["sensor"], [0, 1, 2])
    empty = packed_cloud(5, "rig", radar_columns(RadarPoints.empty()))
    assert empty.data == b"" and [f.name for f in empty.fields][:5] == ["x", "y", "z", "rcs", "doppler"]


def _count_entities(path: Path, topic: str) -> list[int]:
    return [len(m[3].entities) for m in read_back(path)[0][topic]]


def test_what_the_app_opens_with_state_thresholds_and_corrected_labels(session, exported, tmp_path, capsys):
    """The export sees what the app shows: state.toml's saved thresholds and labels.journal's edits; a bad
    state.toml is reported and left where it is (the app would move it aside; an export touches nothing)."""
    import shutil

    from radarviz.labelling.export import frame_source
    from radarviz.labelling.journal import LabelStore
    from radarviz.session import Session

    d = tmp_path / "s"
    shutil.copytree(session, d)
    base = read_back(exported[0])[0]  # frames 2..5 at the session's defaults
    n_labels, n_preds = len(base["/labels"][0][3].entities), len(base["/predictions"][0][3].entities)
    (d / "state.toml").write_text('[thresholds]\n"model.score_thresholds" = [0.9, 0.9, 0.9]\n')
    store = LabelStore(d, frame_source(Session.load(d).open_sequence()))
    store.flag("delete", 2, "f2:b0")
    store.close()
    out = tmp_path / "e.mcap"
    argv = ["export-foxglove", str(d), "--output", str(out), "--frames", "2:3", "--topics", "/labels,/predictions",
            "--setting", "torch fp32", "--quiet"]
    assert cli(argv) == 0
    assert _count_entities(out, "/labels") == [n_labels - 1]
    assert _count_entities(out, "/predictions")[0] < n_preds
    (d / "state.toml").write_text("frame = 'x'\n")
    assert cli(argv + ["--overwrite"]) == 0
    err = capsys.readouterr().err
    assert "state.toml not used" in err and (d / "state.toml").read_text() == "frame = 'x'\n"
    assert _count_entities(out, "/predictions") == [n_preds]  # the session's own thresholds


def test_a_bag_session_keeps_the_recording_clock(tmp_path):
    """A session on a ROS bag: its times are already ROS times, so the offset is 0 and every message of a
    frame is stamped with the bag's own LiDAR stamp for it; the synthetic drive written as that bag was
    shifted by the same whole seconds the export adds to the synthetic session (one rule, two writers)."""
    from core.sources import rosbag
    from core.sources.ros.writer import ros_time_offset_s
    from core.sources.synthetic import make_sequence

    seq = make_sequence("urban", seed=3, duration_s=1.0, rig="nuscenes5")
    bag = rosbag.write(seq, tmp_path / "drive", storage="mcap")
    d = tmp_path / "bag_session"
    d.mkdir()
    (d / "session.toml").write_text(f'[session]\nname = "bag"\n[source]\nkind = "rosbag"\npath = "{bag}"\n')
    out = tmp_path / "bag.mcap"
    r = fx.export_foxglove(d, out, "0:2", setting="torch fp32", topics="/tf,/radar/points")
    assert r["offset_s"] == 0.0 and r["messages"] == {"/tf": 2, "/radar/points": 2}
    msgs, _ = read_back(out)
    off = ros_time_offset_s(seq)
    for k in range(2):
        expected = int(round((seq.times[k] + off) * 1e9))  # the bag writer's stamp of LiDAR frame k
        assert abs(msgs["/tf"][k][0] - expected) <= 1000 and msgs["/radar/points"][k][0] == msgs["/tf"][k][0]
