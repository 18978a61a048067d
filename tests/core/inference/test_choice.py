"""Parity records and the choice of the fastest passing setting; the parity accumulator."""

import json

import numpy as np
import pytest

from core.errors import DataError
from core.inference.choice import choose, choose_here, passes, read_record, record_path, write_record
from core.inference.machine import CpuInfo
from core.inference.parity import compare

AMX = CpuInfo("AMX CPU", frozenset({"avx512f", "avx512bw", "avx512_vnni", "avx512_bf16", "amx_bf16", "amx_int8"}))
AVX512 = CpuInfo("AVX-512 CPU", frozenset({"avx2", "avx512f", "avx512bw"}))  # no bf16, no VNNI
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
    from core.inference.machine import cpu_info

    assert rec["cpu"] == cpu_info().model and rec["cpu_flags"] == sorted(cpu_info().flags)  # where it was measured
    everything = [("torch", "fp32"), ("torch", "int8"), ("openvino", "bf16"), ("openvino", "int8")]
    b, prec, why = choose(rec, everything, cpu=AMX, cuda=False)
    assert (b, prec) == ("openvino", "bf16") and "fastest passing parity" in why  # int8 failed parity
    assert choose(rec, [("torch", "fp32"), ("torch", "int8")], cpu=AMX, cuda=False)[:2] == ("torch", "int8")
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


def test_emulated_precisions_are_listed_but_never_chosen(tmp_path):
    entries = [REF, _entry("torch", "int8", 30), _entry("openvino", "bf16", 25), _entry("openvino", "fp32", 70)]
    rec = read_record(write_record(tmp_path / "r.json", "m.pt", entries))
    everything = [("torch", "fp32"), ("torch", "int8"), ("openvino", "bf16"), ("openvino", "fp32")]
    b, p, why = choose(rec, everything, cpu=AVX512, cuda=False)  # the record's (other machine's) latencies
    assert (b, p) == ("openvino", "fp32")
    assert "listed, not chosen: torch int8 (no VNNI / AMX" in why and "openvino bf16 (no AVX512_BF16 / AMX" in why
    b, p, why = choose(rec, everything, timings={("torch", "fp32"): 40.0, ("openvino", "fp32"): 55.0,
                                                 ("openvino", "bf16"): 1.0}, cpu=AVX512, cuda=False)
    assert (b, p) == ("torch", "fp32")  # bf16's 1 ms is ignored: it is emulated here
    assert why.startswith("fastest of 2 passing settings timed on this CPU (the most exact within 15% of the fastest): torch fp32 40 ms, openvino fp32 55 ms")
    b, p, why = choose(rec, everything, timings={("torch", "fp32"): 40.0, ("openvino", "fp32"): 55.0,
                                                 ("openvino", "bf16"): 20.0, ("torch", "int8"): 30.0},
                       cpu=AMX, cuda=False)
    assert (b, p) == ("openvino", "bf16") and "fastest of 4" in why and "not chosen" not in why
    gpu = choose(rec, [("torch", "fp32"), ("torch", "bf16")], cpu=AVX512, cuda=True)
    assert gpu[0:2] == ("torch", "fp32")  # torch bf16 is not in this record: nothing else to run
    assert "no passing setting could be timed" in choose(rec, everything, timings={}, cpu=AVX512, cuda=False)[2]


def test_choose_here_times_the_native_candidates_once_per_machine(tmp_path):
    ckpt = tmp_path / "m.pt"
    ckpt.write_bytes(b"weights")
    entries = [REF, _entry("torch", "int8", 30), _entry("openvino", "bf16", 25), _entry("openvino", "fp32", 70),
               _entry("openvino", "int8", 10, d_ap=-0.2)]
    write_record(record_path(ckpt), str(ckpt), entries)
    everything = [("torch", "fp32"), ("torch", "int8"), ("openvino", "bf16"), ("openvino", "fp32"), ("openvino", "int8")]
    calls = []

    def timer(b, p):
        calls.append((b, p))
        if (b, p) == ("openvino", "fp32"):
            raise RuntimeError("no such device")
        return {("torch", "fp32"): 60.0, ("torch", "int8"): 35.0, ("openvino", "bf16"): 90.0}[(b, p)]

    kw = dict(timer=timer, directory=tmp_path / "cache", cuda=False, versions={"torch": "9.9"})
    b, p, why = choose_here(ckpt, everything, cpu=AMX, **kw)
    assert (b, p) == ("torch", "int8") and "could not run here: openvino fp32 (RuntimeError: no such device)" in why
    assert sorted(calls) == [("openvino", "bf16"), ("openvino", "fp32"), ("torch", "fp32"), ("torch", "int8")]
    calls.clear()
    assert choose_here(ckpt, everything, cpu=AMX, **kw)[:2] == ("torch", "int8")
    assert calls == [("openvino", "fp32")]  # the others come from the cache; the failed one is tried again
    calls.clear()
    b, p, why = choose_here(ckpt, everything, cpu=AVX512, **kw)  # another CPU: its own cache entry
    assert (b, p) == ("torch", "fp32") and sorted(calls) == [("openvino", "fp32"), ("torch", "fp32")]
    assert "no passing setting" not in why and "listed, not chosen" in why
    calls.clear()
    b, p, why = choose_here(ckpt, [("torch", "fp32"), ("torch", "int8")], cpu=AVX512, **kw)
    assert (b, p) == ("torch", "fp32") and calls == [] and why.startswith("the only passing setting")
    ckpt.write_bytes(b"other weights")
    assert choose_here(ckpt, everything, cpu=AMX, **kw) == ("torch", "fp32",
                                                          "m.parity.json was measured on other weights")


def test_choose_here_without_measuring_runs_nothing_and_says_the_order_is_the_records(tmp_path):
    ckpt = tmp_path / "m.pt"
    ckpt.write_bytes(b"weights")
    write_record(record_path(ckpt), str(ckpt), [REF, _entry("openvino", "fp32", 70), _entry("torch", "int8", 30)])
    offered = [("torch", "fp32"), ("openvino", "fp32"), ("torch", "int8")]
    calls = []

    def timer(b, p):
        calls.append((b, p))
        return {("torch", "fp32"): 40.0, ("openvino", "fp32"): 55.0}[(b, p)]

    kw = dict(timer=timer, directory=tmp_path / "cache", cuda=False, versions={"torch": "9.9"}, cpu=AVX512)
    b, p, why = choose_here(ckpt, offered, measure=False, **kw)  # the app's start: never waits for a timing
    assert calls == [] and (b, p) == ("openvino", "fp32")  # the record's faster native setting (70 ms vs REF)
    assert why.startswith("not timed on this CPU yet") and "listed, not chosen: torch int8" in why
    assert choose_here(ckpt, offered, **kw)[:2] == ("torch", "fp32")  # timed here: torch fp32 is faster
    assert len(calls) == 2
    b, p, why = choose_here(ckpt, offered, measure=False, **kw)  # from the cache now, nothing runs again
    assert len(calls) == 2 and (b, p) == ("torch", "fp32") and why.startswith("fastest of 2 passing settings")


def test_pick_with_margin_keeps_the_more_exact_setting_within_noise():
    from core.inference.choice import MARGIN, pick_with_margin

    ms = {("torch", "fp32"): 50.0, ("openvino", "fp32"): 47.0, ("openvino", "int8"): 45.0}
    assert pick_with_margin(ms) == ("torch", "fp32")  # all within 15 %: the most exact wins
    for noise in (0.97, 1.0, 1.03):  # a few per cent of noise on any of them cannot flip it
        assert pick_with_margin({k: v * (noise if k[1] == "int8" else 1.0) for k, v in ms.items()}) == ("torch", "fp32")
    ms[("openvino", "int8")] = 47.0 / (1 + MARGIN) - 1.0  # beyond the margin of every other
    assert pick_with_margin(ms) == ("openvino", "int8")  # clearly faster: it wins


def test_the_default_is_decided_once_and_kept_until_the_user_picks_another(tmp_path):
    """default_for: decided from the timings once (then never timed again, whatever the timings would
    say now), kept per CPU, re-decided when the parity record changes, and the user's pick wins."""
    from core.inference.choice import default_for, keep_default

    ckpt = tmp_path / "m.pt"
    ckpt.write_bytes(b"weights")
    write_record(record_path(ckpt), str(ckpt), [REF, _entry("openvino", "fp32", 70), _entry("torch", "int8", 30)])
    offered = [("torch", "fp32"), ("openvino", "fp32"), ("torch", "int8")]
    speed = {("torch", "fp32"): 40.0, ("openvino", "fp32"): 30.0}
    calls = []

    def timer(b, p):
        calls.append((b, p))
        return speed[(b, p)]

    kw = dict(timer=timer, directory=tmp_path / "cache", cuda=False, versions={"torch": "9.9"}, cpu=AVX512,
              offered=offered)
    b, p, why = default_for(ckpt, measure=False, **kw)  # not decided yet: the record's guess, not kept
    assert why.startswith("not timed on this CPU yet") and calls == []
    assert default_for(ckpt, **kw)[:2] == ("openvino", "fp32") and len(calls) == 2
    speed[("torch", "fp32")] = 20.0  # noise or load: the timings would now say otherwise
    for measure in (False, True):
        b, p, why = default_for(ckpt, measure=measure, **kw)
        assert (b, p) == ("openvino", "fp32") and why.startswith("decided on this machine") and len(calls) == 2
    keep_default(ckpt, "torch", "fp32", directory=tmp_path / "cache", cpu=AVX512, versions={"torch": "9.9"})
    b, p, why = default_for(ckpt, **kw)
    assert (b, p) == ("torch", "fp32") and why.startswith("picked here") and len(calls) == 2
    kw["cpu"] = AMX  # another machine decides for itself
    assert default_for(ckpt, **kw)[:2] != ("x", "y") and len(calls) > 2
