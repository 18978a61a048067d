"""core.ablate.runner: the order the runs go in."""

from core.ablate.runner import Plan, study_runs
from core.config import Config


def test_runs_go_variant_by_variant_with_the_baselines_seeds_first():
    plan = Plan(config=Config(), variants=["baseline", "no_cleanup", "cleanup_8"], seeds=3, steps=1,
                data=[], val=[])
    runs = study_runs(plan)
    assert runs[:3] == [("baseline", 0), ("baseline", 1), ("baseline", 2)]
    assert runs[3:6] == [("no_cleanup", 0), ("no_cleanup", 1), ("no_cleanup", 2)]
    assert runs[6:] == [("cleanup_8", 0), ("cleanup_8", 1), ("cleanup_8", 2)]
