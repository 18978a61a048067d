"""Fuzz every TOML and JSON-lines reader with deep nesting (core.parsers' depth limit).

Each case puts a value nested 1-3000 levels deep (inline tables, arrays, both mixed, dotted keys, table
headers; JSON arrays and objects) into an otherwise valid file: state.toml, session.toml, a config, a
ROS mapping file, a label journal line. Python's tomllib and json recurse per level, so a few hundred
levels raised RecursionError through every reader (and the app did not start). Each case must end in a
DataError naming the file, or a reported skip naming the journal line, or in data when shallow enough.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from core.config import Config, to_dict
from core.errors import DataError
from core.parsers import MAX_DEPTH, loads_json, loads_toml
from radarviz.labelling.journal import JOURNAL_NAME, LabelStore
from tests.fuzz.test_fuzz_journal import N_FRAMES, World

SETTINGS = settings(max_examples=60, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
TOML_SHAPES = ("inline", "array", "mixed", "dotted", "header", "array_of_inline")
JSON_SHAPES = ("array", "object", "mixed", "in_string")
depths = st.one_of(st.integers(1, 3 * MAX_DEPTH), st.integers(200, 3000))


def deep_toml(depth: int, shape: str) -> str:
    """A TOML line (or table header and line) whose value nests ``depth`` levels."""
    if shape == "inline":
        return "deep = " + "{a = " * depth + "1" + "}" * depth + "\n"
    if shape == "array":
        return "deep = " + "[" * depth + "1" + "]" * depth + "\n"
    if shape == "mixed":
        return "deep = " + "[{a = " * (depth // 2) + "1" + "}]" * (depth // 2) + "\n"
    if shape == "array_of_inline":
        return "deep = [" + "{a = [" * (depth // 2) + "]}" * (depth // 2) + "]\n"
    if shape == "dotted":
        return ".".join(["a"] * depth) + " = 1\n"
    return "[" + ".".join(["a"] * depth) + "]\nx = 1\n"  # header


def deep_json(depth: int, shape: str) -> str:
    if shape == "array":
        return "[" * depth + "]" * depth
    if shape == "object":
        return '{"a":' * depth + "1" + "}" * depth
    if shape == "in_string":  # brackets inside a string are not nesting: shallow, parses
        return '"' + "[{" * depth + '"'
    return '[{"a":' * (depth // 2) + "1" + "}]" * (depth // 2)


def _top(text: str, deep: str) -> bytes:
    """``deep`` before the first table (top-level keys) or, for a header, at the end."""
    return (text + "\n" + deep if deep.startswith("[") else deep + text).encode()


@SETTINGS
@given(depth=depths, shape=st.sampled_from(TOML_SHAPES))
def test_state_toml_nesting(fuzz, tmp_path_factory, depth, shape):
    from radarviz.session import state as ss

    d = tmp_path_factory.mktemp("st", numbered=True)
    base = tomli_w.dumps({"frame": 1, "checkpoint": "bundled"})
    (d / "state.toml").write_bytes(_top(base, deep_toml(depth, shape)))

    def load():
        try:
            return ss.check_state(ss.load_state(d), d / "state.toml", Config(), n_frames=4, layers={})
        except DataError as e:
            assert "state.toml" in str(e), str(e)
            raise

    fuzz("state.toml", load)


@SETTINGS
@given(depth=depths, shape=st.sampled_from(TOML_SHAPES))
def test_session_toml_nesting(fuzz, tmp_path_factory, depth, shape):
    from radarviz.session import Session

    d = tmp_path_factory.mktemp("s", numbered=True)
    base = tomli_w.dumps({"session": {"name": "n"}, "source": {"kind": "synthetic", "seed": 1}})
    (d / "session.toml").write_bytes(_top(base, deep_toml(depth, shape)))

    def load():
        try:
            return Session.load(d)
        except DataError as e:
            assert "session.toml" in str(e), str(e)
            raise

    fuzz("session.toml", load)


@SETTINGS
@given(depth=depths, shape=st.sampled_from(TOML_SHAPES))
def test_config_toml_nesting(fuzz, tmp_path_factory, depth, shape):
    p = tmp_path_factory.mktemp("cfg", numbered=True) / "c.toml"
    p.write_bytes(_top(tomli_w.dumps(to_dict(Config())), deep_toml(depth, shape)))

    def load():
        try:
            return Config.load(p)
        except DataError as e:
            assert str(p) in str(e), str(e)
            raise

    fuzz("config toml", load)


@SETTINGS
@given(depth=depths, shape=st.sampled_from(TOML_SHAPES))
def test_mapping_toml_nesting(fuzz, tmp_path_factory, depth, shape):
    from core.sources.ros.mapping import read_mapping

    d = tmp_path_factory.mktemp("map", numbered=True)
    p = d / "mapping.toml"
    p.write_bytes(_top("", deep_toml(depth, shape)))

    def load():
        try:
            return read_mapping(p, d / "bag.mcap")
        except DataError as e:
            assert str(p) in str(e), str(e)
            raise

    fuzz("mapping toml", load)


@SETTINGS
@given(depth=depths, shape=st.sampled_from(JSON_SHAPES), field=st.sampled_from(["edit", "edit.size", "line"]))
def test_journal_nesting(fuzz, tmp_path_factory, depth, shape, field):
    """A deep line among good ones: a reported skip naming the line; the good lines load."""
    d = tmp_path_factory.mktemp("j", numbered=True)
    good = (b'{"seq":1,"time":1.0,"kind":"edit","edit":{"op":"size","frame":0,"key":"f0:b0","id":"a1",'
            b'"scope":"box","size":[4.0,2.0,1.5]}}')
    deep = deep_json(depth, shape)
    if field == "edit":
        bad = '{"seq":2,"time":2.0,"kind":"edit","edit":' + deep + "}"
    elif field == "edit.size":
        bad = ('{"seq":2,"time":2.0,"kind":"edit","edit":{"op":"size","frame":0,"key":"f0:b1","id":"b2",'
               '"scope":"box","size":' + deep + "}}")
    else:
        bad = deep
    (d / JOURNAL_NAME).write_bytes(good + b"\n" + bad.encode() + b"\n")

    def load():
        s = LabelStore(d, World(), n_frames=N_FRAMES)
        s.close()
        assert len(s.model.applied) == 1, s.warnings
        if depth > MAX_DEPTH and shape != "in_string":
            assert any(": line 2:" in w and "nested more than" in w for w in s.warnings), s.warnings
        return s.model.applied[0].size

    fuzz("journal", load)


@SETTINGS
@given(depth=depths, shape=st.sampled_from(JSON_SHAPES))
def test_json_line_reader_nesting(fuzz, depth, shape):
    def load():
        try:
            return loads_json(deep_json(depth, shape), "metrics.jsonl", 3)
        except DataError as e:
            assert "metrics.jsonl: line 3:" in str(e), str(e)
            assert depth > MAX_DEPTH and shape != "in_string"
            raise

    fuzz("json lines", load)


def test_the_limit_is_exact():
    assert loads_toml(deep_toml(MAX_DEPTH - 1, "inline"))  # + the top-level table: MAX_DEPTH
    with pytest.raises(DataError, match="nested more than 32 levels"):
        loads_toml(deep_toml(MAX_DEPTH + 1, "inline"), "x.toml")
    assert loads_json(deep_json(MAX_DEPTH, "array")) is not None
    with pytest.raises(DataError, match="x.jsonl: line 2: nested more than"):
        loads_json(deep_json(MAX_DEPTH + 1, "array"), Path("x.jsonl"), 2)
