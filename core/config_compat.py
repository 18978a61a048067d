"""Config keys that were renamed or merged, read from old files with a warning.

One field per threshold: the free-space head's RDM threshold is ``model.p_occ`` and its three-class
split (free below / occupied above) is ``model.free_split``; the app draws with them and the
evaluation, the sweeps and the review score with them. Older configs (session.toml, checkpoints,
run.json) also carried ``eval.rdm_p_occ`` and ``eval.occ_split``, read by the evaluation only, so
the app's slider and the report could disagree. Such a file still loads: the old key is dropped
with an :class:`core.errors.OldFormatWarning`; its value is used where the new key is absent and
ignored (said so) where the new key is present too.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

from core.errors import OldFormatWarning

__all__ = ["RENAMED", "upgrade"]

# old dotted key -> the one field that now holds its meaning
RENAMED = {"eval.rdm_p_occ": "model.p_occ", "eval.occ_split": "model.free_split"}


def upgrade(data: dict[str, Any], where: str | Path | None = None, prefix: str = "") -> dict[str, Any]:
    """A root config dict with every :data:`RENAMED` key moved to its new place (a copy; ``data`` is
    not changed). Warns (OldFormatWarning) once per old key found, naming ``where`` and both keys."""
    if not isinstance(data, dict):
        return data
    out = dict(data)
    for old, new in RENAMED.items():
        osec, okey = old.split(".")
        nsec, nkey = new.split(".")
        sec = out.get(osec)
        if not isinstance(sec, dict) or okey not in sec:
            continue
        sec = dict(sec)
        value = sec.pop(okey)
        out[osec] = sec
        target = out.get(nsec)
        target = dict(target) if isinstance(target, dict) else {}
        src = f"{where}: " if where is not None else ""
        if nkey in target:
            if target[nkey] != value:
                why = f"ignored: {prefix}{new} = {target[nkey]!r} is given too"
            else:
                why = "the same value"
        else:
            target[nkey] = value
            why = f"read as {prefix}{new} = {value!r}"
        out[nsec] = target
        warnings.warn(f"{src}{prefix}{old} is now {prefix}{new} (one field per threshold); {why}",
                      OldFormatWarning, stacklevel=3)
    return out
