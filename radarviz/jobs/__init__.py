"""Training, evaluation and other jobs launched from the app: ``protocol`` (the progress a job
reports, read in one place), ``supervisor`` (child processes, queue, cancel) and ``presets`` (job
kinds and presets, registrable, and the preparation of a job folder)."""

from radarviz.jobs.presets import (
                                   KINDS,
                                   PRESETS,
                                   JobError,
                                   JobKind,
                                   JobRequest,
                                   Preset,
                                   check_config,
                                   job_config,
                                   prepare,
                                   prepare_eval,
                                   prepare_train,
                                   preset_overrides,
                                   register_kind,
                                   register_preset,
                                   source_spec_text,
)
from radarviz.jobs.protocol import NOT_CURVES, parse_progress_line, read_metrics, readable_line
from radarviz.jobs.supervisor import Job, JobRunner, find_outputs, python_argv

__all__ = ["Job", "JobRunner", "JobError", "JobKind", "JobRequest", "Preset", "KINDS", "PRESETS", "register_kind",
           "register_preset", "prepare", "preset_overrides", "check_config", "prepare_train", "prepare_eval",
           "job_config", "source_spec_text", "python_argv", "parse_progress_line", "readable_line", "read_metrics",
           "find_outputs", "NOT_CURVES"]
