"""The world statistics (core.bench.world_stats) and the ``radarviz world-stats`` command."""

from __future__ import annotations

import json

import numpy as np
import pytest

from core.bench.world_stats import CATEGORIES, categories, format_stats, world_stats
from core.sources.synthetic import make_sequence
from core.sources.synthetic.radar import CLUTTER, FALSE_ALARM, GHOST
from radarviz.cli import main

SPEC = {"scenario": "urban", "seed": 5, "duration_s": 1.5}


@pytest.fixture(scope="module")
def stats():
    return world_stats([SPEC], stride=3)


def test_categories_partition_every_detection():
    seq = make_sequence(**SPEC)
    c = categories(seq)
    assert len(c) == len(seq.radar) and c.min() >= 0 and c.max() < len(CATEGORIES)
    prov = seq.radar.provenance
    assert np.array_equal(c == 5, prov == GHOST) and np.array_equal(c == 6, prov == FALSE_ALARM)
    assert np.array_equal((c == 3) | (c == 4), prov == CLUTTER)
    assert np.all(seq.radar_oid[c == 4] == -1) and np.all(seq.radar_oid[c == 3] >= 0)


def test_statistics_are_consistent(stats):
    seq = make_sequence(**SPEC)
    rows = {r["category"]: r for r in stats["categories"]}
    assert sum(r["detections"] for r in rows.values()) == len(seq.radar) == stats["detections"]
    assert sum(r["share"] for r in rows.values()) == pytest.approx(1.0)
    assert stats["below_-40_all"] == pytest.approx(float(np.mean(seq.radar.rcs < -40.0)))
    for r in rows.values():
        if r["detections"]:
            assert sum(r["hist"]) == pytest.approx(1.0)
            assert r["rcs_p10"] <= r["rcs_p50"] <= r["rcs_p90"]
    # lowering the cutoff never removes detections, raising it never adds
    for r in stats["cutoffs"]:
        assert r["at_-60"] >= r["at_-40"] >= r["at_-10"]
    per_sweep = sum(r["mean"] * r["sweeps"] for r in stats["per_sweep"])
    assert per_sweep == pytest.approx(len(seq.radar))
    assert stats["ghosts_per_sweep"] * sum(r["sweeps"] for r in stats["per_sweep"]) == pytest.approx(rows["ghost"]["detections"])
    for r in stats["cleanup"]:
        assert r["dropped"] == r["occluded"] + r["range"] + r["low_rcs"] + r["few_scatterers"]
        assert r["dropped"] <= r["labels_within_70m"]
    text = format_stats(stats)
    assert "RCS cutoff" in text and "ghost" in text and "label clean-up" in text


def test_world_stats_command(tmp_path, capsys):
    out = tmp_path / "st.json"
    assert main(["world-stats", "synthetic:highway:seed=2,duration_s=0.6", "--stride", "3", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "RCS by category" in text and "detections per sweep per sensor" in text
    st = json.loads(out.read_text())
    assert st["specs"][0]["scenario"] == "highway" and st["detections"] > 0


@pytest.mark.parametrize("spec,match", [("nuscenes:/nowhere", "not a synthetic source"),
                                        ("synthetic:urban:seed=1,colour=3", "unknown key")])
def test_world_stats_refuses_other_sources(spec, match, capsys):
    assert main(["world-stats", spec]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and match in err[0]
