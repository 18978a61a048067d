"""nuScenes reader and writer: round trip, laziness, devkit-openable folder, geometry, bad input."""

import json
import shutil
import warnings

import numpy as np
import pytest

from core import geometry
from core.errors import DataError
from core.sources import nuscenes
from core.sources.nuscenes import pcd
from core.sources.nuscenes.tables import TABLES
from core.sources.synthetic.tiny import tiny_sequence


@pytest.fixture(scope="module")
def seq():
    return tiny_sequence(1.6, seed=3)


@pytest.fixture(scope="module")
def root(tmp_path_factory, seq):
    r = tmp_path_factory.mktemp("nusc")
    nuscenes.write(seq, r, scene_name="scene-0001")
    nuscenes.write(tiny_sequence(1.0, seed=4, name="other"), r, scene_name="scene-0002")
    return r


def _copy(root, tmp_path):
    dst = tmp_path / "copy"
    shutil.copytree(root, dst)
    return dst


def _table(r, name):
    return json.loads((r / "v1.0-mini" / f"{name}.json").read_text())


def _put(r, name, rows):
    (r / "v1.0-mini" / f"{name}.json").write_text(json.dumps(rows))


def _sorted(p):
    return p.select(np.lexsort((p.xyz[:, 1], p.xyz[:, 0], p.t)))


def test_roundtrip_points_poses_boxes(seq, root):
    r = nuscenes.load(root, scene="scene-0001")
    assert r.name == "scene-0001" and len(r) == len(seq)
    np.testing.assert_allclose(r.times, seq.times, atol=1e-6)
    keys = r.key_frames()
    assert keys.tolist() == [0, 5, 10, 15]  # 10 Hz frames, key frames every 0.5 s
    # radar: every detection back, world frame, all columns
    a, b = _sorted(seq.radar_between(-1, 99)), _sorted(r.radar_between(-1, 99))
    assert len(a) == len(b) > 0
    np.testing.assert_allclose(b.xyz, a.xyz, atol=2e-5)
    for col in ("doppler", "doppler_comp", "rcs", "azimuth", "elevation"):
        np.testing.assert_allclose(getattr(b, col), getattr(a, col), atol=2e-5, err_msg=col)
    np.testing.assert_allclose(b.t, a.t, atol=1e-6)
    name_to_new = {s.name: i for i, s in enumerate(r.sensors)}
    assert (b.sensor == np.array([name_to_new[s.name] for s in seq.sensors])[a.sensor]).all()
    # poses and sensors
    np.testing.assert_allclose(r.pose_at(seq.times), seq.pose_at(seq.times), atol=1e-9)
    for s in seq.sensors:
        np.testing.assert_allclose(r.sensors[name_to_new[s.name]].rig_from_sensor, s.rig_from_sensor, atol=1e-12)
    assert [s.kind for s in r.sensors] == ["radar"] * 5 + ["lidar"]
    # frames: LiDAR in the rig frame, boxes at key frames only
    track_map = {}
    for i in range(len(seq)):
        fa, fb = seq[i], r[i]
        np.testing.assert_allclose(fb.lidar.xyz, fa.lidar.xyz, atol=1e-5)
        np.testing.assert_array_equal(fb.lidar.ring, fa.lidar.ring)
        np.testing.assert_allclose(fb.lidar.intensity, fa.lidar.intensity, atol=1e-5)
        np.testing.assert_allclose(fb.world_from_rig, fa.world_from_rig, atol=1e-9)
        if i not in keys:
            assert fb.boxes is None
            continue
        ba, bb = fa.boxes, fb.boxes
        np.testing.assert_allclose(bb.center, ba.center, atol=1e-4)
        np.testing.assert_allclose(bb.size, ba.size, atol=1e-6)
        np.testing.assert_allclose(geometry.wrap_angle(bb.yaw - ba.yaw), 0, atol=1e-5)
        np.testing.assert_array_equal(bb.label, ba.label)
        np.testing.assert_array_equal(bb.num_lidar_pts, ba.num_lidar_pts)
        np.testing.assert_array_equal(bb.num_radar_pts, ba.num_radar_pts)
        for ta, tb in zip(ba.track_id, bb.track_id):
            assert track_map.setdefault(int(ta), int(tb)) == int(tb)  # one instance per track
        # constant-velocity tracks: the devkit-style centre difference recovers the velocity
        np.testing.assert_allclose(bb.velocity, ba.velocity, atol=1e-3)
    assert len(set(track_map.values())) == len(track_map)


def test_scenes_and_selection(root):
    assert nuscenes.scenes(root, "v1.0-mini") == ["scene-0001", "scene-0002"]
    assert nuscenes.load(root).name == "scene-0001"
    assert len(nuscenes.load(root, scene="scene-0002")) == 10
    with pytest.raises(DataError, match=r"no scene named 'scene-9'.*scene-0001, scene-0002"):
        nuscenes.load(root, scene="scene-9")
    with pytest.raises(DataError, match=r"no table folder 'v1.0-trainval' \(found: \['v1.0-mini'\]\)"):
        nuscenes.load(root, version="v1.0-trainval")


def test_open_reads_no_point_file(root, tmp_path):
    r0 = _copy(root, tmp_path)
    shutil.rmtree(r0 / "samples")
    shutil.rmtree(r0 / "sweeps")
    seq = nuscenes.load(r0, scene="scene-0001")  # tables only: fine without any point file
    assert len(seq) == 16 and len(seq.pose_times) > 16
    assert len(seq.sweeps_between(0.0, 0.5)) > 0


def test_radar_window_reads_only_its_sweeps(root, monkeypatch):
    seq = nuscenes.load(root, scene="scene-0001")
    read = []
    real = pcd.read_radar_pcd
    monkeypatch.setattr(pcd, "read_radar_pcd", lambda p, **k: read.append(p) or real(p, **k))
    pts = seq.radar_between(0.5, 1.0)
    assert len(read) == len(seq.sweeps_between(0.5, 1.0)) and 30 <= len(read) <= 40  # 5 radars x 13 Hz x 0.5 s
    assert ((pts.t > 0.5) & (pts.t <= 1.0)).all()
    seq.radar_between(0.5, 1.0)
    assert len(read) == len(seq.sweeps_between(0.5, 1.0))  # second read from the LRU cache


def test_devkit_openable_folder(root):
    names = {p.stem for p in (root / "v1.0-mini").glob("*.json")}
    assert names == set(TABLES)
    t = {n: _table(root, n) for n in TABLES}
    tok = {n: {r["token"] for r in rows} for n, rows in t.items()}
    assert t["map"] and all((root / m["filename"]).is_file() for m in t["map"])
    assert (root / t["map"][0]["filename"]).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    in_maps = {lt for m in t["map"] for lt in m["log_tokens"]}
    assert {r["token"] for r in t["log"]} <= in_maps
    assert all(a["instance_token"] in tok["instance"] for a in t["sample_annotation"])
    assert all(i["category_token"] in tok["category"] for i in t["instance"])
    assert all(s["calibrated_sensor_token"] in tok["calibrated_sensor"] for s in t["sample_data"])
    assert all(c["sensor_token"] in tok["sensor"] for c in t["calibrated_sensor"])
    assert all(s["ego_pose_token"] in tok["ego_pose"] for s in t["sample_data"])
    assert all(s["sample_token"] in tok["sample"] for s in t["sample_data"])
    for sd in t["sample_data"]:  # key frames under samples/, sweeps under sweeps/, spare byte after radar points
        assert sd["filename"].startswith("samples/" if sd["is_key_frame"] else "sweeps/")
    radar = [sd for sd in t["sample_data"] if "RADAR" in sd["filename"]]
    f = root / radar[0]["filename"]
    blob = f.read_bytes()
    n = int(blob.split(b"POINTS ")[1].split(b"\n")[0])
    assert len(blob) - blob.index(b"DATA binary\n") - len(b"DATA binary\n") == 43 * n + 1
    # every key sample has one key radar sweep per channel
    key_radar = [sd for sd in radar if sd["is_key_frame"]]
    assert len(key_radar) == 5 * len([s for s in t["sample"]])


def test_quaternion_order_90_degree_yaw(root, tmp_path):
    """calibrated_sensor rotation [w, x, y, z] = 90 deg about z: the sensor's +x is the rig's +y."""
    r0 = _copy(root, tmp_path)
    cal, sensors = _table(r0, "calibrated_sensor"), _table(r0, "sensor")
    front = next(s["token"] for s in sensors if s["channel"] == "RADAR_FRONT")
    h = np.sqrt(0.5)
    for c in cal:
        if c["sensor_token"] == front:
            c["rotation"], c["translation"] = [h, 0.0, 0.0, h], [0.0, 0.0, 0.0]
    _put(r0, "calibrated_sensor", cal)
    poses = _table(r0, "ego_pose")
    for p in poses:
        p["rotation"], p["translation"] = [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
    _put(r0, "ego_pose", poses)
    seq = nuscenes.load(r0, scene="scene-0001")
    ch = seq._radar[0]
    assert ch.name == "RADAR_FRONT"
    arr = np.zeros(1, pcd.RADAR_DTYPE)
    arr["x"], arr["vx"], arr["ambig_state"] = 10.0, -2.0, 3
    pcd.write_radar_pcd(r0 / ch.files[0], arr)
    pts = seq.radar_between(ch.times_us[0] / 1e6 - 1e-4, ch.times_us[0] / 1e6)
    pts = pts.select(pts.sensor == 0)
    np.testing.assert_allclose(pts.xyz, [[0.0, 10.0, 0.0]], atol=1e-5)
    assert pts.azimuth[0] == 0.0 and pts.doppler[0] == pytest.approx(-2.0)
    np.testing.assert_allclose(seq.sensors[0].rig_from_sensor[:3, 0], [0, 1, 0], atol=1e-12)


def test_category_mapping(root, tmp_path):
    r0 = _copy(root, tmp_path)
    cats = _table(r0, "category")
    by_name = {c["name"]: c["token"] for c in cats}
    inst = _table(r0, "instance")
    seq0 = nuscenes.load(r0, scene="scene-0001")
    tracks = sorted({int(t) for t in seq0[0].boxes.track_id})
    new = ["vehicle.trailer", "human.pedestrian.police_officer", "vehicle.motorcycle", "movable_object.barrier"]
    for row, name in zip(tracks, new):
        inst[row]["category_token"] = by_name[name]
    _put(r0, "instance", inst)
    b = nuscenes.load(r0, scene="scene-0001")[0].boxes
    got = dict(zip(b.track_id.tolist(), b.label.tolist()))
    assert got == {tracks[0]: 0, tracks[1]: 1, tracks[2]: 2}  # the barrier is dropped
    assert nuscenes.CATEGORY_TO_CLASS["vehicle.bus.bendy"] == 0
    assert nuscenes.CATEGORY_TO_CLASS["human.pedestrian.construction_worker"] == 1
    assert "human.pedestrian.stroller" not in nuscenes.CATEGORY_TO_CLASS


def test_dangling_token(root, tmp_path):
    r0 = _copy(root, tmp_path)
    sd = _table(r0, "sample_data")
    sd[3]["calibrated_sensor_token"] = "f" * 32
    _put(r0, "sample_data", sd)
    with pytest.raises(DataError, match=r"sample_data\.json.*dangling token.*calibrated_sensor_token = 'f{32}'"):
        nuscenes.load(r0)


def test_missing_table_and_bad_json(root, tmp_path):
    r0 = _copy(root, tmp_path)
    (r0 / "v1.0-mini" / "visibility.json").unlink()
    with pytest.raises(DataError, match=r"visibility\.json.*table visibility\.json is missing"):
        nuscenes.load(r0)
    (r0 / "v1.0-mini" / "visibility.json").write_text("[{")
    with pytest.raises(DataError, match=r"visibility\.json.*not valid JSON"):
        nuscenes.scenes(r0)


def test_bad_sweeps_skipped_with_count(root, tmp_path):
    r0 = _copy(root, tmp_path)
    seq = nuscenes.load(r0, scene="scene-0001")
    idx = seq.sweeps_between(0.0, 1.0)
    (ci, k), (cj, m) = idx[2], idx[7]
    (r0 / seq._radar[ci].files[k]).unlink()  # a missing sweep file
    f = r0 / seq._radar[cj].files[m]
    f.write_bytes(f.read_bytes()[:-50])  # a truncated one
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        pts = seq.radar_between(0.0, 1.0)
    msgs = [str(x.message) for x in w if issubclass(x.category, nuscenes.SkippedSweepWarning)]
    assert len(msgs) == 2 and "2 bad sweep(s) skipped so far" in msgs[-1]
    assert any("radar sweep file is missing" in s for s in msgs) and any("truncated PCD" in s for s in msgs)
    assert len(pts) > 0 and len(seq.bad_sweeps) == 2
    strict = nuscenes.load(r0, scene="scene-0001", on_bad_sweep="raise")
    with pytest.raises(DataError, match=r"\.pcd.*(missing|truncated)"):
        strict.radar_between(0.0, 1.0)
    # a missing LiDAR file: empty sweep and a warning (strict: DataError naming the file)
    (r0 / seq._lidar.files[3]).unlink()
    with pytest.warns(nuscenes.SkippedSweepWarning, match="LiDAR sweep file is missing"):
        assert len(seq[3].lidar) == 0
    with pytest.raises(DataError, match=r"LIDAR_TOP.*\.pcd\.bin: LiDAR sweep file is missing"):
        strict[3]


def test_filter_states_option(root, tmp_path):
    r0 = _copy(root, tmp_path)
    seq = nuscenes.load(r0, scene="scene-0001")
    ci, k = seq.sweeps_between(0.0, 1.0)[0]
    f = r0 / seq._radar[ci].files[k]
    arr = pcd.read_radar_pcd(f)
    arr["invalid_state"][:3] = 1
    pcd.write_radar_pcd(f, arr)
    t = seq._radar[ci].times_us[k] / 1e6
    n_on = int((nuscenes.load(r0, scene="scene-0001").radar_between(t - 1e-4, t).sensor == ci).sum())
    n_off = int((nuscenes.load(r0, scene="scene-0001", filter_states=False).radar_between(t - 1e-4, t).sensor == ci).sum())
    assert n_off == len(arr) and n_on == len(arr) - 3


def test_writer_refuses_duplicate_scene(root, seq):
    with pytest.raises(DataError, match="scene 'scene-0001' already exists"):
        nuscenes.write(seq, root, scene_name="scene-0001")


def test_duplicate_or_missing_token(root, tmp_path):
    r0 = _copy(root, tmp_path)
    inst = _table(r0, "instance")
    inst.append(dict(inst[0]))
    _put(r0, "instance", inst)
    with pytest.raises(DataError, match=r"instance\.json: token '[0-9a-f]{32}' appears twice"):
        nuscenes.load(r0)
    del inst[-1]["token"]
    _put(r0, "instance", inst)
    with pytest.raises(DataError, match=r"instance\.json: record \d+ has no string 'token'"):
        nuscenes.scenes(r0)


def test_sweeps_point_to_the_following_sample(root):
    samples = {s["token"]: s["timestamp"] for s in _table(root, "sample")}
    scene_last = {s["last_sample_token"] for s in _table(root, "scene")}
    for sd in _table(root, "sample_data"):
        ts = samples[sd["sample_token"]]
        if sd["is_key_frame"] and "LIDAR" in sd["filename"]:
            assert ts == sd["timestamp"]
        elif not sd["is_key_frame"]:
            assert ts >= sd["timestamp"] or sd["sample_token"] in scene_last


def test_bad_records_name_table_and_token(root, tmp_path):
    """Every record a scene uses is checked on open; a quaternion within 1e-3 of unit norm is rounding."""
    r = _copy(root, tmp_path)
    rows = _table(r, "sample_annotation")
    q = np.asarray(rows[0]["rotation"])
    rows[0]["rotation"] = list(q * (1 + 5e-4))
    _put(r, "sample_annotation", rows)
    ref = nuscenes.load(root, scene="scene-0001")
    got = nuscenes.load(r, scene="scene-0001")
    k = int(ref.key_frames()[0])
    np.testing.assert_allclose(got.boxes_at(k).yaw, ref.boxes_at(k).yaw, atol=1e-6)
    rows[0]["rotation"] = list(q * 1.01)
    _put(r, "sample_annotation", rows)
    with pytest.raises(DataError, match=rf"sample_annotation\.json: record '{rows[0]['token']}': rotation is not a "
                                        r"unit quaternion \(norm 1\.01\)"):
        nuscenes.load(r, scene="scene-0001")
    rows[0]["rotation"] = list(q)
    rows[0]["size"] = [1.0, 0.0, 2.0]
    _put(r, "sample_annotation", rows)
    with pytest.raises(DataError, match=r"size must be 3 sizes in \(0, 1000\] m"):
        nuscenes.load(r, scene="scene-0001")
    _put(r, "sample_annotation", _table(root, "sample_annotation"))
    sd = _table(r, "sample_data")
    sd[0]["timestamp"] = 1.5
    _put(r, "sample_data", sd)
    with pytest.raises(DataError, match=rf"sample_data\.json: record '{sd[0]['token']}': timestamp must be an integer"):
        nuscenes.load(r, scene="scene-0001")
    sd[0]["timestamp"] = _table(root, "sample_data")[0]["timestamp"]
    sd[0]["filename"] = "../../etc/passwd"
    _put(r, "sample_data", sd)
    with pytest.raises(DataError, match=r"filename must be a relative path inside the dataroot"):
        nuscenes.load(r, scene="scene-0001")
