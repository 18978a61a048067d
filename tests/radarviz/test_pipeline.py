"""The pipeline recomputes only what a changed threshold reads (checked through its counters)."""

import dataclasses
import threading
import time

import numpy as np
import pytest
from fakes import FakeRunner, make_fake_sequence

from radarviz.pipeline import Params, Pipeline

DOWNSTREAM_OF_ACCUM = {"accumulate", "rasterize", "propagate", "network", "decode", "rdm", "metrics", "fs_metrics"}


@pytest.fixture(scope="module")
def seq():
    return make_fake_sequence(n_frames=8)


@pytest.fixture()
def pipe(seq):
    p = Pipeline(seq, runner_factory=FakeRunner)
    yield p
    p.close()


P0 = Params(checkpoint="fake.pt")


def ran(pipe, fn):
    before = dict(pipe.counts)
    fn()
    return {k for k, v in pipe.counts.items() if v != before.get(k, 0)}


def test_first_result_runs_every_stage_once(pipe):
    r = pipe.result(2, P0)
    assert r.net is not None and r.preds is not None and r.rdm_pred is not None
    assert all(pipe.counts[s] == 1 for s in ("accumulate", "rasterize", "propagate", "target", "network", "decode",
                                             "rdm", "rdm_target", "metrics"))
    assert ran(pipe, lambda: pipe.result(2, P0)) == set()  # all cached


def test_rcs_cutoff_recomputes_from_accumulate_on(pipe):
    pipe.result(2, P0)
    p = P0.with_config(accum=dataclasses.replace(P0.config.accum, rcs_min_dbsm=-20.0))
    changed = ran(pipe, lambda: pipe.result(2, p))
    assert changed == DOWNSTREAM_OF_ACCUM
    r0, r1 = pipe.result(2, P0), pipe.result(2, p)
    assert len(r1.radar) < len(r0.radar)
    assert np.all(r1.radar.rcs >= -20.0) and np.all(r1.radar_all.rcs[~r1.kept] < -20.0)


def test_p_occ_recomputes_only_the_rdm(pipe):
    r0 = pipe.result(2, P0)
    p = P0.with_config(model=dataclasses.replace(P0.config.model, p_occ=0.1))
    assert ran(pipe, lambda: pipe.result(2, p)) == {"rdm", "fs_metrics"}  # the frame's RDM and its scores
    r1 = pipe.result(2, p)
    assert r1.rdm_pred is not None and not np.array_equal(r0.rdm_pred, r1.rdm_pred)


def test_free_split_reruns_only_the_free_space_metrics(pipe):
    r0 = pipe.result(2, P0)
    p = P0.with_config(model=dataclasses.replace(P0.config.model, free_split=(0.2, 0.8)))
    assert ran(pipe, lambda: pipe.result(2, p)) == {"fs_metrics"}
    r1 = pipe.result(2, p)
    assert r1.fs_metrics is not None and r1.fs_metrics["occnet"] != r0.fs_metrics["occnet"]


def test_class_threshold_reruns_only_decode_and_metrics(pipe):
    r0 = pipe.result(2, P0)
    p = P0.with_config(model=dataclasses.replace(P0.config.model, score_thresholds=(0.9, 0.5, 0.5)))
    assert ran(pipe, lambda: pipe.result(2, p)) == {"decode", "metrics"}
    r1 = pipe.result(2, p)
    assert len(r1.preds) < len(r0.preds)
    assert np.all(r1.preds.score[r1.preds.label == 0] >= 0.9)


def test_label_thresholds_rerun_only_propagation_and_metrics(pipe):
    pipe.result(2, P0)
    p = P0.with_config(labels=dataclasses.replace(P0.config.labels, min_radar_points=50))
    assert ran(pipe, lambda: pipe.result(2, p)) == {"propagate", "metrics"}
    assert not pipe.result(2, p).prop.kept[np.hypot(*pipe.result(2, p).labels.center[:, :2].T) < 70].any()


def test_cache_bound_in_bytes(seq):
    one = Pipeline(seq, runner_factory=FakeRunner)
    one.result(0, P0)
    per_frame = one.cache_bytes  # every stage of one frame
    one.close()
    pipe = Pipeline(seq, runner_factory=FakeRunner, cache_mb=3.5 * per_frame / 2**20)
    for i in range(len(seq)):
        pipe.result(i, P0)
        assert pipe.cache_bytes <= pipe.cache_limit
    assert pipe.cache.evictions > 0 and pipe.cache.stage_counts()["accumulate"] <= 4
    n = pipe.counts["accumulate"]
    pipe.result(len(seq) - 1, P0)  # the newest frame is still there
    assert pipe.counts["accumulate"] == n
    pipe.result(0, P0)  # evicted: computed again
    assert pipe.counts["accumulate"] == n + 1
    pipe.close()


def test_concurrent_requests_compute_once(pipe):
    results = []
    threads = [threading.Thread(target=lambda: results.append(pipe.result(5, P0))) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(results) == 8 and pipe.counts["network"] == 1 and pipe.counts["accumulate"] == 1
    assert all(r.net is results[0].net for r in results)


def test_prefetch_prepares_frames_ahead(pipe):
    pipe.prefetch([3, 4], P0)
    pipe._prefetcher.submit(lambda: None).result(timeout=30)  # wait for the queue to drain
    assert ran(pipe, lambda: (pipe.result(3, P0), pipe.result(4, P0))) == set()


def test_mismatched_checkpoint_turns_inference_off_rest_works(pipe):
    p = dataclasses.replace(P0, checkpoint="mismatch.pt")
    r = pipe.result(1, p)
    assert r.net is None and r.preds is None and "does not match" in r.net_error
    assert len(r.radar) > 0 and r.prop is not None and r.target.shape == (400, 400)


def test_inference_off_skips_the_network(pipe):
    r = pipe.result(1, dataclasses.replace(P0, inference=False))
    assert r.net is None and r.net_error is None and pipe.counts["network"] == 0


def test_label_source_reruns_only_label_stages(pipe):
    version = [0]
    pipe.result(2, P0)

    def boxes_for(i, frame):
        return frame.boxes.select(slice(0, 2)) if version[0] else frame.boxes

    pipe.set_label_source(boxes_for, lambda i: version[0])
    base = pipe.result(2, P0)
    version[0] = 1
    changed = ran(pipe, lambda: pipe.result(2, P0))
    assert changed == {"frame", "propagate", "target", "rdm_target", "metrics", "fs_metrics"}
    assert len(pipe.result(2, P0).labels) == 2 < len(base.labels)


def test_close_waits_for_work_under_way_and_refuses_more(seq):
    started, finished = threading.Event(), threading.Event()

    class SlowRunner(FakeRunner):
        def run(self, features):
            started.set()
            time.sleep(0.5)
            out = super().run(features)
            finished.set()
            return out

    pipe = Pipeline(seq, runner_factory=SlowRunner)
    after: list = []

    def work():
        try:
            pipe.result(1, P0)
        except RuntimeError as e:  # the stages after the network are refused once closed
            after.append(e)

    t = threading.Thread(target=work)
    t.start()
    assert started.wait(30)
    pipe.close()
    assert finished.is_set()  # close returned only after the forward pass under way
    t.join(10)
    assert after and "closed" in str(after[0])
    with pytest.raises(RuntimeError, match="closed"):
        pipe.result(3, P0)


def test_a_load_failure_is_logged_and_tried_again_on_the_next_selection(seq, caplog):
    """The first load fails (as the ONNX export race made it fail): the error is logged and returned
    with the result; until the next selection it is not retried; after forget_failures (what the Model
    panel calls on every selection) the same checkpoint loads."""
    calls = []

    def factory(path, grid, precision="fp32", calib=None):
        calls.append(path)
        if len(calls) == 1:
            raise AssertionError("GLOBALS.in_onnx_export must be False")
        return FakeRunner(path, grid, precision, calib)

    pipe = Pipeline(seq, runner_factory=factory)
    try:
        with caplog.at_level("ERROR", logger="radarviz.pipeline"):
            r = pipe.result(0, P0)
        assert r.net is None and "AssertionError: GLOBALS.in_onnx_export" in r.net_error
        assert "cannot load fake.pt" in caplog.text
        assert pipe.result(1, P0).net_error == r.net_error and len(calls) == 1  # remembered until a selection
        pipe.forget_failures()
        r = pipe.result(1, P0)
        assert r.net is not None and r.net_error is None and len(calls) == 2
    finally:
        pipe.close()
