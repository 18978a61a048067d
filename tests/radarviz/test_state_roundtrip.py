"""What the app writes to state.toml it reads back: random valid states (frame, checkpoint, every
tunable of core.tunables, every layer's declared settings, the camera) written, read by the loader
the app uses (radarviz.session.sync.StateSync) and by a real App, and written again: the same
document, the same config, no file moved aside. Also: a builder of the App in "read" mode (what
radarviz export-demo uses) never writes or moves the session's state.toml."""

from __future__ import annotations

import time

import pytest
from fakes import FakeRunner, make_fake_sequence
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from core.config import Config
from core.tunables import TUNABLES, value_of, with_values
from radarviz.layers import LAYERS
from radarviz.session import create as session_create
from radarviz.session import state as ss
from radarviz.session.sync import StateSync, snapshot_of

N_FRAMES = 6
LAYER_TYPES = {c.name: c.setting_types() for c in LAYERS}
CKPT = "runs/r1/model.pt"
FILE_EXAMPLES = 300
APP_EXAMPLES = 12


def _value(t):
    if t.kind is int:
        return st.integers(int(t.lo), int(t.hi))
    return st.floats(t.lo, t.hi, allow_nan=False, allow_infinity=False)


def _layer(types: dict):
    fields = {}
    for k, tp in types.items():
        if isinstance(tp, tuple):
            fields[k] = st.sampled_from(tp)
        elif tp is float:
            fields[k] = st.floats(0.0, 1.0, allow_nan=False)
        else:
            fields[k] = st.booleans()
    return st.fixed_dictionaries(fields)


_xyz = st.lists(st.floats(-500.0, 500.0, allow_nan=False), min_size=3, max_size=3)


@st.composite
def _camera(draw):
    pos, look = draw(_xyz), draw(_xyz)
    if pos == look:
        pos = [pos[0] + 1.0, pos[1], pos[2]]
    up = draw(_xyz.filter(lambda v: any(v)))
    return {"position": pos, "look_at": look, "up": up}


STATES = st.fixed_dictionaries({
    "frame": st.integers(0, N_FRAMES - 1),
    "checkpoint": st.just(CKPT),
    "thresholds": st.fixed_dictionaries({name: _value(t) for name, t in TUNABLES.items()}),
    "layers": st.fixed_dictionaries({name: _layer(types) for name, types in LAYER_TYPES.items()}),
    "camera": _camera(),
})


class _Kept:
    """A layer as snapshot_of reads it: its name and settings()."""

    def __init__(self, name: str, d: dict) -> None:
        self.name, self._d = name, d

    def settings(self) -> dict:
        return dict(self._d)


def _session(root, name: str = "s"):
    d = session_create.new_session(root / name, source={"kind": "synthetic", "scenario": "urban", "seed": 1})
    (d / "runs" / "r1").mkdir(parents=True)
    (d / CKPT).write_bytes(b"the fake runner never reads it")
    return d


def _same(a, b) -> None:
    """Equal documents (TOML writes a float's shortest repr, so floats come back bit for bit)."""
    assert a == b


@settings(max_examples=FILE_EXAMPLES, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(state=STATES)
def test_random_states_round_trip_through_the_file(tmp_path_factory, state):
    d = _session(tmp_path_factory.mktemp("rt", numbered=True))
    ss.save_state(d, state)
    sync = StateSync(d, Config(), n_frames=N_FRAMES, layer_types=LAYER_TYPES)
    try:
        assert sync.problem is None, sync.problem
        assert sync.config == with_values(Config(), state["thresholds"])
        for name, t in TUNABLES.items():
            assert value_of(sync.config, name) == t.kind(state["thresholds"][name])
        assert sync.frame == state["frame"] and sync.checkpoint == str((d / CKPT).resolve())
        assert sync.camera == {k: tuple(v) for k, v in state["camera"].items()}
        again = snapshot_of(sync.frame, sync.config, sync.checkpoint,
                            [_Kept(n, sync.layer(n)) for n in LAYER_TYPES], d, sync.camera)
        _same(again, state)
        assert not list(d.glob("state.toml.bad-*"))
    finally:
        sync.close()


@pytest.fixture(scope="module")
def app_root(tmp_path_factory):
    return tmp_path_factory.mktemp("app_rt")


@settings(max_examples=APP_EXAMPLES, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(state=STATES)
def test_the_app_restores_and_writes_back_the_same_state(app_root, state):
    from radarviz.app import App
    from radarviz.session import Session

    d = _session(app_root, f"s{time.monotonic_ns()}")
    ss.save_state(d, state)
    before = (d / "state.toml").read_bytes()
    a = App(Session.load(d), port=0, sequence=make_fake_sequence(n_frames=N_FRAMES), runner_factory=FakeRunner,
            restart=lambda folder: None)
    try:
        assert a.notices == [], a.notices
        _same(a._snapshot(), state)  # what it would write is what it read
        a.start()
        a.wait_drawn(lambda r: r.index == state["frame"], timeout=60)
        a.state.flush()
        _same(ss.load_state(d), state)
        assert not list(d.glob("state.toml.bad-*"))
    finally:
        a.stop()
    assert (d / "state.toml").read_bytes() == before or ss.load_state(d) == state


def test_old_state_files_are_read(tmp_path):
    """What earlier versions wrote: whole-list thresholds and checkpoint B's colour mode."""
    d = _session(tmp_path)
    (d / "state.toml").write_text('frame = 2\n[thresholds]\n"model.score_thresholds" = [0.3, 0.4, 0.6]\n'
                                  '"model.free_split" = [0.3, 0.7]\n[layers.compare]\nvisible = false\n'
                                  'opacity = 1.0\ncolor_by = "boxes + RDM"\n')
    sync = StateSync(d, Config(), n_frames=N_FRAMES, layer_types=LAYER_TYPES)
    assert sync.problem is None, sync.problem
    assert sync.config.model.score_thresholds == (0.3, 0.4, 0.6) and sync.config.model.free_split == (0.3, 0.7)
    assert sync.layer("compare") == {"visible": False, "opacity": 1.0, "rdm": True}
    sync.close()


def test_read_mode_never_writes_or_moves_the_state(tmp_path):
    """export-demo's App (keep_state="read") beside the session's own app: a good file is used and left
    byte for byte, a bad one is reported and left where it is."""
    from radarviz.app import App
    from radarviz.session import Session

    d = _session(tmp_path)
    for text in ('frame = 3\n[thresholds]\n"model.p_occ" = 0.3\n', 'frame = 3\n[layers.radar]\ncolor_by = "smell"\n'):
        (d / "state.toml").write_text(text)
        a = App(Session.load(d), port=0, sequence=make_fake_sequence(n_frames=N_FRAMES), runner_factory=FakeRunner,
                restart=lambda folder: None, keep_state="read")
        try:
            a.start()
            r = a.wait_drawn(lambda r: True, timeout=60)
            a.layer("radar").gui_visible.value = False
            a.set_frame(1)
            a.wait_drawn(lambda r: r.index == 1, timeout=60)
            if "smell" not in text:
                assert r.params.config.model.p_occ == 0.3 and a.notices == []
            else:
                assert a.notices and "left as it is" in a.notices[0][1]
        finally:
            a.stop()
        assert (d / "state.toml").read_text() == text
        assert not list(d.glob("state.toml.*"))


_BAD_PARTS = [  # (where, a value the checker refuses)
    ("frame", N_FRAMES + 5),
    ("thresholds.model.p_occ", 7.0),
    ("thresholds.accum.window_s", -1.0),
    ("layers.radar.color_by", "smell"),
    ("layers.labels.opacity", 3.0),
    ("camera", {"position": [0, 0, 0], "look_at": [0, 0, 0], "up": [0, 0, 1]}),
    ("nonsense", 1),
]


def _with_bad(state: dict, where: str, value) -> dict:
    doc = {k: (dict(v) if isinstance(v, dict) else v) for k, v in state.items()}
    doc["layers"] = {n: dict(d) for n, d in state["layers"].items()}
    head, _, rest = where.partition(".")
    if not rest:
        doc[head] = value
    elif head == "thresholds":
        doc["thresholds"][rest] = value
    else:
        name, key = rest.split(".")
        doc["layers"][name][key] = value
    return doc


@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(state=STATES, bad=st.sampled_from(_BAD_PARTS))
def test_one_bad_part_costs_only_itself(tmp_path_factory, state, bad):
    """A valid state with one part spoiled: that part starts from its default, every other part is
    restored, the problem names the key, and the user's file is kept beside it byte for byte."""
    where, value = bad
    d = _session(tmp_path_factory.mktemp("bad", numbered=True))
    doc = _with_bad(state, where, value)
    ss.write_atomic(d / "state.toml", __import__("tomli_w").dumps(doc))
    raw = (d / "state.toml").read_bytes()
    sync = StateSync(d, Config(), n_frames=N_FRAMES, layer_types=LAYER_TYPES)
    try:
        assert sync.problem is not None and sync.partly and where.split(".")[0] in sync.problem
        kept = list(d.glob("state.toml.bad-*"))
        assert len(kept) == 1 and kept[0].read_bytes() == raw
        th = dict(state["thresholds"])
        if where.startswith("thresholds."):
            th.pop(where.partition(".")[2])
        assert sync.config == with_values(Config(), th)
        assert sync.frame == (None if where == "frame" else state["frame"])
        assert sync.camera == (None if where == "camera" else {k: tuple(v) for k, v in state["camera"].items()})
        for name, settings_ in state["layers"].items():
            want = dict(settings_)
            if where.startswith(f"layers.{name}."):
                want.pop(where.rpartition(".")[2])
            assert sync.layer(name) == want
    finally:
        sync.close()
