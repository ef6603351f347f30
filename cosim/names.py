"""Suggestions for a mistyped ``instance.variable`` name, for every error message that names one."""

from __future__ import annotations

import difflib
from typing import Iterable


def closest(name: str, candidates: Iterable[str], n: int = 3, variables: bool = True) -> list[str]:
    """The (up to ``n``) ``candidates`` closest to a mistyped ``name``: by the whole name, else (with
    ``variables``) by the variable part alone (``chassis.mass`` -> ``chassis.m``), the same instance first."""
    candidates = list(candidates)
    close = difflib.get_close_matches(name, candidates, n=n, cutoff=0.6)
    instance, _, variable = name.partition(".")
    if not close and variables and variable:
        matches = difflib.get_close_matches(variable, [k.partition(".")[2] for k in candidates], n=n, cutoff=0.5)
        same = [k for k in candidates if k.partition(".")[2] in matches and k.startswith(f"{instance}.")]
        close = (same or [k for k in candidates if k.partition(".")[2] in matches])[:n]
    return close
