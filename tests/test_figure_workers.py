"""The run's figures drawn in warm helper processes (railcosim.figure_workers) and the
vehicle's pipelined child started before the run's checks (pipeline.prestart).

Oracles: the same figure functions called in this process (the files must be the same
bytes); the process table (nothing may be left running, after a SIGKILL of the parent
too); the output folder (a failed figure leaves nothing behind)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from railcosim import plots
from railcosim.figure_workers import FigureWorkers, available

from fmi_helpers import short_scenario_file

pytestmark = pytest.mark.skipif(available() is not None,
                                reason=f"no figure workers here: {available()}")


def _columns(n=2000, pan2=False):
    t = np.arange(n) * 1e-3
    cols = {"time": t, "pan1_base_z": 1e-3 * np.sin(7 * t), "pan1_base_vz": 7e-3 * np.cos(7 * t),
            "pan1_base_az": -0.049 * np.sin(7 * t), "monitor_uplift": 0.02 * np.sin(3 * t),
            "pan1_head_z": 0.01 * np.sin(5 * t), "pan1_contact_force": 120 + 20 * np.sin(40 * t),
            "pan1_x": 10.0 + 60.0 * t}
    if pan2:
        cols.update({"pan2_head_z": cols["pan1_head_z"] + 1e-3,
                     "pan2_contact_force": cols["pan1_contact_force"] - 5.0})
    return cols


def _alive(pid: int) -> bool:
    stat = Path(f"/proc/{pid}/stat")
    try:
        return stat.read_text().split()[2] not in ("Z", "X")
    except OSError:
        return False


def _children(pid: int):
    return [int(p) for p in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]


def _command_line(pid: int) -> str:
    return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()


@pytest.mark.parametrize("pan2", [False, True])
def test_workers_draw_the_same_bytes_as_this_process(tmp_path, pan2):
    summary = {"pan1": {"window_t_s": [0.5, 1.5]},
               "scenario": {"lowpass_hz": 20.0, "filter_order": 4,
                            "parameters": {"track_train": {"step_position": 40.0}}}}
    here, there, third = tmp_path / "here", tmp_path / "there", tmp_path / "third"
    here.mkdir(), there.mkdir(), third.mkdir()
    cols = _columns(pan2=pan2)
    local = plots.run_figures(cols, "case", here, True, summary)
    with FigureWorkers() as workers:
        pids = [w.pid for w in workers._workers]
        assert workers.ready(timeout=120.0)  # else start_figures would draw here
        remote = plots.run_figures(cols, "case", there, True, summary, workers=workers)
        # a second batch on the same warm workers (the fixed-base case: fig6 only)
        again = plots.run_figures(cols, "again", third, False, summary, workers=workers)
    assert [p.name for p in local] == [p.name for p in remote] == ["fig5.png", "fig6.png"]
    for a, b in zip(local, remote):
        assert a.read_bytes() == b.read_bytes()
    assert [p.name for p in again] == ["fig6.png"]
    assert not any(_alive(pid) for pid in pids)  # close() ended both workers


class _Record:
    """What write_results needs of a run's record: its columns and data."""
    columns = ["time", "pan1_base_z"]
    data = np.column_stack([np.arange(3) * 1e-3, np.zeros(3)])


def test_a_failing_figure_is_reported_and_the_staging_folder_removed(tmp_path):
    from railcosim.results import write_results

    cols = _columns()
    cols["pan1_contact_force"] = cols["pan1_contact_force"][:10]  # x and y lengths differ
    with FigureWorkers() as workers:
        assert workers.ready(timeout=120.0)
        finish = plots.start_figures(cols, "bad", tmp_path, True, None, workers=workers)
        with pytest.raises(RuntimeError, match="drawing _fig6 failed"):
            finish()
        # the workers survive a failed job: the next one draws
        good = plots.run_figures(_columns(), "good", tmp_path, True, None, workers=workers)
        assert [p.name for p in good] == ["fig5.png", "fig6.png"]
        # through write_results: nothing of the failed write is left, no out folder either
        out = tmp_path / "out"
        with pytest.raises(RuntimeError, match="drawing _fig6 failed"):
            write_results(out, _Record(), {"schema_version": 1},
                          lambda folder: plots.start_figures(cols, "bad", folder, True, None,
                                                             workers=workers), overlap=True)
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".out")] == []


def test_workers_not_ready_leave_the_drawing_to_this_process(tmp_path):
    # a worker still importing (no idle CPU during the run): the figures are drawn here
    with FigureWorkers() as workers:
        for worker in workers._workers:
            os.kill(worker.pid, signal.SIGSTOP)  # frozen before it could say ready
        try:
            assert not workers.ready()
            written = plots.run_figures(_columns(), "here", tmp_path, True, None,
                                        workers=workers)
        finally:
            for worker in workers._workers:
                os.kill(worker.pid, signal.SIGCONT)
    assert [p.name for p in written] == ["fig5.png", "fig6.png"]


def test_a_dead_worker_is_an_error_not_a_hang(tmp_path):
    with FigureWorkers() as workers:
        victim = workers._workers[1]
        victim.kill()
        victim.wait()
        with pytest.raises(RuntimeError, match="figure worker .* (ended|is gone)"):
            workers.draw(plots.figure_jobs(_columns(), "x", tmp_path, True, None))


@pytest.mark.parametrize("lockstep", [False, True])
def test_a_sigkilled_command_leaves_no_helper_process(fmu_paths, tmp_path, lockstep):
    """`railcosim run` starts the pipelined child and one figure worker before its checks
    (with --lockstep: no child, and a second figure worker once the scenario is loaded);
    a SIGKILL of the command (after it has started stepping) ends them all."""
    env = dict(os.environ, RAILCOSIM_CACHE=os.environ.get("RAILCOSIM_CACHE", ""))
    command = [sys.executable, "-m", "railcosim", "run", "paper-v60-soft",
               "--set", f"track_train.fmu={fmu_paths['TrackTrain']}",
               "--set", f"catenary_pantograph.fmu={fmu_paths['CatenaryPantograph']}",
               "--out", str(tmp_path / "out")] + (["--lockstep"] if lockstep else [])
    parent = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                              cwd=tmp_path, env=env)
    try:
        # the progress lines show the run stepping (no tty: a line every 10 %)
        line = parent.stderr.readline().decode()
        assert "%" in line, line
        helpers = _children(parent.pid)
        commands = [_command_line(p) for p in helpers]
        workers = [c for c in commands if "railcosim.figure_workers" in c]
        children = [c for c in commands if "railcosim.pipeline" in c]
        assert len(helpers) == 2, commands
        assert (len(children), len(workers)) == ((0, 2) if lockstep else (1, 1)), commands
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait(10)
        deadline = time.monotonic() + 20
        while any(_alive(p) for p in helpers) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not any(_alive(p) for p in helpers)
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait()
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("helpers", ["1", "0"])
def test_bad_input_after_the_helpers_started_leaves_none_and_is_quick(tmp_path, helpers):
    """A value only prepare() refuses (out of the FMU's range) comes after the helpers
    started: they are ended at once (killed while still importing), exit 2.  With
    RAILCOSIM_HELPERS=0 none is started."""
    script = tmp_path / "probe.py"
    script.write_text(textwrap.dedent("""
        import subprocess, sys, time
        import railcosim.cli as cli
        started = []
        real = subprocess.Popen
        def spy(*a, **k):
            p = real(*a, **k)
            if any(m in " ".join(map(str, a[0])) for m in ("railcosim.pipeline",
                                                           "railcosim.figure_workers")):
                started.append(p)
            return p
        subprocess.Popen = spy
        begin = time.perf_counter()
        code = cli.main(["run", "paper-v60-soft", "--set", "track_train.parameters.k1=-1.0",
                         "--out", sys.argv[1]])
        took = time.perf_counter() - begin
        print(code, len(started), sum(p.poll() is None for p in started), round(took, 2))
    """))
    done = subprocess.run([sys.executable, str(script), str(tmp_path / "out")],
                          capture_output=True, text=True, timeout=120,
                          env=dict(os.environ, RAILCOSIM_HELPERS=helpers))
    code, started, running, took = done.stdout.split()
    assert code == "2", done.stderr
    assert "k1 = -1.0 is not allowed" in done.stderr
    # the pipelined child and one figure worker
    assert int(started) == (2 if helpers == "1" else 0) and int(running) == 0
    assert float(took) < 5.0
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("pipeline", [None, False])
def test_the_api_draws_in_figure_workers_with_the_same_bytes(tmp_path, fmu_paths, pipeline):
    """railcosim.run(..., out=...) in a fresh process starts the command's figure
    processes (one for a pipelined run, two otherwise), ends them before it returns, and
    writes the figures it writes without them (RAILCOSIM_HELPERS=0) byte for byte."""
    scenario = short_scenario_file(tmp_path, fmu_paths, stop_time=0.3)
    script = tmp_path / "probe.py"
    script.write_text(textwrap.dedent(f"""
        import os, subprocess, sys
        started = []
        real = subprocess.Popen
        def spy(*a, **k):
            p = real(*a, **k)
            if "railcosim.figure_workers" in " ".join(map(str, a[0])):
                started.append(p)
            return p
        subprocess.Popen = spy
        import railcosim
        railcosim.run(sys.argv[1], out=sys.argv[2], pipeline={pipeline!r})
        me = os.getpid()
        left = open(f"/proc/{{me}}/task/{{me}}/children").read().split()
        print(len(started), sum(p.poll() is None for p in started), len(left))
    """))
    outs = {}
    for helpers in ("1", "0"):
        outs[helpers] = tmp_path / f"out{helpers}"
        done = subprocess.run([sys.executable, str(script), str(scenario), str(outs[helpers])],
                              capture_output=True, text=True, timeout=300,
                              env=dict(os.environ, RAILCOSIM_HELPERS=helpers))
        assert done.returncode == 0, done.stderr
        started, running, left = map(int, done.stdout.split())
        expected = (1 if pipeline is None else 2) if helpers == "1" else 0
        assert (started, running, left) == (expected, 0, 0)
    for name in ("fig5.png", "fig6.png"):
        assert (outs["1"] / name).read_bytes() == (outs["0"] / name).read_bytes()
