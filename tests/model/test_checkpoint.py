import pickle

import pytest
import torch

from core.config import Config, Grid, ModelConfig, to_dict
from core.errors import DataError
from core.model import NVRadarNet, bundled_checkpoint, load_checkpoint, save_checkpoint
from core.model.checkpoint import FORMAT

CFG = Config(grid=Grid(size_px=64, extent_m=16.0), model=ModelConfig(width=0.125, input_size=64))


def saved(tmp_path):
    torch.manual_seed(0)
    model = NVRadarNet(CFG.model)
    path = save_checkpoint(tmp_path / "m.pt", model, CFG, step=3)
    return model, path


def test_round_trip_restores_weights_and_config(tmp_path):
    model, path = saved(tmp_path)
    loaded, cfg = load_checkpoint(path)
    assert cfg == CFG
    for (k, a), b in zip(model.state_dict().items(), loaded.state_dict().values()):
        assert torch.equal(a, b), k
    assert not loaded.training


def test_missing_empty_and_foreign_files(tmp_path):
    with pytest.raises(DataError, match="does not exist"):
        load_checkpoint(tmp_path / "nope.pt")
    (tmp_path / "empty.pt").write_bytes(b"")
    with pytest.raises(DataError, match="empty"):
        load_checkpoint(tmp_path / "empty.pt")
    (tmp_path / "text.pt").write_text("hello, I am not a checkpoint\n")
    with pytest.raises(DataError, match="not a radarviz checkpoint or truncated"):
        load_checkpoint(tmp_path / "text.pt")
    torch.save({"weights": torch.zeros(3)}, tmp_path / "other.pt")
    with pytest.raises(DataError, match="format None"):
        load_checkpoint(tmp_path / "other.pt")
    torch.save([1, 2, 3], tmp_path / "list.pt")
    with pytest.raises(DataError, match="not a radarviz checkpoint"):
        load_checkpoint(tmp_path / "list.pt")


def test_pickled_code_is_refused_by_weights_only(tmp_path):
    class Evil:
        def __reduce__(self):
            return (print, ("should not run",))

    with open(tmp_path / "evil.pt", "wb") as f:
        pickle.dump({"format": FORMAT, "x": Evil()}, f)
    with pytest.raises(DataError, match="not a radarviz checkpoint or truncated"):
        load_checkpoint(tmp_path / "evil.pt")


def test_truncated_file(tmp_path):
    _, path = saved(tmp_path)
    data = path.read_bytes()
    (tmp_path / "cut.pt").write_bytes(data[: len(data) // 2])
    with pytest.raises(DataError, match="truncated"):
        load_checkpoint(tmp_path / "cut.pt")


def test_other_architecture_and_bad_config(tmp_path):
    model, path = saved(tmp_path)
    data = torch.load(path, weights_only=True)
    data["config"]["model"]["width"] = 0.25  # weights of width 0.125 under a config of 0.25
    torch.save(data, tmp_path / "wide.pt")
    with pytest.raises(DataError, match="another architecture.*another shape"):
        load_checkpoint(tmp_path / "wide.pt")
    data = torch.load(path, weights_only=True)
    data["state_dict"].pop("stem.0.weight")
    data["state_dict"]["extra.weight"] = torch.zeros(1)
    torch.save(data, tmp_path / "keys.pt")
    with pytest.raises(DataError, match="1 missing.*1 unexpected"):
        load_checkpoint(tmp_path / "keys.pt")
    data = torch.load(path, weights_only=True)
    data["config"]["model"]["widht"] = 1.0
    torch.save(data, tmp_path / "typo.pt")
    with pytest.raises(DataError, match="bad config.*unknown key 'model.widht'"):
        load_checkpoint(tmp_path / "typo.pt")
    data = torch.load(path, weights_only=True)
    data["config"]["grid"]["size_px"] = 72
    data["config"]["model"]["input_size"] = 72
    torch.save(data, tmp_path / "div.pt")
    with pytest.raises(DataError, match="not divisible by 16"):
        load_checkpoint(tmp_path / "div.pt")
    data = torch.load(path, weights_only=True)
    del data["state_dict"]
    torch.save(data, tmp_path / "nosd.pt")
    with pytest.raises(DataError, match="no 'state_dict'"):
        load_checkpoint(tmp_path / "nosd.pt")


def test_config_with_input_size_not_divisible_by_16_is_refused(tmp_path):
    cfg = to_dict(Config())
    cfg["grid"]["size_px"] = 810
    cfg["model"]["input_size"] = 810
    import tomli_w
    (tmp_path / "c.toml").write_text(tomli_w.dumps(cfg))
    with pytest.raises(DataError, match=r"c\.toml: model\.input_size: must be a multiple of 16 .*got 810, "
                                        "not divisible by 16"):
        Config.load(tmp_path / "c.toml")
    cfg["model"]["input_size"] = 800  # the model alone is fine: the grid is what the network cannot take
    (tmp_path / "c.toml").write_text(tomli_w.dumps(cfg))
    with pytest.raises(DataError, match=r"c\.toml: grid\.size_px: must be a multiple of 16 .*got 810"):
        Config.load(tmp_path / "c.toml")


def test_bundled_checkpoint_path():
    p = bundled_checkpoint()
    assert p.name == "demo.pt" and p.parent.name == "models"
    if p.exists():
        model, cfg = load_checkpoint(p)
        assert p.stat().st_size <= 12 * 1024 * 1024
        assert cfg.model.input_size == cfg.grid.size_px


@pytest.mark.parametrize("section, key, value, message", [
    ("grid", "size_px", 0, r"grid\.size_px: must be an integer >= 1 \(got 0\)"),
    ("model", "score_thresholds", [0.5, float("nan"), 0.5], r"model\.score_thresholds: each value must be finite"),
    ("model", "p_occ", float("nan"), r"model\.p_occ: must be finite"),
    ("eval", "free_threshold", 1.5, r"eval\.free_threshold: must be finite and < 1"),
    ("model", "input_size", 48, r"model\.input_size: must equal grid\.size_px = 64 \(got 48\)"),
])
def test_stored_config_out_of_bounds_is_refused_naming_file_and_key(tmp_path, section, key, value, message):
    _, path = saved(tmp_path)
    data = torch.load(path, weights_only=True)
    data["config"][section][key] = value
    torch.save(data, tmp_path / "bad.pt")
    with pytest.raises(DataError, match=rf"^{tmp_path}/bad\.pt: checkpoint holds a bad config: {message}") as e:
        load_checkpoint(tmp_path / "bad.pt")
    assert "\n" not in str(e.value)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), float("-inf")])
def test_non_finite_weights_are_refused(tmp_path, bad):
    _, path = saved(tmp_path)
    data = torch.load(path, weights_only=True)
    data["state_dict"]["block4.1.0.weight"].view(-1)[7] = bad
    torch.save(data, tmp_path / "nan.pt")
    with pytest.raises(DataError, match=r"nan\.pt: checkpoint weights are not finite: block4\.1\.0\.weight has 1 "
                                        r"NaN / inf value of \d+"):
        load_checkpoint(tmp_path / "nan.pt")


def test_state_dict_entry_that_is_no_tensor_and_bad_step(tmp_path):
    _, path = saved(tmp_path)
    data = torch.load(path, weights_only=True)
    data["state_dict"]["stem.0.weight"] = [1.0, 2.0]
    torch.save(data, tmp_path / "list.pt")
    with pytest.raises(DataError, match=r"entry 'stem\.0\.weight' is a list, not a tensor"):
        load_checkpoint(tmp_path / "list.pt")
    data = torch.load(path, weights_only=True)
    data["step"] = -3
    torch.save(data, tmp_path / "step.pt")
    with pytest.raises(DataError, match=r"step\.pt: checkpoint 'step' must be a non-negative integer, got -3"):
        load_checkpoint(tmp_path / "step.pt")


def test_save_is_atomic_and_leaves_no_temp(tmp_path, monkeypatch):
    model, path = saved(tmp_path)
    before = path.read_bytes()

    def failing_save(obj, f, *a, **kw):
        open(f, "wb").write(b"half a checkpoint")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(torch, "save", failing_save)
    with pytest.raises(DataError, match=r"m\.pt: cannot write: No space left on device"):
        save_checkpoint(path, model, CFG, step=4)
    assert path.read_bytes() == before  # the old checkpoint is untouched
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.pt"]  # and no temp file is left


def test_corrupt_magnitudes_and_negative_variance_are_refused(tmp_path):
    _, path = saved(tmp_path)
    data = torch.load(path, weights_only=True)
    data["state_dict"]["stem.0.weight"].view(-1)[0] = 2.6e36  # a flipped exponent bit
    torch.save(data, tmp_path / "big.pt")
    with pytest.raises(DataError, match=r"big\.pt: checkpoint weights are corrupt: stem\.0\.weight holds 2\.6e\+36"):
        load_checkpoint(tmp_path / "big.pt")
    data = torch.load(path, weights_only=True)
    data["state_dict"]["stem.1.running_var"][3] = -0.5  # a flipped sign bit: sqrt of a negative in eval
    torch.save(data, tmp_path / "var.pt")
    with pytest.raises(DataError, match=r"stem\.1\.running_var holds a negative variance"):
        load_checkpoint(tmp_path / "var.pt")
