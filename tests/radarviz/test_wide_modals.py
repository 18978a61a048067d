"""Room for evidence: the evaluation report (its columns named by run id) and the evidence histograms
open in a modal as wide as the window."""

from __future__ import annotations

import contextlib
import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from fakes import FakeRunner, serve_fake_source, started_app

from core.config import Config, Grid, ModelConfig
from core.evaluate import run_stem
from core.model import NVRadarNet, save_checkpoint
from radarviz.cli import main as cli
from radarviz.panels.evidence import EvidencePanel
from radarviz.panels.jobs import JobsPanel
from radarviz.panels.wide import WIDE_PLOT_HEIGHT, WideModal, wide_css

CFG = Config(grid=Grid(size_px=64, extent_m=32.0), model=ModelConfig(width=0.125, input_size=64))


class _Handle(SimpleNamespace):
    def on_click(self, fn):
        self.clicked = fn
        return fn

    def close(self):
        self.closed = True


class _Gui:
    """viser's gui API as far as the modals use it: records what is added, in order."""

    def __init__(self) -> None:
        self.added: list[tuple[str, tuple, dict]] = []

    @contextlib.contextmanager
    def add_modal(self, title):
        m = _Handle(title=title, closed=False)
        self.added.append(("modal", (title,), {}))
        yield m

    def __getattr__(self, name):
        if not name.startswith("add_"):
            raise AttributeError(name)

        def add(*args, **kw):
            self.added.append((name[4:], args, kw))
            return _Handle(args=args, kw=kw)
        return add

    def of(self, kind: str) -> list[tuple]:
        return [a for k, a, _ in self.added if k == kind]


def _client(cid: int = 1):
    return SimpleNamespace(client_id=cid, gui=_Gui())


def test_run_stem_names_a_training_run_by_its_id():
    assert run_stem(Path("/s/runs/20261224-101500-train/out/model.pt")) == "20261224-101500-train"
    assert run_stem(Path("/s/runs/20261224-101500-train/out/checkpoint.pt")) == "20261224-101500-train checkpoint"
    assert run_stem(Path("/s/runs/r7/model.pt")) == "r7"
    assert run_stem(Path("models/demo.pt")) == "demo"  # any other file keeps its own name
    assert run_stem(Path("model.pt")) == "model"


@pytest.fixture
def report(tmp_path, monkeypatch):
    """radarviz eval of two app-trained checkpoints (both ``model.pt``, in their run folders)."""
    serve_fake_source(monkeypatch)
    ckpts = []
    for k, run in enumerate(("20261224-101500-train", "20261224-113000-train")):
        torch.manual_seed(k)
        path = tmp_path / "runs" / run / "out" / "model.pt"
        path.parent.mkdir(parents=True)
        save_checkpoint(path, NVRadarNet(CFG.model), CFG)
        ckpts += ["--checkpoint", str(path)]
    out = tmp_path / "rep"
    assert cli(["eval", *ckpts, "--data", "fake:a", "--out", str(out), "--frames", "2"]) == 0
    return out


def test_the_report_columns_are_named_by_run_id(report):
    runs = json.loads((report / "report.json").read_text())["runs"]
    assert [r["name"] for r in runs] == ["20261224-101500-train 64x64", "20261224-113000-train 64x64"]
    md = (report / "report.md").read_text()
    assert "F-score, 20261224-101500-train 64x64" in md and "F-score, 20261224-113000-train 64x64" in md
    assert "model#" not in md


def _jobs_panel() -> JobsPanel:
    panel = object.__new__(JobsPanel)
    panel.md_report, panel.btn_report_wide = SimpleNamespace(content=""), SimpleNamespace(disabled=True)
    panel.fold_report, panel.report_images = contextlib.nullcontext(), []
    panel.server = SimpleNamespace(gui=_Gui())
    panel.report_folder, panel.report_wide = None, WideModal("rv-report")
    return panel


def test_the_report_opens_wide_with_every_plot(report):
    panel = _jobs_panel()
    panel.open_report_wide(_client())  # nothing shown yet: nothing opens
    panel.show_report(report)
    assert panel.btn_report_wide.disabled is False
    client = _client()
    panel.open_report_wide(client)
    gui = client.gui
    assert gui.added[0][0] == "modal" and gui.added[0][1][0] == "Evaluation report rep"
    assert gui.of("html") == [(wide_css("rv-report"),)]
    (md,) = gui.of("markdown")
    assert md[0] == panel.md_report.content and "F-score, 20261224-113000-train 64x64" in md[0]
    pngs = sorted(p.stem for p in report.glob("*.png"))
    assert pngs and [kw["label"] for k, _, kw in gui.added if k == "image"] == pngs
    assert gui.of("button")[-1] == ("Close",)
    # another open replaces the first modal of that client
    first = panel.report_wide.modals[client.client_id]
    panel.open_report_wide(client)
    assert first.closed and panel.report_wide.modals[client.client_id] is not first


def test_wide_css_widens_only_the_marked_modal():
    css = wide_css("rv-report")
    assert ".mantine-Modal-content:has(.rv-report)" in css and "96vw" in css
    assert css.endswith('<div class="rv-report"></div>')


@pytest.fixture(scope="module")
def app():
    a = started_app(FakeRunner, "fake.pt", n_frames=4)
    yield a
    a.stop()


def test_the_histograms_open_wide_and_taller(app):
    evp = next(p for p in app.panels if isinstance(p, EvidencePanel))
    app.update_config("accum", rcs_min_dbsm=-30.0)
    app.wait_drawn(lambda r: r.params.config.accum.rcs_min_dbsm == -30.0, timeout=60)
    assert set(evp.figures) == {"rcs", "count", "p_occ"}
    client = _client(7)
    evp.open_wide(client)
    gui = client.gui
    plots = [a[0] for k, a, _ in gui.added if k == "plotly"]
    assert len(plots) == 3
    for fig, key in zip(plots, ("rcs", "count", "p_occ")):
        spec = json.loads(fig.to_json())
        assert spec["layout"]["height"] == WIDE_PLOT_HEIGHT > json.loads(evp.figures[key].to_json())["layout"]["height"]
        assert spec["data"] == json.loads(evp.figures[key].to_json())["data"]  # the same bars
    texts = [a[0] for a in gui.of("markdown")]
    assert any("removes" in t for t in texts) and gui.of("html") == [(wide_css("rv-evidence"),)]
    assert np.isclose(json.loads(plots[0].to_json())["layout"]["shapes"][0]["x0"], -30.0)  # the cutoff marked
