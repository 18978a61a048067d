"""``radarviz review``: the JSON it writes and its one-line errors (exit 2)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from radarviz.cli import main

REPO = Path(__file__).resolve().parents[2]
CKPT = str(REPO / "models" / "demo.pt")
DATA = "synthetic:urban:seed=3:duration_s=1"


@pytest.mark.slow
def test_writes_the_ranked_queue(tmp_path, capsys):
    out = tmp_path / "queue.json"
    assert main(["review", "--checkpoint", CKPT, "--data", DATA, "--frames", "3", "--out", str(out),
                 "--backend", "torch", "--precision", "fp32"]) == 0
    doc = json.loads(out.read_text())
    assert doc["format"] == "radarviz-review/2"
    items = doc["items"]
    assert items, "a drive with dozens of labels has something worth a look"
    assert [it["rank"] for it in items] == list(range(1, len(items) + 1))
    scores = [it["score"] for it in items]
    assert scores == sorted(scores, reverse=True)
    for it in items:
        assert 0 <= it["frame"] < 3 and len(it["center"]) == 2
        assert it["key"] is None or it["key"].startswith(f"f{it['frame']}:b")
        assert it["class"] in ("vehicle", "pedestrian", "cyclist")
    assert doc["meta"]["setting"] == "torch fp32" and len(doc["meta"]["checkpoint_sha256"]) == 64
    assert "rows" in capsys.readouterr().out
    # an existing file is not replaced without --overwrite
    assert main(["review", "--checkpoint", CKPT, "--data", DATA, "--frames", "3", "--out", str(out)]) == 2
    assert "exists" in capsys.readouterr().err


@pytest.mark.parametrize("case", ["labels", "checkpoint", "data"])
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, case):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    args = {"checkpoint": CKPT, "data": DATA}
    extra = []
    if case == "labels":
        extra = ["--labels", str(bad)]
    elif case == "checkpoint":
        args["checkpoint"] = str(bad)
    else:
        args["data"] = "synthetic:nowhere"
    out = tmp_path / "q.json"
    rc = main(["review", "--checkpoint", args["checkpoint"], "--data", args["data"], "--out", str(out), *extra])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and err.startswith("radarviz review: error:")
    assert not out.exists()
    if case != "data":
        assert "bad.json" in err
