"""session.toml's ``[cluster] address``: read, written, refused when malformed; the app's jobs get
``--ray ADDRESS`` where their command takes it, and the Jobs panel names where a job runs."""

from pathlib import Path

import pytest

from core.errors import DataError
from radarviz.jobs import JobRunner, python_argv
from radarviz.jobs.cluster import takes_ray, where, with_cluster
from radarviz.session import Session
from radarviz.session.create import new_like, new_session, save_as, set_cluster

SOURCE = '[source]\nkind = "synthetic"\nseed = 3\nduration_s = 2\n'


def _session(tmp_path: Path, cluster: str = "") -> Path:
    (tmp_path / "session.toml").write_text(SOURCE + cluster)
    return tmp_path


@pytest.mark.parametrize("address", ["auto", "local", "10.0.0.5:6379", "ray://head:10001", " head.lan:6379 "])
def test_a_cluster_address_is_read(tmp_path, address):
    s = Session.load(_session(tmp_path, f'[cluster]\naddress = "{address}"\n'))
    assert s.cluster == address.strip()


def test_no_cluster_table_means_this_machine(tmp_path):
    assert Session.load(_session(tmp_path)).cluster is None


@pytest.mark.parametrize("table, match", [
    ('[cluster]\naddress = "head"\n', "key 'cluster.address': 'head': expected local, auto, HOST:PORT"),
    ('[cluster]\naddress = "head:99999"\n', "key 'cluster.address'"),
    ('[cluster]\naddress = ""\n', "key 'cluster.address'"),
    ('[cluster]\naddress = 6379\n', "key 'cluster.address': expected a string"),
    ('[cluster]\nport = 6379\n', "unknown key 'cluster.port'"),
    ('[cluster]\n', None),  # an empty table is no cluster
])
def test_a_malformed_cluster_is_refused_naming_the_file(tmp_path, table, match):
    folder = _session(tmp_path, table)
    if match is None:
        assert Session.load(folder).cluster is None
        return
    with pytest.raises(DataError, match=match) as e:
        Session.load(folder)
    assert str(folder / "session.toml") in str(e.value)


def test_set_cluster_writes_and_removes_it_keeping_the_rest(tmp_path):
    folder = _session(tmp_path, '[model]\ncheckpoint = "bundled"\n')
    set_cluster(folder, "10.0.0.5:6379")
    s = Session.load(folder)
    assert s.cluster == "10.0.0.5:6379" and s.source["seed"] == 3 and s.checkpoint == "bundled"
    before = (folder / "session.toml").read_text()
    with pytest.raises(DataError, match="cluster.address") as e:
        set_cluster(folder, "nohost")
    assert "session.toml" in str(e.value) and (folder / "session.toml").read_text() == before
    set_cluster(folder, None)
    assert Session.load(folder).cluster is None and "cluster" not in (folder / "session.toml").read_text()


def test_new_session_and_new_like_carry_the_cluster(tmp_path):
    a = new_session(tmp_path / "a", cluster="auto")
    assert Session.load(a).cluster == "auto"
    b = new_like(a, tmp_path / "b")
    assert Session.load(b).cluster == "auto"
    assert Session.load(save_as(a, tmp_path / "c2")).cluster == "auto"
    with pytest.raises(DataError, match="cluster.address"):
        new_session(tmp_path / "c", cluster="x:y")
    assert not (tmp_path / "c" / "session.toml").exists()


def test_the_command_line_gets_the_flag_where_the_command_takes_it():
    assert takes_ray("ablate") and takes_ray("export") and not takes_ray("train") and not takes_ray("nope")
    argv = python_argv("ablate", "--config", "c.toml", "--out", "o")
    assert with_cluster(argv, "10.0.0.5:6379") == ([*argv, "--ray", "10.0.0.5:6379"], "10.0.0.5:6379")
    assert with_cluster(argv, None) == (argv, None)
    train = python_argv("train", "--config", "c.toml")
    assert with_cluster(train, "auto") == (train, None)  # no --ray on train: it runs here
    assert with_cluster(["/bin/echo", "hi"], "auto") == (["/bin/echo", "hi"], None)
    named = [*argv, "--ray", "local"]
    assert with_cluster(named, "auto") == (named, "local")  # a job that names its cluster keeps it
    assert where(None) == "this machine" and where("auto") == "Ray cluster `auto`"


def test_a_session_runner_starts_its_jobs_with_the_flag(tmp_path):
    runner = JobRunner(tmp_path, poll_s=0.05, grace_s=0.5, train_grace_s=0.5, cluster="10.0.0.5:6379")
    try:  # a missing config: each command exits 2 at once, after its argv was recorded
        ablate = runner.submit("ablate", python_argv("ablate", "--config", str(tmp_path / "no.toml"),
                                                     "--out", str(tmp_path / "o"), "--quick"))
        train = runner.submit("train", python_argv("train", "--config", str(tmp_path / "no.toml")))
        for job in (ablate, train):
            runner.wait(job.id, timeout=120)
    finally:
        runner.close()
    assert ablate.argv[-2:] == ["--ray", "10.0.0.5:6379"] and ablate.cluster == "10.0.0.5:6379"
    assert "--ray" not in train.argv and train.cluster is None
    assert ablate.summary()["cluster"] == "10.0.0.5:6379"
    assert ablate.returncode == 2 and "no.toml" in (ablate.error or "")


def test_the_app_runs_the_sessions_jobs_on_its_cluster_and_the_panel_says_so(tmp_path):
    from radarviz.app import App
    from radarviz.jobs import Job
    from tests.radarviz import fakes

    new_session(tmp_path / "s", source={"kind": "synthetic", "scenario": "urban", "seed": 1}, cluster="auto")
    a = App(Session.load(tmp_path / "s"), port=0, sequence=fakes.make_fake_sequence(n_frames=6),
            runner_factory=fakes.FakeRunner, restart=lambda folder: None)
    a.start()
    try:
        assert a.job_runner.cluster == "auto"
        a.jobs_panel.job_changed(Job(id="j1", kind="ablate", argv=["x"], dir=tmp_path, cluster="auto"))
        assert "on Ray cluster `auto`" in a.jobs_panel.md_job.content
        a.jobs_panel.job_changed(Job(id="j2", kind="train", argv=["x"], dir=tmp_path))
        assert "on this machine" in a.jobs_panel.md_job.content
    finally:
        a.stop()
