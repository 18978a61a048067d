"""Fuzz session.toml (radarviz.session.Session.load) with mutated files.

A valid session.toml (synthetic source, model, [config] overrides) is mutated: the text truncated or
bit-flipped, a key set to a wrong type or to NaN / inf / a huge number, a key removed, an unknown key
added. Session.load must end in a DataError naming session.toml, or in a Session whose config and
source values are finite (the recording is not opened: that is the source readers' fuzz).
"""

from __future__ import annotations

import tomllib

import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from core.errors import DataError
from radarviz.session import Session

SETTINGS = settings(max_examples=500, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

BASE = {
    "session": {"name": "fuzz", "description": "a drive"},
    "source": {"kind": "synthetic", "scenario": "urban", "seed": 3, "duration_s": 2.0, "rig": "paper8",
               "lidar_beams": 32},
    "model": {"checkpoint": "bundled"},
    "config": {"grid": {"size_px": 256, "extent_m": 50.0}, "model": {"input_size": 256, "p_occ": 0.5},
               "accum": {"window_s": 0.5, "rcs_min_dbsm": -40.0}, "train": {"lr": 1e-3, "batch_size": 2}},
}
KEYS = ["session.name", "session.description", "source.kind", "source.scenario", "source.seed", "source.duration_s",
        "source.rig", "source.lidar_beams", "source.dataroot", "source.path", "model.checkpoint", "config.grid.size_px",
        "config.grid.extent_m", "config.model.input_size", "config.model.p_occ", "config.accum.window_s",
        "config.accum.rcs_min_dbsm", "config.train.lr", "config.train.batch_size", "config", "source", "extra",
        "config.bogus", "config.accum.bogus"]
VALUES = [float("nan"), float("inf"), -float("inf"), 1e308, -1e308, 0, -1, 2**63 - 1, 0.0, 1.5, "", "x", "a\x00b",
          True, [], [1, 2], {}, {"a": 1}, "nuscenes", "rosbag", "highway", "/nonexistent/x.pt", 128]


def _edit(doc: dict, key: str, value, drop: bool) -> None:
    parts = key.split(".")
    t = doc
    for p in parts[:-1]:
        if not isinstance(t.get(p), dict):
            t[p] = {}
        t = t[p]
    if drop:
        t.pop(parts[-1], None)
    else:
        t[parts[-1]] = value


def _text(ops) -> bytes:
    import copy

    doc = copy.deepcopy(BASE)
    raw = None
    for how, key, value, _pos in ops:
        if how in ("set", "drop"):
            _edit(doc, key, value, how == "drop")
    raw = tomli_w.dumps(doc).encode()
    for how, _key, _value, pos in ops:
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
def test_fuzz_session_toml(fuzz, tmp_path_factory, ops):
    d = tmp_path_factory.mktemp("s", numbered=True)
    (d / "session.toml").write_bytes(_text(ops))

    def load() -> Session:
        try:
            s = Session.load(d)
        except DataError as e:
            assert "session.toml" in str(e), str(e)
            raise
        s.config.validate()  # the loaded config passes the network's cross-checks too
        return s  # walked by the fixture: source values and every config field finite

    fuzz("session.toml", load)


def test_base_session_toml_is_valid(tmp_path):
    (tmp_path / "session.toml").write_text(tomli_w.dumps(BASE))
    s = Session.load(tmp_path)
    assert s.config.grid.size_px == 256 and tomllib.loads((tmp_path / "session.toml").read_text()) == BASE
