"""This CPU's identity and native precisions, and the per-user cache of timings measured here."""

import json

import pytest

from core.inference.machine import CpuInfo, cpu_info, not_native, speed_key, timings_here

SKYLAKE = """processor\t: 0
model name\t: Intel(R) Xeon(R) Processor @ 2.00GHz
flags\t\t: fpu sse2 avx avx2 fma avx512f avx512dq avx512bw avx512vl
processor\t: 1
model name\t: Intel(R) Xeon(R) Processor @ 2.00GHz
flags\t\t: fpu sse2 avx avx2 fma avx512f avx512dq avx512bw avx512vl
"""
SAPPHIRE = "model name\t: Intel(R) Xeon(R) Platinum 8480+\nflags\t: avx2 avx512f avx512bw avx512_vnni avx512_bf16 amx_tile amx_bf16 amx_int8\n"


def test_cpu_info_reads_the_name_and_the_flags_that_matter():
    cpu = cpu_info(SKYLAKE)
    assert cpu.model == "Intel(R) Xeon(R) Processor @ 2.00GHz" and cpu.known
    assert cpu.flags == {"avx2", "avx512f", "avx512bw"}
    assert cpu.label() == "Intel(R) Xeon(R) Processor @ 2.00GHz (avx2 avx512bw avx512f; no native bf16 / int8)"
    amx = cpu_info(SAPPHIRE)
    assert {"amx_bf16", "amx_int8", "avx512_vnni"} <= amx.flags and "no native" not in amx.label()
    assert not cpu_info("").known


def test_not_native():
    sky, amx = cpu_info(SKYLAKE), cpu_info(SAPPHIRE)
    assert not_native("openvino", "fp32", sky) is None
    assert "bf16 is emulated" in (not_native("openvino", "bf16", sky) or "")
    assert "no VNNI / AMX" in (not_native("torch", "int8", sky) or "")
    assert not_native("torch", "int8", amx) is None and not_native("openvino", "bf16", amx) is None
    assert not_native("torch", "bf16", sky, cuda=True) is None  # on the GPU
    assert not_native("openvino", "bf16", sky, cuda=True) is not None  # OpenVINO here runs on the CPU
    assert not_native("torch", "bf16", CpuInfo("?", frozenset(), known=False)) is None  # unknown: timing decides
    vnni_only = CpuInfo("Cascade Lake", frozenset({"avx512f", "avx512_vnni"}))
    assert not_native("torch", "int8", vnni_only) is None and not_native("torch", "bf16", vnni_only) is not None


def test_speed_key_changes_with_weights_cpu_and_versions():
    sky, amx = cpu_info(SKYLAKE), cpu_info(SAPPHIRE)
    k = speed_key("ab" * 32, sky, {"torch": "2.13"})
    assert k == speed_key("ab" * 32, sky, {"torch": "2.13"})
    assert len({k, speed_key("cd" * 32, sky, {"torch": "2.13"}), speed_key("ab" * 32, amx, {"torch": "2.13"}),
                speed_key("ab" * 32, sky, {"torch": "2.14"})}) == 4


def test_timings_are_cached_and_a_bad_cache_is_measured_again(tmp_path):
    sky = cpu_info(SKYLAKE)
    calls = []

    def timer(b, p):
        calls.append((b, p))
        return {"fp32": 60.0, "int8": 30.0}[p]

    kw = dict(timer=timer, cpu=sky, directory=tmp_path, versions={"torch": "1"})
    ms, failed = timings_here("m.pt", "ab" * 32, [("torch", "fp32")], **kw)
    assert ms == {("torch", "fp32"): 60.0} and failed == {} and calls == [("torch", "fp32")]
    (f,) = (tmp_path / "speed").iterdir()
    data = json.loads(f.read_text())
    assert data["format"] == "radarviz-speed/1" and data["cpu"] == sky.model and data["ms"] == {"torch fp32": 60.0}
    ms, _ = timings_here("m.pt", "ab" * 32, [("torch", "fp32"), ("torch", "int8")], **kw)
    assert ms == {("torch", "fp32"): 60.0, ("torch", "int8"): 30.0} and calls[1:] == [("torch", "int8")]
    assert json.loads(f.read_text())["ms"] == {"torch fp32": 60.0, "torch int8": 30.0}  # merged, not replaced
    f.write_text("{broken")
    calls.clear()
    ms, _ = timings_here("m.pt", "ab" * 32, [("torch", "fp32")], **kw)
    assert ms == {("torch", "fp32"): 60.0} and calls == [("torch", "fp32")]


def test_measure_forward_times_the_checkpoint_and_stops_a_slow_setting_early(tmp_path, model, monkeypatch):
    import core.inference as ci
    import core.inference.machine as machine
    from core.model import save_checkpoint
    from tests.core.inference.conftest import CFG

    ckpt = tmp_path / "tiny.pt"
    save_checkpoint(ckpt, model, CFG)
    assert machine.measure_forward(ckpt, repeats=1)("torch", "fp32") > 0  # the real session
    clock = [0.0]
    runs: dict[str, int] = {}

    class Fake:
        def __init__(self, ms):
            self.ms = ms

        def run(self, x):
            assert x.shape == (1, 5, 64, 64)
            runs[self.ms] = runs.get(self.ms, 0) + 1
            clock[0] += self.ms / 1e3

    monkeypatch.setattr(ci, "load_session", lambda m, backend, precision, **kw: Fake({"fp32": 10, "int8": 40}[precision]))
    monkeypatch.setattr(machine.time, "perf_counter", lambda: clock[0])
    timer = machine.measure_forward(ckpt, repeats=3)
    assert timer("torch", "fp32") == pytest.approx(10.0) and runs[10] == 4  # warm-up + 3
    assert timer("torch", "int8") == pytest.approx(40.0) and runs[40] == 2  # warm-up + 1: 4x the best, it cannot win


def test_the_command_line_lets_idle_openmp_threads_sleep():
    import os
    import subprocess
    import sys

    code = "import radarviz.cli, os, sys; print(os.environ['OMP_WAIT_POLICY'], 'torch' in sys.modules)"
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout
    assert out.split() == ["PASSIVE", "False"]  # set before torch loads (it reads the policy once)
    env["OMP_WAIT_POLICY"] = "ACTIVE"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout
    assert out.split() == ["ACTIVE", "False"]  # the user's choice wins
    from core.inference.machine import backend_versions

    assert "OMP_WAIT_POLICY" in backend_versions()  # part of the speed cache's key
