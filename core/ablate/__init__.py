"""Ablation studies of the paper's design choices: named config variants (:mod:`.variants`), one run
per variant and seed (:mod:`.worker`), the study runner (:mod:`.runner`), a study folder's results (:mod:`.results`) and its report
(:mod:`.report`).
``radarviz ablate`` is the command line."""

from core.ablate.report import summarize, write_report
from core.ablate.runner import Plan, Stopped, report_finished, run_study, study_runs
from core.ablate.variants import BASELINE, VARIANTS, Variant, parse_variants, variant_names

__all__ = ["Plan", "Stopped", "report_finished", "run_study", "study_runs", "summarize", "write_report", "BASELINE", "VARIANTS",
           "Variant", "parse_variants", "variant_names"]
