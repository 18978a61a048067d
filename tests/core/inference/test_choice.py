"""Parity records and the choice of the fastest passing setting; the parity accumulator."""

import json

import numpy as np
import pytest

from core.errors import DataError
from core.inference.choice import choose, passes, read_record, record_path, write_record
from core.inference.parity import compare

REF = {"backend": "torch", "precision": "fp32", "latency_ms": 80.0, "vehicle_ap": 0.60, "vehicle_f": 0.70,
       "freespace_iou": 0.80}


def _entry(backend, precision, ms, d_ap=0.0, d_f=0.0, d_iou=0.0):
    return {"backend": backend, "precision": precision, "latency_ms": ms, "vehicle_ap": 0.60 + d_ap,
            "vehicle_f": 0.70 + d_f, "freespace_iou": 0.80 + d_iou}


def test_passes_within_the_tolerance_only():
    assert passes(_entry("openvino", "int8", 20, d_ap=0.009, d_f=-0.009), REF)
    assert not passes(_entry("openvino", "int8", 20, d_f=-0.011), REF)
    assert not passes(_entry("openvino", "int8", 20, d_iou=0.02), REF)
    nan_ref = dict(REF, vehicle_ap=float("nan"))
    assert passes(dict(_entry("torch", "int8", 20), vehicle_ap=None), nan_ref)  # no vehicles in either
    assert not passes(dict(_entry("torch", "int8", 20), vehicle_ap=None), REF)


def test_record_round_trip_and_choice(tmp_path):
    entries = [REF, _entry("torch", "int8", 30), _entry("openvino", "int8", 20, d_ap=-0.05),
               _entry("openvino", "bf16", 25)]
    p = write_record(tmp_path / "demo.parity.json", "models/demo.pt", entries)
    rec = read_record(p)
    assert [e["passes"] for e in rec["entries"]] == [True, True, False, True]
    assert rec["entries"][2]["d_vehicle_ap"] == pytest.approx(-0.05)
    everything = [("torch", "fp32"), ("torch", "int8"), ("openvino", "bf16"), ("openvino", "int8")]
    b, prec, why = choose(rec, everything)
    assert (b, prec) == ("openvino", "bf16") and "fastest passing parity" in why  # int8 failed parity
    assert choose(rec, [("torch", "fp32"), ("torch", "int8")])[:2] == ("torch", "int8")  # no OpenVINO here
    assert choose(None, everything)[:2] == ("torch", "fp32")
    assert record_path("models/demo.pt").name == "demo.parity.json"
    with pytest.raises(DataError, match="torch fp32 run as its reference"):
        write_record(tmp_path / "x.json", "m.pt", entries[1:])


def test_bad_records(tmp_path):
    assert read_record(tmp_path / "missing.json") is None
    p = tmp_path / "r.json"
    p.write_text("{not json")
    with pytest.raises(DataError, match="r.json: cannot read parity record"):
        read_record(p)
    p.write_text(json.dumps({"format": "radarviz-parity/1", "entries": [{"backend": "torch"}]}))
    with pytest.raises(DataError, match="lacks backend / precision / passes"):
        read_record(p)
    p.write_text(json.dumps({"format": "other"}))
    with pytest.raises(DataError, match="not a radarviz-parity/1 record"):
        read_record(p)


def test_parity_numbers():
    rng = np.random.default_rng(0)
    ref = {"cls": rng.normal(0, 1, (1, 4, 8, 8)).astype(np.float32), "reg": rng.normal(0, 1, (1, 6, 8, 8)).astype(np.float32),
           "occ": rng.normal(0, 1, (1, 2, 16, 16)).astype(np.float32)}
    got = {k: v.copy() for k, v in ref.items()}
    got["reg"][0, 2, 3, 4] += 0.5
    r = compare([ref, ref], [ref, got])
    assert r["n_frames"] == 2 and r["heads"]["cls"]["max_abs"] == 0.0 and r["cls_prob_max_abs"] == 0.0
    assert r["heads"]["reg"]["max_abs"] == pytest.approx(0.5, abs=1e-6)
    assert r["heads"]["reg"]["rel"] == pytest.approx(0.5 / np.abs(ref["reg"]).max(), rel=1e-5)
    assert r["heads"]["reg"]["mean_abs"] == pytest.approx(0.5 / (2 * ref["reg"].size), rel=1e-5)


def test_a_record_for_other_weights_is_not_trusted(tmp_path):
    from core.inference.choice import record_for

    ckpt = tmp_path / "m.pt"
    ckpt.write_bytes(b"weights one")
    assert record_for(ckpt) == (None, "no parity record for this checkpoint")
    write_record(record_path(ckpt), str(ckpt), [REF, _entry("torch", "int8", 30)])
    rec, why = record_for(ckpt)
    assert rec is not None and why == ""
    ckpt.write_bytes(b"weights two")  # retrained: same name, other weights
    rec, why = record_for(ckpt)
    assert rec is None and "measured on other weights" in why
