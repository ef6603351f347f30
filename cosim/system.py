"""A system of FMU instances and the connections between them: the plain data every master runs."""

from __future__ import annotations

from typing import NamedTuple


class Connection(NamedTuple):
    """A signal from one instance's output to another instance's input."""

    source: str
    output: str
    target: str
    input: str


class System(NamedTuple):
    """A system of FMU instances and the connections between them."""

    instances: dict[str, str]
    """Instance name -> model identifier of its FMU."""
    connections: list[Connection]
