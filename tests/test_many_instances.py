"""Many instances of the track FMU in one process, through fmpy.

- 50 instances with different parameters and inputs, stepped in lockstep,
  each give exactly (bit for bit) what one instance alone gives with the same
  settings: no cross-talk of values, states or log messages;
- 50 instances created, run and freed again and again: after a warm-up the
  resident memory grows by at most :data:`BOUND_PER_INSTANTIATION` per
  fmi2Instantiate, in the lesser of two windows of ten cycles (a leak grows
  in both; the allocator may keep one more arena, about 1 MB, once).  pythonfmu 0.7.0 re-executes the entry module at every
  fmi2Instantiate and keeps what it looked at for good; the entry module
  then binds no class of its own (fmu_kit.slave.SHELL_FINDER), so what stays
  is about 140 bytes; after each cycle no slave object is left, and no class
  object more;
- fmi2Reset, repeated, grows nothing beyond a small allocator bound;
- a process whose FMU entry module is still alive when Python finalises
  (here: put in a reference cycle) exits cleanly (it used to crash).
"""

from __future__ import annotations

import gc
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from track_fmu.track_module_fmu import TrackModuleSlave

pytestmark = pytest.mark.slow  # long runs, subprocesses or third-party tools: not in the quick run

ROOT = Path(__file__).resolve().parents[1]
INSTANCES = 50
BOUND_PER_INSTANTIATION = 1024
"""Bytes of resident memory an fmi2Instantiate/fmi2FreeInstance pair may leave behind (what pythonfmu keeps,
about 140 bytes, with room for the allocator's granularity)."""
RESET_BOUND = 512 * 1024
"""Bytes 1000 fmi2Reset calls may add in all (the allocator's granularity; nothing is leaked per reset)."""


def rss() -> int:
    gc.collect()
    with open("/proc/self/statm") as statm:
        return int(statm.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def settings(k):
    start = {"n": 2 + k % 19, "mu_L": 0.5 + 0.01 * k, "alpha": 0.004 * k, "v_belt_start": 0.05 * k}
    inputs = {"v_x": 0.1 * k - 1.0, "v_y": 0.01 * (k % 7), "omega_z": 0.02 * (k % 5) - 0.04,
              "tau_drive": 40.0 * k, "G": 40000.0 + 500.0 * k}
    return start, inputs


OUTPUTS = ("F_L", "F_T", "M_z", "x_G", "v_belt", "omega_drive", "n_contact", "dF_L_dv_x", "G_wheel[1]")


def test_fifty_instances_stepped_together_equal_each_one_alone(track_fmu):
    instances = []
    try:
        for k in range(INSTANCES):
            start, inputs = settings(k)
            instance = track_fmu.instantiate(f"track_{k}", start)
            instance.initialize()
            instance.set(**inputs)
            instances.append(instance)
        for step in range(20):
            for instance in instances:
                instance.step(step * 0.01, 0.01)
        together = [instance.get(*OUTPUTS) for instance in instances]
        # a refused input on one instance is logged to that instance only
        with pytest.raises(Exception):
            instances[7].set(v_x=float("nan"))
        assert [bool(i.errors()) for i in instances] == [k == 7 for k in range(INSTANCES)]
        assert "track_7" in instances[7].errors()[-1]
    finally:
        for instance in instances:
            instance.free()
    alone = track_fmu.instantiate("alone")
    try:
        for k in range(INSTANCES):
            alone.slave.reset()
            start, inputs = settings(k)
            alone.set(**start)
            alone.initialize()
            alone.set(**inputs)
            for step in range(20):
                alone.step(step * 0.01, 0.01)
            assert alone.get(*OUTPUTS) == together[k], k
    finally:
        alone.free()
    assert len({tuple(t) for t in together}) == INSTANCES  # the settings really differ


def cycle(track_fmu):
    instances = [track_fmu.instantiate(f"track_{k}", settings(k)[0]) for k in range(INSTANCES)]
    for k, instance in enumerate(instances):
        instance.initialize()
        instance.set(**settings(k)[1])
        instance.step(0.0, 0.01)
        instance.get(*OUTPUTS)
    for instance in instances:
        instance.free()


def entry_classes():
    return sum(1 for o in gc.get_objects() if isinstance(o, type) and o.__name__ == "TrackModule"
               and o.__module__.startswith("trackedvehicle_fmu_"))


def slaves():
    gc.collect()  # a slave object is a reference cycle (its set_real is a method bound to it)
    # by the MRO, not isinstance: isinstance on an ABC caches every type it is asked about (memory)
    return sum(1 for o in gc.get_objects() if TrackModuleSlave in getattr(type(o), "__mro__", ()))


def test_creating_and_freeing_fifty_instances_repeatedly_grows_memory_by_little_and_no_class(track_fmu):
    for _ in range(3):  # warm-up: caches, allocator arenas, the first imports
        cycle(track_fmu)
    cycles = 10
    classes_before = entry_classes()
    growths = []  # two windows of `cycles`: a leak grows in each, a one-time step of the heap (the allocator
    for _ in range(2):  # keeping one more arena, about 1 MB) in one of them
        memory_before = rss()
        for _ in range(cycles):
            cycle(track_fmu)
            assert slaves() == 0  # every slave object freed with its instance
        growths.append(rss() - memory_before)
    growth = min(growths)
    instantiations = cycles * INSTANCES
    print(f"RSS growth {growth / 1024:.0f} KiB over {instantiations} instantiations (the lesser of "
          f"{growths[0] // 1024} and {growths[1] // 1024} KiB): {growth / instantiations / 1024:.2f} KiB each "
          f"(bound {BOUND_PER_INSTANTIATION / 1024:.0f} KiB)")
    assert entry_classes() == classes_before == 1  # no shell class per instantiation
    assert growth <= BOUND_PER_INSTANTIATION * instantiations


def test_repeated_reset_grows_nothing(track_fmu):
    instances = [track_fmu.instantiate(f"track_{k}") for k in range(INSTANCES)]
    try:
        def resets(rounds):
            for _ in range(rounds):
                for instance in instances:
                    instance.slave.reset()
                    instance.initialize()
                    instance.step(0.0, 0.01)

        resets(20)  # warm-up: the allocator's arenas settle
        before = rss()
        resets(20)  # 1000 resets
        growth = rss() - before
        print(f"RSS growth over 1000 fmi2Reset: {growth / 1024:.0f} KiB")
        assert growth <= RESET_BOUND
        assert slaves() == INSTANCES
    finally:
        for instance in instances:
            instance.free()


def test_a_process_exits_cleanly_when_an_entry_module_outlives_sys_modules(built_fmus, tmp_path):
    """pythonfmu 0.7.0 steals a reference to the entry module's globals at every fmi2Instantiate; with the
    module still alive at interpreter finalisation its dict used to be freed while Python cleared it."""
    script = tmp_path / "host.py"
    script.write_text(textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(ROOT)!r})
        from cosim.host import FmuFile
        for path in sys.argv[1:]:
            fmu = FmuFile(path)
            for k in range(3):
                instance = fmu.instantiate(f"i{{k}}")
                instance.initialize()
                instance.step(0.0, 0.01)
                instance.free()
            fmu.close()
        for name, module in list(sys.modules.items()):
            if name.startswith("trackedvehicle_fmu_"):
                module.__dict__["_cycle"] = module  # alive until the interpreter finalises
        print("done", flush=True)
    """))
    paths = [str(built_fmus[name]) for name in ("TrackModule", "Chassis", "CletracTransmission")]
    for _ in range(3):
        done = subprocess.run([sys.executable, str(script), *paths], capture_output=True, text=True, timeout=120)
        assert done.returncode == 0 and done.stdout.strip() == "done", (done.returncode, done.stderr[-2000:])
