"""FMI 2.0 semantics and robustness of both FMUs as a foreign host sees them.

The FMI 2.0 state machine (fixed parameters not after initialization, no doStep after
terminate), FMU states that carry their parameters, bad serialized states, and the
host process surviving many instantiations and freeing what it frees.  Anything that
could crash the host runs in a child process started (and awaited) by the test.
"""
from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest

from fmi_helpers import fmu_instance
from railcosim.fmu import FmuError

TRACK = {"track_length": 60.0, "step_position": 30.0}   # small and fast, same physics
CATENARY = {"n_spans": 2}


def _child(code: str, timeout: float = 300.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True,
                          text=True, timeout=timeout)


def _steps(instance, k0, k1, h, names):
    rows = []
    for k in range(k0, k1):
        instance.do_step(k * h, h)
        rows.append([instance.get_value(n) for n in names])
    return np.array(rows)


# ------------------------------------------------------------------ FMI state machine
@pytest.mark.parametrize("unit, name, value", [("TrackTrain", "k1", -1.0),
                                               ("CatenaryPantograph", "contact_tension", 1.0)])
def test_fixed_parameter_after_initialization_is_refused(fmu_paths, unit, name, value):
    params = TRACK if unit == "TrackTrain" else CATENARY
    with fmu_instance(fmu_paths[unit], params) as inst:
        before = inst.get_value(name)
        with pytest.raises(FmuError) as info:
            inst.set_values({name: value})
        assert (f"{name} is a fixed parameter; it can only be set before "
                "exitInitializationMode, not when stepping") in str(info.value)
        assert inst.get_value(name) == before          # not echoed: nothing was stored
        inst.do_step(0.0, 1e-3)                        # and the instance is still usable


def test_calls_in_the_wrong_state_are_refused(fmu_paths):
    with fmu_instance(fmu_paths["TrackTrain"], initialize=False) as inst:
        with pytest.raises(FmuError, match="doStep at t = 0 s is not allowed when "
                                           "instantiated"):
            inst.do_step(0.0, 1e-3)
        with pytest.raises(FmuError, match="terminate is not allowed when instantiated"):
            inst.terminate()
    with fmu_instance(fmu_paths["TrackTrain"], TRACK) as inst:
        inst.do_step(0.0, 1e-3)
        inst.terminate()
        with pytest.raises(FmuError) as info:          # fmi2Discard, not fmi2OK
            inst.do_step(1e-3, 1e-3)
        assert "not allowed when terminated" in str(info.value)
        assert "DISCARD" in str(info.value)
        with pytest.raises(FmuError, match=r"pan1_base_z cannot be set \(causality output\)"):
            inst.set_values({"pan1_base_z": 1.0})
        assert inst.get_value("pan1_x") > 0.0          # get is still allowed


def test_input_after_terminate_is_refused(fmu_paths):
    with fmu_instance(fmu_paths["CatenaryPantograph"], CATENARY) as inst:
        inst.set_values({"pan1_base_z": 0.0})          # allowed while stepping
        inst.do_step(0.0, 1e-3)
        inst.terminate()
        with pytest.raises(FmuError, match="input pan1_base_z cannot be set when terminated"):
            inst.set_values({"pan1_base_z": 0.001})


# ------------------------------------------------------------------ FMU states
@pytest.mark.parametrize("unit, own, other, names", [
    ("TrackTrain", TRACK, dict(TRACK, k2=6.6e6, speed=40.0),
     ["pan1_base_z", "rail_deflection_leading_wheel", "body_bounce_acc"]),
    ("CatenaryPantograph", CATENARY, dict(CATENARY, contact_tension=15000.0, speed=50.0),
     ["pan1_contact_force", "pan1_head_z"]),
])
def test_state_restores_the_parameters_it_was_made_with(fmu_paths, unit, own, other, names):
    # Oracle: the instance the state came from, continued; bit-identical.  Before the
    # parameters were part of the restore, the other instance reported the state's
    # parameter values but simulated with its own (continuation off by ~50 % / ~26 %).
    h = 1e-3
    with fmu_instance(fmu_paths[unit], other, name="source") as source:
        _steps(source, 0, 40, h, names)
        state = source.get_state_bytes()
        expected = _steps(source, 40, 80, h, names)
    with fmu_instance(fmu_paths[unit], own, name="target") as target:
        _steps(target, 0, 5, h, names)
        target.set_state_bytes(state)
        for key, value in other.items():
            assert target.get_value(key) == pytest.approx(value, rel=0, abs=0)
        assert np.array_equal(_steps(target, 40, 80, h, names), expected)


def test_state_of_another_fmu_is_refused_and_the_instance_is_unchanged(fmu_paths):
    with fmu_instance(fmu_paths["CatenaryPantograph"], CATENARY) as cat:
        cat.do_step(0.0, 1e-3)
        foreign = cat.get_state_bytes()
    with fmu_instance(fmu_paths["TrackTrain"], TRACK) as inst:
        _steps(inst, 0, 10, 1e-3, ["pan1_base_z"])
        before = inst.get_state_bytes()
        with pytest.raises(FmuError, match="the state is one of CatenaryPantograph, not of "
                                           "TrackTrain"):
            inst.set_state_bytes(foreign)
        assert inst.get_state_bytes() == before


@pytest.mark.parametrize("unit", ["TrackTrain", "CatenaryPantograph"])
def test_bad_serialized_states_are_refused_and_the_host_survives(fmu_paths, unit):
    # pythonfmu releases the class, the instance and its log queue after an exception in
    # fmi2DeSerializeFMUstate; two of them used to crash the host at its next call.
    params = TRACK if unit == "TrackTrain" else CATENARY
    result = _child(f"""
        import io
        import numpy as np
        from railcosim.fmu import FmuError, FmuInstance, inspect_fmu
        inst = FmuInstance(inspect_fmu({str(fmu_paths[unit])!r}), "u")
        inst.initialize({params!r}, 0.0, None)
        inst.do_step(0.0, 1e-3)
        good = inst.get_state_bytes()
        other = io.BytesIO()
        np.savez(other, x=np.zeros(3))             # an .npz, but not an FMU state
        damaged = good[:200] + bytes(64) + good[264:]
        for bad in [b"", b"not a state", good[:len(good) // 2], damaged,
                    other.getvalue()] * 3:
            try:
                inst.set_state_bytes(bad)
            except FmuError as exc:
                assert "the serialized state is not valid" in str(exc), str(exc)
            else:
                raise SystemExit("a bad state was accepted")
        inst.set_state_bytes(good)
        inst.do_step(1e-3, 1e-3)
        inst.close()
        print("survived")
    """)
    assert result.returncode == 0, result.stderr[-2000:]
    assert "survived" in result.stdout


# ------------------------------------------------------------------ the host process
def test_many_instantiations_in_one_process_exit_cleanly(fmu_paths):
    # pythonfmu's class finder releases a borrowed reference to the slave module's
    # __dict__ at every instantiation; without fmi_support's compensation the dictionary
    # is freed while in use after a few dozen instantiations (heap corruption, abort).
    result = _child(f"""
        from railcosim.fmu import FmuInstance, inspect_fmu
        infos = [inspect_fmu({str(fmu_paths["TrackTrain"])!r}),
                 inspect_fmu({str(fmu_paths["CatenaryPantograph"])!r})]
        for k in range(60):
            for info in infos:
                FmuInstance(info, "u").close()
        print("done")
    """)
    assert result.returncode == 0, (result.returncode, result.stderr[-2000:])
    assert result.stdout.strip() == "done"


MEMORY = """
import gc, sys
from railcosim.fmu import FmuInstance, inspect_fmu

def rss_mb():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096 / 1e6

info = inspect_fmu(sys.argv[1])
n, rss, live = int(sys.argv[2]), [], []
for k in range(n):
    inst = FmuInstance(info, "u")
    inst.initialize({"n_spans": 4}, 0.0, None)
    for s in range(10):
        inst.do_step(s * 1e-3, 1e-3)
    inst.close()
    # counted before any collection: what freeInstance itself released
    live.append(sum(type(o).__name__ == "CatenaryPantographModel" for o in gc.get_objects()))
    rss.append(rss_mb())
print(max(live), (rss[-1] - rss[9]) / (n - 10))
"""


def test_catenary_memory_is_flat_over_instantiate_free_cycles(fmu_paths):
    # Before: the slave sat in reference cycles (pythonfmu's and our getter closures), so a
    # freed instance and its model lived until a full garbage collection: ~0.26-0.44 MB
    # RSS per cycle.  Bound: no model alive after freeInstance, and < 0.1 MB per cycle
    # over cycles 10..50 (measured 0.02 MB: what pythonfmu itself leaks per instantiate).
    result = subprocess.run([sys.executable, "-c", MEMORY, str(fmu_paths["CatenaryPantograph"]),
                             "50"], capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-2000:]
    live, per_cycle = result.stdout.split()
    assert int(live) == 0
    assert float(per_cycle) < 0.1, per_cycle


@pytest.mark.parametrize("unit", ["TrackTrain", "CatenaryPantograph"])
def test_the_fmu_carries_checked_bytecode_of_its_python_sources(fmu_paths, unit, tmp_path):
    """Every .py in the FMU's resources has a checked-hash .pyc for this interpreter
    beside it (the hash of exactly that source: Python uses it instead of compiling), and
    a source edited after the build is imported as edited, not from the stale bytecode."""
    import importlib.util
    import zipfile

    tag = sys.implementation.cache_tag
    with zipfile.ZipFile(fmu_paths[unit]) as archive:
        names = set(archive.namelist())
        sources = [n for n in names if n.startswith("resources/") and n.endswith(".py")]
        assert len(sources) > 10
        for name in sources:
            folder, _, file = name.rpartition("/")
            pyc = archive.read(f"{folder}/__pycache__/{file[:-3]}.{tag}.pyc")
            assert pyc[:4] == importlib.util.MAGIC_NUMBER, name
            assert int.from_bytes(pyc[4:8], "little") == 0b11, name  # hash-based, checked
            assert pyc[8:16] == importlib.util.source_hash(archive.read(name)), name
    # a source edited after the build is not served from the stale bytecode
    done = _child(f"""
        import sys, zipfile, pathlib
        folder = pathlib.Path({str(tmp_path)!r}) / "x"
        zipfile.ZipFile({str(fmu_paths[unit])!r}).extractall(folder)
        resources = folder / "resources"
        package = next(p for p in resources.iterdir() if p.is_dir() and p.name.endswith("_physics"))
        errors = package / "errors.py"
        errors.write_text(errors.read_text() + "\\nEDITED = True\\n")
        sys.path.insert(0, str(resources))
        import importlib
        module = importlib.import_module(package.name + ".errors")
        print(getattr(module, "EDITED", False))
    """)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "True"
