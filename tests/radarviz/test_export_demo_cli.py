"""radarviz export-demo without a browser: the frame range, and the output folder rules (checked
before the app is built)."""

import pytest

from core.errors import DataError
from radarviz.cli import main as cli
from radarviz.commands.export_demo import _legend_entries, parse_frames


def test_parse_frames():
    assert parse_frames(None, 5) == range(5)
    assert parse_frames("1:3", 5) == range(1, 3)
    assert parse_frames(":2", 5) == range(0, 2) and parse_frames("3:", 5) == range(3, 5)
    for bad in ("3:1", "0:6", "-1:2", "a:b", "2"):
        with pytest.raises(DataError, match="--frames"):
            parse_frames(bad, 5)


def test_legend_lists_what_is_recorded():
    names = [n for n, _ in _legend_entries(["labels", "pred_boxes"])]
    assert "label: kept" in names and "predicted vehicle" in names
    assert _legend_entries(["radar"]) == []


def test_refuses_a_folder_it_did_not_write(tmp_path, capsys):
    out = tmp_path / "site"
    out.mkdir()
    (out / "page.html").write_text("mine")
    rc = cli(["export-demo", "sessions/demo", "--output", str(out), "--overwrite"])
    err = capsys.readouterr().err
    assert rc == 2 and "not a folder radarviz wrote" in err and len(err.strip().splitlines()) == 1
    assert (out / "page.html").read_text() == "mine"
    rc = cli(["export-demo", "sessions/demo", "--output", str(out)])
    assert rc == 2 and "--overwrite" in capsys.readouterr().err
