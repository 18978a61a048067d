"""export-demo's thinning of viser's scene recording, on a real viser server's serializer: scripts and
/edit/ nodes dropped, float32 point positions sent as float16, everything else untouched."""

import msgspec
import numpy as np
import pytest
import viser
import zstandard

from radarviz.commands.export_demo_record import thin_recording


def _decode(data: bytes) -> tuple[dict, bytes]:
    inner = zstandard.ZstdDecompressor().decompress(data[8:], max_output_size=int.from_bytes(data[:8], "little"))
    n = int.from_bytes(inner[:8], "little")
    return msgspec.msgpack.decode(inner[8:8 + n]), inner


@pytest.fixture
def server():
    s = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield s
    s.stop()


def test_thinning_drops_scripts_and_pick_boxes_and_halves_points(server):
    rng = np.random.default_rng(0)
    pts = rng.uniform(-140, 140, (500, 3)).astype(np.float32)
    rgb = rng.integers(0, 255, (500, 3)).astype(np.uint8)
    ser = server.get_scene_serializer()
    h = server.scene.add_point_cloud("/radar/points", pts, rgb, point_size=0.6, precision="float32")
    lidar = server.scene.add_point_cloud("/lidar/points", pts[:10], rgb[:10], precision="float16")
    server.scene.add_box("/edit/pick/0", color=(1, 2, 3), dimensions=(1, 1, 1))
    mesh = server.scene.add_mesh_simple("/labels/boxes/0", pts[:3], np.array([[0, 1, 2]], np.uint32))
    import plotly.graph_objects as go

    server.gui.add_plotly(go.Figure())  # sends plotly.js as a scene-serialised script
    ser.insert_sleep(0.1)
    h.points = pts[::-1].copy()
    lidar.points = pts[10:20].copy()
    stats = thin_recording(ser)
    doc, _ = _decode(ser.serialize())
    kinds = [m["type"] for _, m in doc["messages"]]
    names = [m.get("name", "") for _, m in doc["messages"]]
    assert "RunJavascriptMessage" not in kinds and stats["scripts_dropped"] == 1
    assert not any(n.startswith("/edit/") for n in names) and stats["nodes_dropped"] >= 1
    assert "/labels/boxes/0" in names and mesh is not None
    radar = [m for _, m in doc["messages"] if m.get("name") == "/radar/points"]
    made = next(m for m in radar if m["type"] == "PointCloudMessage")
    upd = next(m for m in radar if m["type"] == "SceneNodeUpdateMessage")
    assert made["props"]["precision"] == "float16"
    assert made["props"]["points"]["dtype"] == "<f2" and upd["updates"]["points"]["dtype"] == "<f2"
    assert made["props"]["colors"]["dtype"] == "|u1"
    # the saved bytes are what float16 saves on two sends of 500 points; float16 steps at 128-256 m are 1/8 m
    assert stats["points_bytes_saved"] == 2 * 500 * 3 * 2
    assert 130 < stats["max_abs_m"] <= 140
    buf = np.frombuffer(ser._binary_buffers[made["props"]["points"]["__binary_index"]], "<f2").astype(np.float32)
    assert np.abs(buf.reshape(-1, 3) - pts).max() <= 0.0625 + 1e-6
    # a point cloud already at float16 is left as it is
    lid = next(m for _, m in doc["messages"] if m.get("name") == "/lidar/points" and m["type"] == "PointCloudMessage")
    assert lid["props"]["points"]["dtype"] == "<f2"
