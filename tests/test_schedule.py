"""The exchange schedule on its own: hand-made wirings and the vehicle's, checked by walking the schedule.

:func:`check_order` replays a schedule step by step, knowing only the
connections and the feedthrough, and asserts what Gauss-Seidel needs: no
output is read before every connected input it depends on is set in that
step, every connection is carried out once from a read of the same level,
and every instance is recorded once, with every output, where no later set
changes them.
"""

from __future__ import annotations

import pytest
from fmpy import read_model_description

from cosim.host import declared_feedthrough
from cosim.schedule import Read, Schedule, exchange_levels, make_schedule
from cosim.system import Connection
from track_cosim.vehicle import SYSTEMS


def check_order(schedule: Schedule, connections: list[Connection], feedthrough: dict) -> None:
    """Assert the order property and the completeness of ``schedule`` by replaying one communication point."""
    connected = {(c.target, c.input) for c in connections}
    wires = {(c.source, c.output, c.target, c.input) for c in connections}
    done: set[tuple[str, str]] = set()  # (instance, input) set so far in this step
    carried_out = []
    records: dict[str, tuple[int, Read]] = {}
    for k, level in enumerate(schedule.levels):
        read_now = set()
        assert len({r.instance for r in level.reads}) == len(level.reads), "one read per instance and level"
        for read in level.reads:
            set_here = {x for instance, x in done if instance == read.instance}
            for output in read.outputs:
                waiting = {x for x in feedthrough[read.instance][output] if (read.instance, x) in connected} - set_here
                assert not waiting, f"{read.instance}.{output} read in level {k} before {sorted(waiting)} are set"
                read_now.add((read.instance, output))
            if read.records:
                assert read.instance not in records, f"{read.instance} recorded twice"
                records[read.instance] = (k, read)
        for wiring in level.sets:
            assert len(wiring.inputs) == len(wiring.sources)
            for name, (source, output) in zip(wiring.inputs, wiring.sources):
                assert (source, output) in read_now, f"{source}.{output} is not read in level {k}"
                assert (source, output, wiring.target, name) in wires, f"no connection to {wiring.target}.{name}"
                carried_out.append((source, output, wiring.target, name))
        done |= {(wiring.target, name) for wiring in level.sets for name in wiring.inputs}
    assert sorted(carried_out) == sorted(wires), "every connection carried out exactly once"
    for read in schedule.recorded_after:
        assert read.records and read.instance not in records, f"{read.instance} recorded twice"
        records[read.instance] = (len(schedule.levels), read)
    assert set(records) == set(feedthrough), "every instance recorded"
    for instance, (k, read) in records.items():
        assert set(read.outputs) == set(feedthrough[instance]), f"{instance}'s record holds every output"
        later = {(wiring.target, name) for level in schedule.levels[k:] for wiring in level.sets
                 for name in wiring.inputs}
        feeding = set().union(*feedthrough[instance].values())
        assert not {(instance, x) for x in feeding} & later, f"{instance} recorded before an input it feeds is set"


def level_of(schedule: Schedule) -> dict[Connection, int]:
    """The level in which each connection is carried out."""
    return {Connection(source, output, wiring.target, name): k for k, level in enumerate(schedule.levels)
            for wiring in level.sets for name, (source, output) in zip(wiring.inputs, wiring.sources)}


def test_a_feedthrough_chain_takes_one_level_per_link_and_each_record_is_a_read_of_the_exchange():
    # a -> b -> c -> d, each of b, c, d passing its input straight through
    wires = [Connection("a", "y", "b", "u"), Connection("b", "y", "c", "u"), Connection("c", "y", "d", "u")]
    feedthrough = {"a": {"y": set()}, "b": {"y": {"u"}}, "c": {"y": {"u"}}, "d": {"y": {"u"}}}
    schedule = make_schedule(wires, feedthrough)
    check_order(schedule, wires, feedthrough)
    assert level_of(schedule) == {wires[0]: 0, wires[1]: 1, wires[2]: 2}
    assert [[(r.instance, r.records) for r in level.reads] for level in schedule.levels] == [
        [("a", True)], [("b", True)], [("c", True)]]
    assert schedule.recorded_after == (Read("d", ("y",), True),)  # a sink is read after the exchange


def test_the_chain_in_reverse_order_of_connections_gives_the_same_levels():
    wires = [Connection("c", "y", "d", "u"), Connection("b", "y", "c", "u"), Connection("a", "y", "b", "u")]
    feedthrough = {"a": {"y": set()}, "b": {"y": {"u"}}, "c": {"y": {"u"}}, "d": {"y": {"u"}}}
    schedule = make_schedule(wires, feedthrough)
    check_order(schedule, wires, feedthrough)
    assert level_of(schedule) == {wires[2]: 0, wires[1]: 1, wires[0]: 2}


def test_a_feedthrough_loop_is_refused_naming_every_connection_of_it():
    wires = [Connection("a", "y", "b", "u"), Connection("b", "z", "a", "x")]
    with pytest.raises(ValueError, match="algebraic loop") as refused:
        make_schedule(wires, {"a": {"y": {"x"}}, "b": {"z": {"u"}}})
    message = str(refused.value)
    assert "a.y sets b.u" in message and "b.z sets a.x" in message, message


def test_a_loop_of_three_behind_a_chain_names_the_loop_only():
    wires = [Connection("s", "y", "a", "w"), Connection("a", "y", "b", "u"), Connection("b", "y", "c", "u"),
             Connection("c", "y", "a", "x")]
    feedthrough = {"s": {"y": set()}, "a": {"y": {"x", "w"}}, "b": {"y": {"u"}}, "c": {"y": {"u"}}}
    with pytest.raises(ValueError) as refused:
        make_schedule(wires, feedthrough)
    message = str(refused.value)
    assert ("b.y sets c.u, on which c.y depends; c.y sets a.x, on which a.y depends; "
            "a.y sets b.u, on which b.y depends") in message and "s.y" not in message, message


def test_a_ring_broken_by_an_output_without_feedthrough_is_gauss_seidel():
    # a.y holds (no feedthrough), b.z passes b.u through: a is read, b set, b read, a set
    wires = [Connection("a", "y", "b", "u"), Connection("b", "z", "a", "x")]
    feedthrough = {"a": {"y": set()}, "b": {"z": {"u"}}}
    schedule = make_schedule(wires, feedthrough)
    check_order(schedule, wires, feedthrough)
    assert level_of(schedule) == {wires[0]: 0, wires[1]: 1}
    assert schedule.recorded_after == ()  # a's outputs do not depend on x: its read in level 0 is its record
    assert exchange_levels(wires, feedthrough) == [[wires[0]], [wires[1]]]


def test_an_instance_whose_other_output_depends_on_an_input_set_later_is_recorded_after_the_exchange():
    # a.y (no feedthrough) feeds b; a.w depends on a.x, which b sets in the next level
    wires = [Connection("a", "y", "b", "u"), Connection("b", "z", "a", "x")]
    feedthrough = {"a": {"y": set(), "w": {"x"}}, "b": {"z": {"u"}}}
    schedule = make_schedule(wires, feedthrough)
    check_order(schedule, wires, feedthrough)
    assert schedule.levels[0].reads == (Read("a", ("y",), False),)  # only what the connection needs
    assert schedule.recorded_after == (Read("a", ("y", "w"), True),)


def test_one_read_per_source_and_one_set_per_target_in_a_level_with_inputs_grouped_by_source():
    wires = [Connection("a", "y1", "c", "u1"), Connection("b", "y", "c", "u2"), Connection("a", "y2", "c", "u3"),
             Connection("a", "y1", "d", "u")]
    feedthrough = {"a": {"y1": set(), "y2": set()}, "b": {"y": set()}, "c": {"z": set()}, "d": {"z": set()}}
    schedule = make_schedule(wires, feedthrough)
    check_order(schedule, wires, feedthrough)
    (level,) = schedule.levels
    assert [r.instance for r in level.reads] == ["a", "b"]
    (to_c, to_d) = level.sets
    assert to_c.target == "c" and to_c.inputs == ("u1", "u3", "u2")
    assert to_c.sources == (("a", "y1"), ("a", "y2"), ("b", "y"))
    assert to_d.inputs == ("u",) and to_d.sources == (("a", "y1"),)


def test_a_connection_naming_an_instance_without_declared_outputs_is_refused():
    with pytest.raises(ValueError, match="ghost"):
        make_schedule([Connection("a", "y", "ghost", "u")], {"a": {"y": set()}})


def test_an_output_without_declared_dependencies_depends_on_every_input(tmp_path):
    xml = tmp_path / "modelDescription.xml"
    xml.write_text(
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<fmiModelDescription fmiVersion="2.0" modelName="m" guid="{00000000-0000-0000-0000-000000000000}">\n'
        '  <CoSimulation modelIdentifier="m"/>\n  <ModelVariables>\n'
        '    <ScalarVariable name="u1" valueReference="0" causality="input"><Real start="0"/></ScalarVariable>\n'
        '    <ScalarVariable name="u2" valueReference="1" causality="input"><Real start="0"/></ScalarVariable>\n'
        '    <ScalarVariable name="y1" valueReference="2" causality="output"><Real/></ScalarVariable>\n'
        '    <ScalarVariable name="y2" valueReference="3" causality="output"><Real/></ScalarVariable>\n'
        '    <ScalarVariable name="y3" valueReference="4" causality="output"><Real/></ScalarVariable>\n'
        '  </ModelVariables>\n  <ModelStructure>\n    <Outputs>\n'
        '      <Unknown index="3" dependencies="2"/>\n      <Unknown index="4" dependencies=""/>\n'
        '      <Unknown index="5"/>\n    </Outputs>\n  </ModelStructure>\n</fmiModelDescription>\n')
    assert declared_feedthrough(read_model_description(str(xml))) == {"y1": {"u2"}, "y2": set(), "y3": {"u1", "u2"}}


@pytest.mark.parametrize("name", sorted(SYSTEMS))
def test_the_vehicle_s_schedule_keeps_the_order_and_records_without_extra_reads(built_fmus, name):
    instances, wires = SYSTEMS[name]
    feedthrough = {instance: declared_feedthrough(read_model_description(str(built_fmus[identifier])))
                   for instance, identifier in instances.items()}
    schedule = make_schedule(wires, feedthrough)
    check_order(schedule, wires, feedthrough)
    # each level as early as the feedthrough allows: one more than the latest level feeding its source output
    levels = level_of(schedule)
    for c in wires:
        feeding = [levels[p] for p in wires if p.target == c.source and p.input in feedthrough[c.source][c.output]]
        assert levels[c] == 1 + max(feeding, default=-1), c
    # every instance's record is one of the exchange's reads but the chassis's: its accelerations depend on
    # the ground forces (directly in Model Exchange), set after its exchange read
    assert [read.instance for read in schedule.recorded_after] == ["chassis"]


def test_the_replay_refuses_a_schedule_that_reads_too_early_or_leaves_a_connection_out():
    wires = [Connection("a", "y", "b", "u"), Connection("b", "y", "c", "u")]
    feedthrough = {"a": {"y": set()}, "b": {"y": {"u"}}, "c": {"y": {"u"}}}
    schedule = make_schedule(wires, feedthrough)
    swapped = Schedule(schedule.levels[::-1], schedule.recorded_after)
    with pytest.raises(AssertionError, match="b.y read in level 0 before"):
        check_order(swapped, wires, feedthrough)
    early = Schedule(schedule.levels[:1], (Read("b", ("y",), True),) + schedule.recorded_after)
    with pytest.raises(AssertionError, match="every connection"):
        check_order(early, wires, feedthrough)
    (first, second) = schedule.levels
    c_read_early = Schedule((first._replace(reads=first.reads + (Read("c", ("y",), True),)), second), ())
    with pytest.raises(AssertionError, match=r"c.y read in level 0 before \['u'\]"):
        check_order(c_read_early, wires, feedthrough)
