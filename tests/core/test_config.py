import pytest

from core.config import Config, Grid, ModelConfig
from core.errors import DataError


def test_toml_round_trip(tmp_path):
    c = Config(grid=Grid(size_px=256, extent_m=32.0), model=ModelConfig(input_size=256, width=0.25))
    p = tmp_path / "c.toml"
    c.save(p)
    assert Config.load(p) == c


def test_unknown_key_names_file_and_key(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[grid]\nsize_pix = 800\n")
    with pytest.raises(DataError, match=r"bad\.toml.*grid\.size_pix"):
        Config.load(p)


def test_wrong_type_names_key(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[accum]\nwindow_s = 'half'\n")
    with pytest.raises(DataError, match=r"accum\.window_s"):
        Config.load(p)


def test_grid_not_divisible_by_16_refused(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[grid]\nsize_px = 810\n[model]\ninput_size = 810\n")
    with pytest.raises(DataError, match="divisible by 16"):
        Config.load(p)


def test_grid_pixel_centres():
    g = Grid()
    assert g.res == 0.25
    x, y = g.rc_to_xy(0, 0)
    assert (x, y) == (-100 + 0.125, 100 - 0.125)
    r, c = g.xy_to_rc(x, y)
    assert (r, c) == (0.5, 0.5)


# --------------------------------------------------------------------------- bounds of every field

import dataclasses  # noqa: E402
import math  # noqa: E402

from core.config import (  # noqa: E402
    AccumConfig,
    EvalConfig,
    FeatureNorm,
    FieldError,
    FreespaceConfig,
    LabelConfig,
    TrainConfig,
    from_dict,
    to_dict,
)

SECTIONS = [Grid, FeatureNorm, AccumConfig, LabelConfig, FreespaceConfig, ModelConfig, TrainConfig, EvalConfig]


@pytest.mark.parametrize("text, message", [
    ("[grid]\nsize_px = -16\n", r"c\.toml: grid\.size_px: must be an integer >= 1 \(got -16\)"),
    ("[grid]\nsize_px = 0\n", r"c\.toml: grid\.size_px: must be an integer >= 1 \(got 0\)"),
    ("[train]\nlr = nan\n", r"c\.toml: train\.lr: must be finite and in \(0, 10\] \(got nan\)"),
    ("[train]\nbatch_size = 0\n", r"c\.toml: train\.batch_size: must be an integer >= 1 \(got 0\)"),
    ("[train]\nlog_every = 0\n", r"c\.toml: train\.log_every: must be an integer >= 1 \(got 0\)"),
    ("[train]\nckpt_every = 0\n", r"c\.toml: train\.ckpt_every: must be an integer >= 1 \(got 0\)"),
    ("[model]\nwidth = nan\n", r"c\.toml: model\.width: must be finite and in \(0, 16\] \(got nan\)"),
    ("[model]\nwidth = -1.0\n", r"c\.toml: model\.width: must be finite and > 0 \(got -1\.0\)"),
    ("[grid]\nextent_m = nan\n", r"c\.toml: grid\.extent_m: must be finite and in \(0, 100000\] \(got nan\)"),
    ("[accum]\nwindow_s = -1.0\n", r"c\.toml: accum\.window_s: must be finite and > 0 \(got -1\.0\)"),
    ("[model]\nscore_thresholds = [0.5, inf, 0.5]\n", r"c\.toml: model\.score_thresholds: each value must be finite"),
    ("[model]\np_occ = 1.0\n", r"c\.toml: model\.p_occ: must be finite and < 1 \(got 1\.0\)"),
    ("[eval]\nrange_bins_m = [0.0, 40.0, 10.0]\n", r"c\.toml: eval\.range_bins_m: values must be strictly increasing"),
    ("[norm]\nrcs = [5.0, -5.0]\n", r"c\.toml: norm\.rcs: values must be strictly increasing .*min < max"),
    ("[train]\nscenarios = []\n", r"c\.toml: train\.scenarios: needs at least 1 value"),
    ("[grid]\nsize_px = 4096000\n", r"c\.toml: grid\.size_px: must be an integer <= 16384"),
    ("[freespace]\nobstacle_max_height_m = 0.1\n", r"c\.toml: freespace\.obstacle_max_height_m: must be greater"),
])
def test_out_of_bounds_value_names_file_and_key_in_one_line(tmp_path, text, message):
    p = tmp_path / "c.toml"
    p.write_text(text)
    with pytest.raises(DataError, match=message) as e:
        Config.load(p)
    assert "\n" not in str(e.value)


def test_section_built_on_its_own_names_the_dotted_key():
    with pytest.raises(FieldError, match=r"^accum\.window_s: must be finite and > 0 \(got -1\.0\)$"):
        AccumConfig(window_s=-1.0)
    with pytest.raises(DataError, match=r"^train\.lr: must be finite"):
        dataclasses.replace(TrainConfig(), lr=math.inf)
    with pytest.raises(DataError, match=r"^model\.width: expected a number, got 'wide'"):
        ModelConfig(width="wide")
    with pytest.raises(DataError, match=r"^grid: expected a Grid section"):
        Config(grid={"size_px": 64})


def test_prefix_of_an_embedded_config_is_kept():
    with pytest.raises(DataError, match=r"^s\.toml: config\.accum\.window_s: must be finite and > 0"):
        from_dict(Config, {"accum": {"window_s": 0.0}}, where="s.toml", prefix="config.")


def test_numpy_scalars_become_python_numbers_and_save():
    np = pytest.importorskip("numpy")
    g = Grid(size_px=np.int64(64), extent_m=np.float32(16.0))
    assert type(g.size_px) is int and type(g.extent_m) is float and g == Grid(size_px=64, extent_m=16.0)
    assert to_dict(Config(grid=g, model=ModelConfig(input_size=64)))["grid"] == {"size_px": 64, "extent_m": 16.0}


def test_defaults_pass_and_every_float_field_refuses_nan_and_inf():
    """Every float of every section (scalars and tuple elements) refuses NaN and +-inf, naming the key."""
    Config().validate()
    for cls in SECTIONS:
        default = cls()
        for f in dataclasses.fields(cls):
            v = getattr(default, f.name)
            for bad in (math.nan, math.inf, -math.inf):
                if isinstance(v, float):
                    new = bad
                elif isinstance(v, tuple) and v and isinstance(v[0], float):
                    new = (bad,) + v[1:]
                else:
                    continue
                with pytest.raises(FieldError, match=rf"^{cls.SECTION}\.{f.name}: .*finite"):
                    dataclasses.replace(default, **{f.name: new})


def test_every_integer_field_has_a_lower_bound():
    """No int field takes -1 (counts, sizes, intervals and seeds are never negative)."""
    for cls in SECTIONS:
        default = cls()
        for f in dataclasses.fields(cls):
            v = getattr(default, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, tuple)):
                continue
            if isinstance(v, tuple) and not (v and isinstance(v[0], int)):
                continue
            new = -1 if isinstance(v, int) else (-1,) + v[1:]
            with pytest.raises(FieldError, match=rf"^{cls.SECTION}\.{f.name}: "):
                dataclasses.replace(default, **{f.name: new})


def test_round_trip_of_every_default_and_load_of_huge_values(tmp_path):
    p = tmp_path / "c.toml"
    Config().save(p)
    assert Config.load(p) == Config()
    p.write_text("[train]\nsteps = 9223372036854775807\n")
    with pytest.raises(DataError, match=r"train\.steps: must be an integer <= 1000000000"):
        Config.load(p)


def test_old_threshold_keys_are_read_with_a_warning(tmp_path):
    """One field per threshold: eval.rdm_p_occ / eval.occ_split of older files become model.p_occ /
    model.free_split (where those are absent), with an OldFormatWarning naming the file and both keys."""
    import warnings as _w

    from core.errors import OldFormatWarning

    p = tmp_path / "old.toml"
    p.write_text("[eval]\nrdm_p_occ = 0.6\nocc_split = [0.3, 0.7]\n")
    with pytest.warns(OldFormatWarning, match=r"old.toml: eval.rdm_p_occ is now model.p_occ"):
        cfg = Config.load(p)
    assert cfg.model.p_occ == 0.6 and cfg.model.free_split == (0.3, 0.7)
    p.write_text("[model]\np_occ = 0.4\n[eval]\nrdm_p_occ = 0.6\n")
    with pytest.warns(OldFormatWarning, match="ignored: model.p_occ = 0.4 is given too"):
        assert Config.load(p).model.p_occ == 0.4
    p.write_text("[model]\np_occ = 0.4\n")
    with _w.catch_warnings():
        _w.simplefilter("error")
        assert Config.load(p).model.p_occ == 0.4
    assert not hasattr(Config().eval, "rdm_p_occ") and not hasattr(Config().eval, "occ_split")
