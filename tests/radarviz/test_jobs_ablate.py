"""The Jobs panel's ablation kind: the argv it queues, its refusals, and where the table comes from."""

import pytest

from core.config import Config
from core.errors import DataError
from radarviz.jobs import Job
from radarviz.jobs.ablate import held_out_spec, prepare_ablate, study_dir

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
    assert (cfg.grid.size_px, cfg.grid.extent_m, cfg.model.width) == (256, 50.0, 0.25)
    assert (cfg.train.steps, cfg.train.batch_size, cfg.train.precision) == (800, 4, "fp32")
    assert "--crop" not in argv  # the whole 256 px grid each step, as docs/ablations.md's study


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


@pytest.fixture
def app(tmp_path):
    from radarviz.app import App
    from radarviz.session import Session
    from radarviz.session import create as session_state
    from tests.radarviz import fakes

    session_state.new_session(tmp_path / "s", source={"kind": "synthetic", "scenario": "urban", "seed": 1})
    a = App(Session.load(tmp_path / "s"), port=0, sequence=fakes.make_fake_sequence(n_frames=6),
            runner_factory=fakes.FakeRunner, restart=lambda folder: None)
    a.start()
    yield a
    a.stop()


def test_the_jobs_tab_refuses_a_bad_ablation_and_shows_a_finished_table(app, tmp_path):
    a = app
    ctl = a.jobs_panel.ablation
    assert ctl.txt_val.value.startswith("synthetic:") and "seed=101" in ctl.txt_val.value
    ctl.txt_variants.value = "cleanup_8,nope"
    ctl._on_start(None)
    assert "unknown variant 'nope'" in a.jobs_panel.md_job.content and a.job_runner.jobs == []
    study = tmp_path / "study"
    study.mkdir()
    (study / "report.md").write_text("# Ablation study\n\n| variant | mAP |\n|---|---|\n| baseline | 0.123 |\n")
    job = Job(id="j", kind="ablate", argv=["x", "--out", str(study)], dir=tmp_path, status="done")
    a.jobs_panel._on_job_finish(job)
    assert "| baseline | 0.123 |" in a.jobs_panel.md_report.content
