"""Fuzz the app's state.toml (radarviz.session.state.load_state + check_state) with mutated files.

A valid state.toml as the app writes it (frame, checkpoint, thresholds, layers) is mutated: text
truncated or bit-flipped, a value set to a wrong type or to NaN / inf / a huge or out-of-range number,
a key removed, an unknown key added. Each case must end in a DataError naming state.toml (and then
keep_bad_state keeps the very bytes the user had beside it) or in a finite config that the
core.config dataclasses accept.
"""

from __future__ import annotations

import copy

import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from core.config import Config
from core.errors import DataError
from radarviz.session import state as ss

SETTINGS = settings(max_examples=500, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
N_FRAMES = 40
LAYERS = {"radar": {"visible": bool, "opacity": float, "color_by": ("sensor", "doppler", "rcs", "age")},
          "labels": {"visible": bool, "opacity": float, "color_by": ("result",)},
          "lidar": {"visible": bool, "opacity": float, "color_by": ("height", "ground")}}
BASE = {
    "frame": 12, "checkpoint": "bundled",
    "thresholds": {"accum.rcs_min_dbsm": -40.0, "accum.window_s": 0.5, "labels.min_radar_points": 4,
                   "labels.filter_range_m": 70.0, "model.p_occ": 0.5, "model.free_split.free": 0.35,
                   "model.free_split.occupied": 0.65, "model.score_thresholds.vehicle": 0.5,
                   "model.score_thresholds.pedestrian": 0.5, "model.score_thresholds.cyclist": 0.5},
    "layers": {"radar": {"visible": True, "opacity": 1.0, "color_by": "doppler"}, "labels": {"visible": False, "opacity": 0.5}},
    "extra": {"note": "x"},
}
KEYS = ["frame", "checkpoint", "thresholds", "layers", "extra", "bogus"] + [f"thresholds.{k}" for k in BASE["thresholds"]] + [
    "thresholds.grid.size_px", "thresholds.bogus", "layers.radar", "layers.radar.visible", "layers.radar.opacity",
    "layers.radar.color_by", "layers.radar.bogus", "layers.ghost"]
VALUES = [float("nan"), float("inf"), -float("inf"), 1e308, -1e308, 0, -1, 2**63 - 1, 0.0, 1.5, -1.0, 1e-300, "", "x",
          True, [], [0.1], [0.9, 0.1], [0.5, 0.5, 0.5, 0.5], [float("nan"), 0.5], {}, {"a": 1}, 39, 40]


def _edit(doc: dict, key: str, value, drop: bool) -> None:
    if key.startswith("thresholds.") or key.startswith("layers."):
        table, rest = key.split(".", 1)
        if not isinstance(doc.get(table), dict):
            doc[table] = {}
        t = doc[table]
        if table == "layers" and "." in rest:
            name, field = rest.split(".", 1)
            if not isinstance(t.get(name), dict):
                t[name] = {}
            t, rest = t[name], field
    else:
        t, rest = doc, key
    if drop:
        t.pop(rest, None)
    else:
        t[rest] = value


def _text(ops) -> bytes:
    doc = copy.deepcopy(BASE)
    for how, key, value, _ in ops:
        if how in ("set", "drop"):
            _edit(doc, key, value, how == "drop")
    raw = tomli_w.dumps(doc).encode()
    for how, _, _, pos in ops:
        if how == "truncate":
            raw = raw[: pos % (len(raw) + 1)]
        elif how == "flip" and raw:
            b = bytearray(raw)
            b[pos % len(b)] ^= 1 << (pos % 8)
            raw = bytes(b)
    return raw


OPS = st.lists(st.tuples(st.sampled_from(["set", "set", "set", "drop", "truncate", "flip"]), st.sampled_from(KEYS),
                         st.sampled_from(VALUES), st.integers(0, 10**6)), min_size=1, max_size=3)


@SETTINGS
@given(ops=OPS)
def test_fuzz_state_toml(fuzz, tmp_path_factory, ops):
    d = tmp_path_factory.mktemp("st", numbered=True)
    raw = _text(ops)
    (d / "state.toml").write_bytes(raw)

    def load() -> Config:
        try:
            data = ss.load_state(d)
            return ss.check_state(data, d / "state.toml", Config(), n_frames=N_FRAMES, layers=LAYERS).validate()
        except DataError as e:
            assert "state.toml" in str(e), str(e)
            kept = ss.keep_bad_state(d)  # what the app does: the user's bytes stay beside it
            assert kept.read_bytes() == raw and not (d / "state.toml").exists()
            raise

    fuzz("state.toml", load)


def test_base_state_is_valid(tmp_path):
    (tmp_path / "state.toml").write_text(tomli_w.dumps(BASE))
    cfg = ss.check_state(ss.load_state(tmp_path), tmp_path / "state.toml", Config(), n_frames=N_FRAMES, layers=LAYERS)
    assert cfg.model.free_split == (0.35, 0.65)
