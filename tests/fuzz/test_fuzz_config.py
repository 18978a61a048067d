"""Fuzz the config TOML reader (core.config.Config.load): truncation, bit flips, wrong types, missing
keys, NaN / inf and huge values. Each case ends in a DataError naming the file, or in a Config that
passes validation with every float finite."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from core.config import Config, to_dict
from core.errors import DataError

READER = "config toml"
BASE = to_dict(Config())
TEXT = tomli_w.dumps(BASE).encode()
KEYS = [(sec, key) for sec, table in BASE.items() for key in table]
FLOAT_KEYS = [(s, k) for s, k in KEYS if isinstance(BASE[s][k], float)
              or (isinstance(BASE[s][k], list) and BASE[s][k] and isinstance(BASE[s][k][0], float))]
INT_KEYS = [(s, k) for s, k in KEYS if isinstance(BASE[s][k], int) and not isinstance(BASE[s][k], bool)]
FUZZ = settings(max_examples=120, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

scalars = st.one_of(st.booleans(), st.integers(-(2**63), 2**63 - 1), st.floats(allow_nan=True, allow_infinity=True),
                    st.text(max_size=8))
values = st.one_of(scalars, st.lists(scalars, max_size=5), st.dictionaries(st.text(max_size=4), scalars, max_size=3))


def _path(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("cfg") / "c.toml"


def _load(path: Path):
    """Config.load, checking what each outcome must satisfy on top of the fuzz fixture's checks."""
    try:
        cfg = Config.load(path)
    except DataError as e:
        assert str(e).startswith(f"{path}: ") and "\n" not in str(e), str(e)  # one line naming the file
        raise
    cfg.validate()
    return cfg


def _write(path: Path, doc: dict) -> Path:
    path.write_text(tomli_w.dumps(doc))
    return path


def _with(section: str, key: str, value) -> dict:
    doc = {s: dict(t) for s, t in BASE.items()}
    doc[section][key] = value
    return doc


@FUZZ
@given(cut=st.integers(0, len(TEXT)))
def test_truncated(tmp_path_factory, fuzz, cut):
    p = _path(tmp_path_factory)
    p.write_bytes(TEXT[:cut])
    fuzz(READER, lambda: _load(p))


@FUZZ
@given(flips=st.lists(st.tuples(st.integers(0, len(TEXT) - 1), st.integers(0, 7)), min_size=1, max_size=4))
def test_bit_flips(tmp_path_factory, fuzz, flips):
    data = bytearray(TEXT)
    for i, b in flips:
        data[i] ^= 1 << b
    p = _path(tmp_path_factory)
    p.write_bytes(bytes(data))
    fuzz(READER, lambda: _load(p))


@FUZZ
@given(where=st.sampled_from(KEYS), value=values)
def test_wrong_types_and_values(tmp_path_factory, fuzz, where, value):
    p = _write(_path(tmp_path_factory), _with(*where, value))
    fuzz(READER, lambda: _load(p))


@FUZZ
@given(drop=st.lists(st.sampled_from(KEYS + [(s, None) for s in BASE]), max_size=12))
def test_missing_keys_take_defaults(tmp_path_factory, fuzz, drop):
    doc = {s: dict(t) for s, t in BASE.items()}
    for s, k in drop:
        if k is None:
            doc.pop(s, None)
        elif s in doc:
            doc[s].pop(k, None)
    p = _write(_path(tmp_path_factory), doc)
    got = []
    assert fuzz(READER, lambda: got.append(_load(p)) or got[-1]) == "data"  # every field has a default
    assert got == [Config()]


@FUZZ
@given(where=st.sampled_from(FLOAT_KEYS), bad=st.sampled_from([math.nan, math.inf, -math.inf]))
def test_nan_and_inf_are_refused(tmp_path_factory, fuzz, where, bad):
    s, k = where
    v = BASE[s][k]
    p = _write(_path(tmp_path_factory), _with(s, k, [bad] + v[1:] if isinstance(v, list) else bad))

    def load():
        try:
            return _load(p)
        except DataError as e:
            assert f"{s}.{k}: " in str(e), str(e)  # the key is named
            raise
    assert fuzz(READER, load) == "error"


@FUZZ
@given(where=st.sampled_from(INT_KEYS + FLOAT_KEYS),
       huge=st.sampled_from([2**31, 2**53 + 1, 2**63 - 1, -(2**63), 1e308, -1e308, 1e19, 3.4e38]))
def test_huge_values(tmp_path_factory, fuzz, where, huge):
    s, k = where
    v = BASE[s][k]
    if isinstance(v, float) or (isinstance(v, list) and isinstance(v[0], float)):
        huge = float(huge)
    elif isinstance(huge, float):
        huge = int(huge) if abs(huge) < 2**63 else 2**63 - 1
    p = _write(_path(tmp_path_factory), _with(s, k, [huge] + v[1:] if isinstance(v, list) else huge))
    def check(cfg):  # accepted: then every float is finite (the fixture walks the dataclasses too)
        assert all(math.isfinite(x) for f in dataclasses.fields(cfg) for x in _floats(getattr(cfg, f.name)))
    fuzz(READER, lambda: _load(p), check)


def _floats(section):
    for f in dataclasses.fields(section):
        v = getattr(section, f.name)
        yield from (x for x in (v if isinstance(v, tuple) else (v,)) if isinstance(x, float))
