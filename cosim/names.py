"""``instance.variable`` names: split into their parts, and suggestions for a mistyped one."""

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


def split_name(key: str) -> tuple[str, str]:
    """``"instance.variable"`` -> ``("instance", "variable")``; KeyError for a name not of that form."""
    instance, _, variable = key.partition(".")
    if not instance or not variable:
        raise KeyError(f"{key!r} is not of the form 'instance.variable'")
    return instance, variable
