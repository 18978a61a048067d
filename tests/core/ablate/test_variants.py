import dataclasses

import pytest

from core.ablate.variants import BASELINE, VARIANTS, parse_variants, resized_px, variant_names
from core.config import Config, Grid, ModelConfig, to_dict
from core.errors import DataError

BASE = Config(grid=Grid(size_px=400, extent_m=50.0), model=ModelConfig(width=0.25, input_size=400))

# variant -> the (section, field) values it must set; every other field stays the baseline's
EXPECTED = {
    "no_rcs_cut": {("accum", "rcs_min_dbsm"): -200.0},
    "rcs_cut_-20": {("accum", "rcs_min_dbsm"): -20.0},
    "no_cleanup": {("labels", "min_radar_points"): 0},
    "cleanup_8": {("labels", "min_radar_points"): 8},
    "dense_positives": {("train", "positives"): "dense", ("model", "peak_kernel"): 3},
    "fixed_weights": {("train", "task_weighting"): "fixed"},
    "printed_weighting": {("train", "task_weighting"): "paper"},
    "window_0.25": {("accum", "window_s"): 0.25, ("norm", "age"): [0.0, 0.25]},
    "window_1.0": {("accum", "window_s"): 1.0, ("norm", "age"): [0.0, 1.0]},
    "raw_doppler": {("accum", "doppler"): "raw"},
    "input_1024": {("grid", "size_px"): 512, ("model", "input_size"): 512},
}


def _changes(cfg: Config) -> dict:
    a, b = to_dict(BASE), to_dict(cfg)
    return {(s, k): b[s][k] for s in a for k in a[s] if a[s][k] != b[s][k]}


def test_the_issue_names_every_variant_and_each_has_a_description():
    assert set(variant_names()) == set(EXPECTED)
    assert all(len(VARIANTS[n].description) > 20 for n in VARIANTS)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_each_variant_changes_exactly_its_fields(name):
    assert _changes(VARIANTS[name].apply(BASE)) == EXPECTED[name]


def test_baseline_is_the_config_itself_and_the_paper_defaults_are_unchanged():
    assert VARIANTS[BASELINE].apply(BASE) == BASE
    assert (BASE.accum.rcs_min_dbsm, BASE.labels.min_radar_points, BASE.accum.window_s) == (-40.0, 4, 0.5)
    assert (BASE.train.positives, BASE.model.peak_kernel, BASE.train.task_weighting) == ("single", 1, "uncertainty")


def test_input_1024_keeps_the_metric_area_and_scales_the_crop():
    v = VARIANTS["input_1024"]
    cfg = v.apply(Config())
    assert cfg.grid.size_px == 1024 and cfg.grid.extent_m == Config().grid.extent_m
    assert resized_px(400, v.crop_scale) == 512 and resized_px(160, v.crop_scale) == 208
    assert resized_px(5, 1.0) == 16


def test_parse_variants_puts_the_baseline_first_and_rejects_unknown_names():
    assert parse_variants(None) == [BASELINE] + variant_names()
    assert parse_variants("raw_doppler, cleanup_8,raw_doppler,baseline") == [BASELINE, "raw_doppler", "cleanup_8"]
    with pytest.raises(DataError, match="unknown variant 'nope'.*no_rcs_cut"):
        parse_variants("cleanup_8,nope")


def test_a_variant_that_breaks_the_config_is_a_data_error():
    bad = dataclasses.replace(VARIANTS["input_1024"], change=lambda c: c.replace(
        grid=dataclasses.replace(c.grid, size_px=408)))
    with pytest.raises(DataError, match="grid.size_px"):
        bad.apply(BASE)
