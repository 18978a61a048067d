"""The Ray cluster a session's jobs run on (``[cluster] address`` of session.toml).

A job whose command is ``python -m radarviz.cli COMMAND ...`` gets ``--ray ADDRESS`` when COMMAND takes
that option (asked of the command's own argument parser, so a command that gains ``--ray`` is run
there without a change here); any other job runs on this machine as before. The Jobs panel names where
each job runs (:attr:`radarviz.jobs.supervisor.Job.cluster`).
"""

from __future__ import annotations

import argparse
import functools
import importlib

__all__ = ["takes_ray", "with_cluster", "where"]

THIS_MACHINE = "this machine"


@functools.lru_cache(maxsize=None)
def takes_ray(command: str) -> bool:
    """Whether ``radarviz COMMAND`` has a ``--ray`` option."""
    from radarviz.cli import COMMANDS

    if command not in COMMANDS:
        return False
    p = argparse.ArgumentParser()
    importlib.import_module(COMMANDS[command][0]).add_arguments(p)
    return "--ray" in p._option_string_actions


def with_cluster(argv: list[str], address: str | None) -> tuple[list[str], str | None]:
    """(``argv`` with ``--ray ADDRESS`` appended where its command takes it, the cluster it runs on or
    None). An argv that already names ``--ray`` is left as it is."""
    if address is None or "--ray" in argv:
        return argv, (argv[argv.index("--ray") + 1] if "--ray" in argv[:-1] else None)
    if argv[1:3] != ["-m", "radarviz.cli"] or len(argv) < 4 or not takes_ray(argv[3]):
        return argv, None
    return [*argv, "--ray", address], address


def where(cluster: str | None) -> str:
    """How the Jobs panel names where a job runs."""
    return THIS_MACHINE if cluster is None else f"Ray cluster `{cluster}`"
