"""Fuzz the checkpoint reader (core.model.load_checkpoint): truncation, bit flips, wrong types, missing
keys, NaN / inf and huge values in the stored config and weights. Each case ends in a DataError naming
the file, or in a model whose config is valid and whose forward pass on a blank input is finite."""

from __future__ import annotations

import dataclasses
import io
import math
from pathlib import Path

import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from core.config import Config, Grid, ModelConfig, to_dict
from core.errors import DataError
from core.model import NVRadarNet, load_checkpoint, save_checkpoint

READER = "checkpoint"
CFG = Config(grid=Grid(size_px=64, extent_m=16.0), model=ModelConfig(width=0.125, input_size=64))
def _settings(n: int):
    return settings(max_examples=n, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


FUZZ = _settings(25)
CFG_KEYS = [(s, k) for s, t in to_dict(CFG).items() for k in t]


@pytest.fixture(scope="module", autouse=True)
def _one_thread():
    """One torch thread: the tiny model's forward is many times faster than with threads contending."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def _copy(payload: dict) -> dict:
    """A copy whose containers may be changed (tensors shared: clone the one you change)."""
    p = dict(payload)
    p["config"] = {s: dict(t) for s, t in payload["config"].items()}
    p["state_dict"] = dict(payload["state_dict"])
    return p


class _Base(tuple):
    def __repr__(self) -> str:  # hypothesis prints the arguments of a failing case
        return "<base checkpoint>"


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    """(bytes of a small checkpoint with training state, its payload dict, a scratch file path)."""
    d = tmp_path_factory.mktemp("ckpt")
    torch.manual_seed(0)
    path = save_checkpoint(d / "base.pt", NVRadarNet(CFG.model), CFG, step=7)
    return _Base((path.read_bytes(), torch.load(path, weights_only=True), d / "case.pt"))


def _load(path: Path):
    try:
        return load_checkpoint(path)
    except DataError as e:
        assert str(e).startswith(f"{path}: ") and "\n" not in str(e), str(e)  # one line naming the file
        raise


def _check(result) -> None:
    model, cfg = result
    for section in dataclasses.fields(cfg):
        for f in dataclasses.fields(getattr(cfg, section.name)):
            v = getattr(getattr(cfg, section.name), f.name)
            assert all(math.isfinite(x) for x in (v if isinstance(v, tuple) else (v,)) if isinstance(x, float)), f.name
    cfg.validate()
    n = cfg.model.input_size
    with torch.inference_mode():
        out = model(torch.zeros(1, cfg.model.in_channels, n, n))
    assert all(bool(v.isfinite().all()) for v in out.values()), "non-finite forward output"


def _save(payload, path: Path) -> Path:
    buf = io.BytesIO()
    torch.save(payload, buf)
    path.write_bytes(buf.getvalue())
    return path


scalars = st.one_of(st.booleans(), st.integers(-(2**63), 2**63 - 1), st.floats(allow_nan=True, allow_infinity=True),
                    st.text(max_size=6), st.none())
values = st.one_of(scalars, st.lists(scalars, max_size=4), st.dictionaries(st.text(max_size=3), scalars, max_size=2))


@_settings(30)
@given(cut=st.integers(0, 10**9))
def test_truncated(base, fuzz, cut):
    data, _, path = base
    path.write_bytes(data[: cut % len(data)])
    fuzz(READER, lambda: _load(path), _check)


@_settings(40)
@given(flips=st.lists(st.tuples(st.integers(0, 10**9), st.integers(0, 7)), min_size=1, max_size=6))
def test_bit_flips(base, fuzz, flips):
    data, _, path = base
    blob = bytearray(data)
    for i, b in flips:
        blob[i % len(blob)] ^= 1 << b
    path.write_bytes(bytes(blob))
    fuzz(READER, lambda: _load(path), _check)


@FUZZ
@given(where=st.sampled_from(CFG_KEYS), value=values)
def test_stored_config_wrong_types_and_values(base, fuzz, where, value):
    _, payload, path = base
    p = _copy(payload)
    p["config"][where[0]][where[1]] = value
    fuzz(READER, lambda: _load(_save(p, path)), _check)


@FUZZ
@given(drop=st.sampled_from(["format", "config", "state_dict", "step", "config-section", "config-key",
                             "weight"]), pick=st.integers(0, 10**6))
def test_missing_keys(base, fuzz, drop, pick):
    _, payload, path = base
    p = _copy(payload)
    if drop in p:
        del p[drop]
    elif drop == "config-section":
        del p["config"][sorted(p["config"])[pick % len(p["config"])]]
    elif drop == "config-key":
        s, k = CFG_KEYS[pick % len(CFG_KEYS)]
        del p["config"][s][k]
    else:
        del p["state_dict"][sorted(p["state_dict"])[pick % len(p["state_dict"])]]
    kind = fuzz(READER, lambda: _load(_save(p, path)), _check)
    if drop in ("format", "config", "state_dict", "weight"):
        assert kind == "error"


@FUZZ
@given(entry=st.integers(0, 10**6), index=st.integers(0, 10**6),
       bad=st.sampled_from([math.nan, math.inf, -math.inf, 3.4e38, -1e30, 1e7]))
def test_non_finite_and_huge_weights(base, fuzz, entry, index, bad):
    _, payload, path = base
    p = _copy(payload)
    floats = sorted(k for k, v in p["state_dict"].items() if v.is_floating_point() and v.numel())
    k = floats[entry % len(floats)]
    p["state_dict"][k] = p["state_dict"][k].clone()
    p["state_dict"][k].view(-1)[index % p["state_dict"][k].numel()] = bad
    assert fuzz(READER, lambda: _load(_save(p, path)), _check) == "error"


@FUZZ
@given(where=st.sampled_from([w for w in CFG_KEYS if isinstance(to_dict(CFG)[w[0]][w[1]], (float, list))]),
       bad=st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308]))
def test_stored_config_nan_inf_huge(base, fuzz, where, bad):
    _, payload, path = base
    p = _copy(payload)
    v = p["config"][where[0]][where[1]]
    if isinstance(v, list):
        if not v or not isinstance(v[0], float):
            return
        p["config"][where[0]][where[1]] = [bad] + v[1:]
    else:
        p["config"][where[0]][where[1]] = bad
    assert fuzz(READER, lambda: _load(_save(p, path)), _check) == "error"


@FUZZ
@given(entry=st.integers(0, 10**6), value=st.one_of(values, st.just(torch.zeros(3)),
                                                       st.just(torch.zeros(2, 2, dtype=torch.int64)),
                                                       st.just(torch.zeros(1, dtype=torch.complex64))))
def test_state_dict_wrong_types(base, fuzz, entry, value):
    _, payload, path = base
    p = _copy(payload)
    k = sorted(p["state_dict"])[entry % len(p["state_dict"])]
    p["state_dict"][k] = value
    assert fuzz(READER, lambda: _load(_save(p, path)), _check) == "error"
