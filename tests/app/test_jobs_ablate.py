"""The Jobs panel's ablation kind: the argv it queues, its refusals, and where the table comes from."""

import pytest

from core.config import Config
from core.errors import DataError
from radarviz.jobs import Job
from radarviz.jobs_ablate import held_out_spec, prepare_ablate, study_dir

SRC = {"kind": "synthetic", "scenario": "urban", "seed": 7, "duration_s": 20.0}


class Runner:
    def __init__(self, root):
        self.session_dir = root
        self.submitted = []

    def new_job_dir(self, kind):
        d = self.session_dir / "jobs" / f"j-{kind}"
        d.mkdir(parents=True)
        return f"j-{kind}", d

    def submit(self, kind, argv, **kw):
        self.submitted.append((kind, argv, kw))
        return Job(id=kw["job_id"], kind=kind, argv=argv, dir=kw["job_dir"], preset=kw.get("preset", ""))


def test_a_small_study_trains_on_the_session_and_evaluates_on_the_held_out_drive(tmp_path):
    r = Runner(tmp_path)
    assert held_out_spec(SRC) == "synthetic:scenario=urban,seed=107,duration_s=20.0"
    job = prepare_ablate(r, base_config=Config(), source=SRC, val=held_out_spec(SRC), preset="small study",
                         variants="no_rcs_cut,cleanup_8")
    kind, argv, kw = r.submitted[0]
    assert kind == "ablate" and argv[argv.index("ablate") + 1] == "--config"
    assert argv[argv.index("--val") + 1] == "synthetic:scenario=urban,seed=107,duration_s=20.0"
    assert argv[argv.index("--variants") + 1] == "no_rcs_cut,cleanup_8" and "--quick" not in argv
    assert study_dir(job) == tmp_path / "ablations" / "j-ablate"  # outside the job folder
    cfg = Config.load(kw["job_dir"] / "config.toml")
    assert (cfg.grid.size_px, cfg.model.width, cfg.train.steps) == (400, 0.25, 160)


def test_quick_test_needs_no_held_out_data_and_bad_input_is_refused(tmp_path):
    r = Runner(tmp_path)
    prepare_ablate(r, base_config=Config(), source={"kind": "nuscenes", "dataroot": "/d"}, val="", preset="quick test")
    assert "--quick" in r.submitted[0][1]
    assert held_out_spec({"kind": "nuscenes", "dataroot": "/d"}) == ""
    with pytest.raises(DataError, match="held-out data"):
        prepare_ablate(Runner(tmp_path / "b"), base_config=Config(), source=SRC, val=" ", preset="small study")
    with pytest.raises(DataError, match="unknown variant 'nope'"):
        prepare_ablate(Runner(tmp_path / "c"), base_config=Config(), source=SRC, val="", preset="quick test",
                       variants="nope")
    with pytest.raises(DataError, match="unknown ablation preset"):
        prepare_ablate(Runner(tmp_path / "d"), base_config=Config(), source=SRC, val="", preset="huge")
