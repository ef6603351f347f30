"""The master's exchange order and the scenario signals (no FMUs needed)."""

import pytest

from cosim.schedule import exchange_levels
from track_cosim.scenario import available, load, signal
from track_cosim.vehicle import INSTANCES, Connection, connections


def test_outputs_are_read_only_after_the_inputs_they_depend_on_are_set():
    wires = [Connection("a", "y", "b", "u"), Connection("b", "z", "c", "w"), Connection("c", "q", "a", "x")]
    feedthrough = {"a": {"y": set()}, "b": {"z": {"u"}}, "c": {"q": {"w"}}}
    levels = exchange_levels(wires, feedthrough)
    assert levels == [[wires[0]], [wires[1]], [wires[2]]]


def test_independent_connections_share_the_first_level():
    wires = [Connection("a", "y", "b", "u"), Connection("b", "z", "a", "x")]
    assert exchange_levels(wires, {"a": {"y": set()}, "b": {"z": set()}}) == [wires]


def test_an_algebraic_loop_is_reported():
    wires = [Connection("a", "y", "b", "u"), Connection("b", "z", "a", "x")]
    with pytest.raises(ValueError, match="algebraic loop"):
        exchange_levels(wires, {"a": {"y": {"x"}}, "b": {"z": {"u"}}})


def test_vehicle_wiring_connects_every_input_at_most_once_and_only_known_instances():
    wires = connections()
    targets = [(c.target, c.input) for c in wires]
    assert len(targets) == len(set(targets))
    assert {c.source for c in wires} | {c.target for c in wires} == set(INSTANCES)
    # per side: chassis -> track 5, track -> chassis 12, track -> transmission 2, transmission -> track 5 (the
    # torque, its two slopes and the two speeds it was solved for), tracks -> track 2 (the speeds now)
    assert len(wires) == 2 * (5 + 12 + 2 + 5 + 2)


def test_table_signal_interpolates_holds_and_steps():
    s = signal("x", {"table": [[0.0, 0.0], [1.0, 10.0], [1.0, 20.0], [3.0, 20.0]]})
    assert [s(t) for t in (-1.0, 0.0, 0.5, 0.999, 1.0, 2.0, 5.0)] == [0.0, 0.0, 5.0, pytest.approx(9.99), 20.0, 20.0, 20.0]
    assert signal("y", 3)(123.0) == 3.0
    with pytest.raises(ValueError, match="input z"):
        signal("z", {"table": [[1.0, 0.0], [0.0, 1.0]]})


def test_every_shipped_scenario_loads():
    assert {"straight", "brake-steer", "velocity-steer"} <= set(available())
    for name in available():
        scenario = load(name)
        assert scenario.stop_time > 0 and scenario.step > 0 and scenario.description
        scenario.signals()
