"""The pipelined master (railcosim.pipeline): the vehicle unit runs ahead in a second
process.  Oracle: the lockstep Gauss–Seidel loop of the same build; the results must be
bit-identical (same floating-point operations, only the order of the two processes'
work changes)."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from railcosim.pipeline import can_pipeline
from railcosim.runner import execute, prepare
from railcosim.simulation import SimulationError

from fmi_helpers import paper_scenario

pytestmark = pytest.mark.skipif(can_pipeline() is not None,
                                reason=f"no pipelined run here: {can_pipeline()}")


_scenario = paper_scenario


@pytest.mark.parametrize("coupling", ["gauss-seidel", "jacobi"])
def test_pipelined_equals_lockstep_bit_for_bit(fmu_paths, coupling):
    # 300 steps with a ring of 1024 rows, and a longer run that wraps the ring 1.5 times
    for stop in (0.3, 1.536):
        plan = prepare(_scenario(fmu_paths, **{"run.coupling": coupling, "run.stop_time": stop}))
        lockstep = execute(plan, pipeline=False)
        pipelined = execute(plan, pipeline=True)
        assert pipelined.pipelined and not lockstep.pipelined
        assert pipelined.columns == lockstep.columns
        assert np.array_equal(pipelined.data, lockstep.data)
        assert pipelined.calculated == lockstep.calculated


def test_a_vehicle_refused_in_the_child_is_a_clean_failure(fmu_paths):
    # a stiffness step beyond the end of the track is refused by TrackTrain at
    # initialisation (the bound depends on track_length: no FMI min/max can say it, so the
    # master's range check lets it through); the child's message reaches the parent as
    # the run's failure, naming the parameter
    plan = prepare(_scenario(fmu_paths, **{"track_train.parameters.step_position": 1.0e6}))
    with pytest.raises(SimulationError, match="step_position = 1000000.0 m is not allowed"):
        execute(plan, pipeline=True)


def test_a_sigkilled_parent_leaves_no_child_and_no_files(fmu_paths, tmp_path):
    """The child dies with its parent and removes its FMU extraction folder."""
    tmpdir = tmp_path / "tmp"
    tmpdir.mkdir()
    script = tmp_path / "long_run.py"
    script.write_text(textwrap.dedent(f"""
        import os, sys
        from railcosim.runner import execute, prepare
        from railcosim.scenario import apply_overrides, load_scenario
        scenario = apply_overrides(load_scenario("paper-v60-soft"), {{
            "track_train.fmu": {str(fmu_paths["TrackTrain"])!r},
            "catenary_pantograph.fmu": {str(fmu_paths["CatenaryPantograph"])!r}}})
        def progress(done, total):
            if done >= 50 and not getattr(progress, "said", False):
                progress.said = True
                print("stepping", flush=True)
        execute(prepare(scenario), progress=progress, pipeline=True)
    """))
    env = dict(os.environ, TMPDIR=str(tmpdir))
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True,
                              env=env, cwd=tmp_path)
    try:
        assert parent.stdout.readline().strip() == "stepping"
        children = [int(p) for p in Path(f"/proc/{parent.pid}/task/{parent.pid}/children")
                    .read_text().split()]
        assert len(children) == 1
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait(10)
        deadline = time.monotonic() + 20
        while Path(f"/proc/{children[0]}").exists() and time.monotonic() < deadline:
            status = Path(f"/proc/{children[0]}/stat").read_text().split()[2] \
                if Path(f"/proc/{children[0]}/stat").exists() else "X"
            if status == "Z":  # a zombie: exited, waiting for init to reap it
                break
            time.sleep(0.05)
        stat = Path(f"/proc/{children[0]}/stat")
        assert not stat.exists() or stat.read_text().split()[2] in ("Z", "X")
        # the child removed its TrackTrain extraction; what the SIGKILLed parent itself had
        # extracted (the catenary) no process could remove
        left = [p for p in tmpdir.iterdir()
                if "TrackTrain" in (p / "modelDescription.xml").read_text()]
        assert left == []
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait()


@pytest.mark.parametrize("ring_rows", [4, 9])
def test_a_small_ring_gives_the_lockstep_numbers(fmu_paths, ring_rows):
    """The parent hands free ring slots back in batches (at most a quarter of the ring):
    with a ring far smaller than the run the child still never overwrites a row the
    parent has not read, and never waits for ever (300 steps through a 4- and a 9-row
    ring).  Oracle: the same unit stepped in this process."""
    from railcosim.fmu import inspect_fmu
    from railcosim.pipeline import PipelinedUnit
    from railcosim.simulation import FmuUnit

    info = inspect_fmu(Path(fmu_paths["TrackTrain"]))
    parameters = {"speed": 80.0}
    h, n = 1e-3, 300
    here = FmuUnit("track_train", info, parameters)
    try:
        expected = []
        for k in range(n):
            here.do_step(k * h, h)
            expected.append(np.array(here.read_outputs(), dtype=float))
    finally:
        here.close()
    def stuck(signum, frame):
        raise TimeoutError("the pipelined unit is stuck (parent and child both waiting)")

    previous = signal.signal(signal.SIGALRM, stuck)
    ahead = PipelinedUnit("track_train", info, parameters, ring_rows=ring_rows)
    try:
        signal.alarm(60)  # a deadlock fails the test instead of hanging it
        ahead.start(h, n)
        got = []
        for k in range(n):
            ahead.do_step(k * h, h)
            got.append(np.array(ahead.read_outputs(), dtype=float))
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
        ahead.close()
    assert np.array_equal(np.array(got), np.array(expected))


def test_the_child_starter_imports_only_the_standard_library():
    """`railcosim run` starts the vehicle's child before it imports numpy or FMPy:
    railcosim.pipeline_start must not pull them in (or the child starts late again)."""
    probe = ("import sys, railcosim.pipeline_start; "
             "heavy = sorted(m for m in ('numpy', 'fmpy', 'scipy', 'railcosim.fmu', "
             "'railcosim.simulation') if m in sys.modules); print(heavy)")
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                          check=True)
    assert done.stdout.strip() == "[]", done.stdout


def test_a_run_that_is_not_pipelined_ends_the_child_started_ahead(fmu_paths):
    """`railcosim run` starts the vehicle's child before it knows whether the run will be
    pipelined (a plug-in vehicle with inputs, --lockstep via the API): a lockstep run
    ends that child at once instead of leaving it idle for the whole run."""
    from railcosim import pipeline_start

    pipeline_start.prestart()
    child = pipeline_start._prestarted
    assert child is not None and child.process.poll() is None
    try:
        execute(prepare(_scenario(fmu_paths, **{"run.stop_time": 0.01})), pipeline=False)
        assert pipeline_start._prestarted is None
        assert child.process.poll() is not None
    finally:
        pipeline_start.discard_prestarted()


def test_the_early_first_step_fails_as_the_lockstep_step_does(fmu_paths):
    """The child takes the first step before the run's request; a unit that refuses it
    (0.1 m elements: the wheels would cross 0.8 elements a step) fails the run at t = 0
    with the lockstep run's message."""
    plan = prepare(_scenario(fmu_paths, **{"track_train.parameters.element_length": 0.1}))
    messages = []
    for pipeline in (False, True):
        with pytest.raises(SimulationError) as info:
            execute(plan, pipeline=pipeline)
        messages.append(str(info.value).splitlines()[0])
    assert messages[0] == messages[1]
    assert "doStep 0.000000 s -> 0.001000 s failed" in messages[1]


def test_values_before_the_run_are_those_after_initialization(fmu_paths):
    """Outputs and calculated parameters read before the run (end_time, the pantographs'
    start positions) are the values after initialization, although the child has taken
    the first step by then; a run step other than the announced one is refused."""
    from railcosim.fmu import FmuError
    from railcosim.runner import instantiate

    plan = prepare(_scenario(fmu_paths))
    lockstep = instantiate(plan, pipeline=False)
    pipelined = instantiate(plan, pipeline=True)
    try:
        time.sleep(1.0)  # the child's first step (~50 ms) is done
        vehicle, reference = pipelined["track_train"], lockstep["track_train"]
        info = plan.fmus["track_train"]
        names = [v.name for c in ("output", "calculatedParameter") for v in
                 info.of_causality(c)]
        assert "pan1_x" in names and "end_time" in names
        for name in names:
            assert vehicle.value(name) == reference.value(name), name
        with pytest.raises(FmuError, match="first step with h = 0.001"):
            vehicle.start(2e-3, 10)
    finally:
        for units in (lockstep, pipelined):
            for unit in units.values():
                unit.close()
