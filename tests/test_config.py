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
