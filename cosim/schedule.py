"""The order of a fixed-step Gauss-Seidel exchange, as plain data: which outputs to read, which inputs to set.

A schedule is computed once from the system's connections
(:class:`cosim.system.Connection`) and each instance's declared direct
feedthrough (``feedthrough[instance][output]`` is the set of inputs that
output depends on directly, from ModelStructure/Outputs ``dependencies``;
its keys are every output of the instance).  It names instances and
variables only; an executor (:class:`cosim.master.Master` on FMUs, the
benchmark's in-process run on the FMU shells) turns it into calls.

A connection whose source output depends directly on some input is carried
out only after the connections that set that input: connections are sorted
into levels (:func:`exchange_levels`).  In each level every source instance
is read once (:class:`Read`) and every target instance set once
(:class:`Set`).  An instance's read in the last level it is a source of
takes every output and is also its record of the communication point when
no input set in that level or later feeds any of its outputs; every other
instance is read for the record after the exchange
(:attr:`Schedule.recorded_after`).
"""

from __future__ import annotations

import math
from collections import defaultdict
from typing import NamedTuple

from .system import Connection

Feedthrough = dict[str, dict[str, set[str]]]
"""Instance -> output -> the inputs the output depends on directly (every output of the instance a key)."""


class Read(NamedTuple):
    """One read of outputs of one instance."""

    instance: str
    outputs: tuple[str, ...]
    records: bool
    """The read takes every output of the instance and is its record of the communication point."""


class Set(NamedTuple):
    """One set of inputs of one instance, from the reads of the same level."""

    target: str
    inputs: tuple[str, ...]
    sources: tuple[tuple[str, str], ...]
    """For each input, ``(instance, output)`` that feeds it: an output of a read of the same level."""


class Level(NamedTuple):
    """The reads of a level, then its sets."""

    reads: tuple[Read, ...]
    sets: tuple[Set, ...]


class Schedule(NamedTuple):
    """The exchange of one communication point: the levels in order, then the reads for the record."""

    levels: tuple[Level, ...]
    recorded_after: tuple[Read, ...]
    """The reads (every output) of the instances whose record is not a read of the levels, after the exchange."""


def exchange_levels(connections: list[Connection], feedthrough: Feedthrough) -> list[list[Connection]]:
    """Sort connections into levels: each only after those that set the inputs its output depends on.

    A connection's level is one more than the highest level of the
    connections setting an input its source output depends on (0 where
    there is none), so each level is as early as the dependencies allow.
    Raises ValueError naming the connections of an algebraic loop.
    """
    feeding = defaultdict(list)  # (instance, input) -> connections that set it
    for c in connections:
        feeding[(c.target, c.input)].append(c)
    level: dict[Connection, int] = {}

    def depth(c: Connection, trail: tuple[Connection, ...]) -> int:
        if c in level:
            return level[c]
        if c in trail:  # each connection of the trail waits for the next one: the signal flows backwards
            flow = trail[trail.index(c):][::-1]
            steps = "; ".join(f"{x.source}.{x.output} sets {x.target}.{x.input}, on which "
                              f"{after.source}.{after.output} depends"
                              for x, after in zip(flow, flow[1:] + flow[:1]))
            raise ValueError(f"algebraic loop through direct feedthrough: {steps}")
        preceding = [p for name in feedthrough[c.source].get(c.output, ())
                     for p in feeding[(c.source, name)]]
        level[c] = 1 + max((depth(p, trail + (c,)) for p in preceding), default=-1)
        return level[c]

    for c in connections:
        depth(c, ())
    levels: list[list[Connection]] = [[] for _ in range(1 + max(level.values(), default=-1))]
    for c in connections:
        levels[level[c]].append(c)
    return levels


def make_schedule(connections: list[Connection], feedthrough: Feedthrough) -> Schedule:
    """The schedule of the system: :func:`exchange_levels`, grouped into one read per source and one set
    per target in each level, and the record of every instance of ``feedthrough``.

    Reads and sets keep the order in which their instances first appear in
    the level's connections; a set's inputs are grouped by source.
    """
    unknown = sorted({name for c in connections for name in (c.source, c.target)} - set(feedthrough))
    if unknown:
        raise ValueError(f"connections name instances without declared outputs: {', '.join(unknown)}")
    levels = exchange_levels(connections, feedthrough)
    set_in = {(c.target, c.input): k for k, level in enumerate(levels) for c in level}
    last_source = {c.source: k for k, level in enumerate(levels) for c in level}
    recorded_in_levels = {
        name for name, k in last_source.items()
        if all(set_in.get((name, x), -1) < k for x in set().union(*feedthrough[name].values()))}
    scheduled = []
    for k, level in enumerate(levels):
        outputs = defaultdict(list)  # source -> the outputs read from it, in order
        for c in level:
            outputs[c.source].append(c.output)
        reads = tuple(Read(source, tuple(feedthrough[source]), True)
                      if source in recorded_in_levels and last_source[source] == k
                      else Read(source, tuple(dict.fromkeys(names)), False)
                      for source, names in outputs.items())
        wires = defaultdict(lambda: defaultdict(list))  # target -> source -> its connections
        for c in level:
            wires[c.target][c.source].append(c)
        sets = []
        for target, by_source in wires.items():
            grouped = [c for group in by_source.values() for c in group]
            sets.append(Set(target, tuple(c.input for c in grouped), tuple((c.source, c.output) for c in grouped)))
        scheduled.append(Level(reads, tuple(sets)))
    return Schedule(tuple(scheduled), tuple(Read(name, tuple(outputs), True) for name, outputs in feedthrough.items()
                                            if name not in recorded_in_levels))


def communication_steps(stop_time: float, step: float, start_time: float = 0.0) -> int:
    """The number of communication steps of length ``step`` from ``start_time`` to ``stop_time``.

    Raises ValueError for a step that is not a finite number > 0 and for a stop
    time that leaves no step.
    """
    if not (math.isfinite(step) and step > 0.0):
        raise ValueError(f"communication step = {step!r} s; it must be a finite number > 0")
    steps = int(round((stop_time - start_time) / step))
    if steps < 1:
        raise ValueError(f"stop time {stop_time!r} s leaves no step of {step!r} s after {start_time!r} s")
    return steps


def record_every(step: float, output_interval: float | None) -> int:
    """Every how many communication steps a run records: ``output_interval`` rounded to a whole number of
    steps, at least 1 (``None``: every step)."""
    return max(1, int(round((output_interval or step) / step)))
