"""core.memory: the memory estimate of the memory-sized settings, checked before any work starts."""

from __future__ import annotations

import dataclasses

import pytest
import tomli_w

from core import memory
from core.config import Config, Grid, ModelConfig, to_dict
from core.errors import DataError


def _cfg(px: int = 800, **sections) -> Config:
    return Config(grid=Grid(size_px=px), model=ModelConfig(input_size=px), **sections)


def test_estimate_grows_with_every_memory_sized_setting():
    base = _cfg()
    for purpose in memory.PURPOSES:
        t0 = memory.estimate(base, purpose).total
        assert memory.estimate(_cfg(1024), purpose).total > t0
        assert memory.estimate(base.replace(model=dataclasses.replace(base.model, width=2.0)), purpose).total > t0
        fs = dataclasses.replace(base.freespace, subsamples=8, n_rays=1 << 16)
        assert memory.estimate(base.replace(freespace=fs), purpose).total > t0
    t0 = memory.estimate(base, "train").total
    for change in (dict(batch_size=64), dict(workers=16)):
        assert memory.estimate(base.replace(train=dataclasses.replace(base.train, **change)), "train").total > t0
    ev = dataclasses.replace(base.eval, rdm_angles=1 << 16)
    assert memory.estimate(base.replace(eval=ev), "eval").total > memory.estimate(base, "eval").total
    # a crop trains on smaller windows
    assert memory.estimate(base, "train", input_px=400).total < t0


def test_paper_settings_fit_a_small_machine_and_16384_px_does_not():
    for purpose in memory.PURPOSES:
        assert memory.check_memory(_cfg(800), purpose, available=8 * 2**30).total < 8 * 2**30
    with pytest.raises(DataError, match=r"^c\.toml: needs about [\d,.]+ GiB of memory for train "
                                        r"\(grid\.size_px = 16384.*this machine has 64\.0 GiB"):
        memory.check_memory(_cfg(16384), "train", "c.toml", available=64 * 2**30)
    assert memory.machine_memory() > 2**28


def test_train_refuses_a_grid_that_cannot_fit_before_any_frame_is_prepared(tmp_path, capsys, monkeypatch):
    import core.train as train_mod
    from radarviz.cli import main as cli

    def never(*a, **k):
        raise AssertionError("frame preparation started")

    monkeypatch.setattr(train_mod, "_prepared_dataset", never)
    monkeypatch.setattr(train_mod, "TrainModule", never)
    monkeypatch.setattr(memory, "machine_memory", lambda: 16 * 2**30)
    cfg = tmp_path / "big.toml"
    cfg.write_text(tomli_w.dumps(to_dict(_cfg(16384))))
    out = tmp_path / "run"
    rc = cli(["train", "--config", str(cfg), "--out", str(out), "--steps", "1"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1, err
    assert "needs about" in err and "this machine has 16.0 GiB" in err and str(cfg) in err
    assert not out.exists()


def test_serve_refuses_a_session_whose_grid_cannot_fit(tmp_path, capsys, monkeypatch):
    import radarviz.app as app_mod
    from radarviz.cli import main as cli
    from radarviz.session.create import new_session

    def never(*a, **k):
        raise AssertionError("the app was built")

    monkeypatch.setattr(app_mod, "App", never)
    monkeypatch.setattr(memory, "machine_memory", lambda: 16 * 2**30)
    folder = new_session(tmp_path / "s", config={"grid": {"size_px": 16384}, "model": {"input_size": 16384}})
    rc = cli(["serve", "--session", str(folder), "--port", "0"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "needs about" in err and "session.toml" in err, err
