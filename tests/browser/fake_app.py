"""A tiny app for the browser tests of the threshold evidence, sweeps and checkpoint A/B: the fake world of
tests/radarviz/fakes.py (4 frames, 4 radars) with fake networks (``fakes.ABRunner``: a checkpoint named
like "b.pt" sees other boxes), so the page is light for software WebGL and nothing waits on a network."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "radarviz"))  # fakes.py

from fakes import ABRunner, make_fake_sequence  # noqa: E402

__all__ = ["ABRunner", "fake_app", "fake_forward", "legend_layers", "pick"]


def fake_forward(params):
    """A sweep's forward for the fake world: vehicles where detections with high RCS are (torch logits)."""
    import torch

    def forward(x):  # (1,5,H,W) -> {"cls", "reg", "occ"}
        rcs = torch.nn.functional.avg_pool2d(x[:, 2:3], 4)  # (1,1,H/4,W/4)
        cls = torch.zeros((1, 4) + rcs.shape[2:])
        cls[:, 1] = 40.0 * rcs[:, 0] - 2.0
        h2 = x.shape[2] // 2
        occ = torch.stack([torch.zeros(1, h2, h2), torch.nn.functional.avg_pool2d(x[:, 0:1], 2)[:, 0]], 1)
        return {"cls": cls, "reg": torch.zeros((1, 6) + rcs.shape[2:]), "occ": occ}
    return forward


def fake_app():
    """The started app on the fake world, checkpoint "a.pt" in use, its first frame drawn."""
    from radarviz.app import App

    app = App(None, port=0, sequence=make_fake_sequence(n_frames=4), runner_factory=ABRunner)
    app.set_params(dataclasses.replace(app.params, checkpoint="a.pt", inference=True))
    app.start()
    app.wait_drawn(lambda r: r.net is not None and r.params.checkpoint == "a.pt", timeout=120)
    return app


def legend_layers(page) -> list[str]:
    return page.eval_on_selector_all("[data-rv-legend] [data-layer]", "els => els.map(e => e.dataset.layer)")


def pick(page, label: str, option: str) -> None:
    """Choose ``option`` in the viser dropdown labelled ``label``."""
    row = page.get_by_text(label, exact=True).first.locator("xpath=ancestor::div[.//input][1]")
    row.locator("input").first.click()
    page.get_by_role("option", name=option, exact=True).click()
