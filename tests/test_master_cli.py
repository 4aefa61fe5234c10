"""The other railcosim commands: compare, build-fmus, info, python -m master (issue 4)."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from railcosim.cli import main
from railcosim.fmu import inspect_fmu

from fmi_helpers import short_scenario_file

ROOT = Path(__file__).resolve().parents[1]


def _short(tmp_path, fmu_paths, name, k2):
    return short_scenario_file(tmp_path, fmu_paths, name, k2=k2)


def test_compare_overlays_runs(tmp_path, fmu_paths, capsys):
    outs = []
    for name, k2 in (("soft", 2.2e6), ("uniform", 1.1e8)):
        out = tmp_path / name
        assert main(["run", str(_short(tmp_path, fmu_paths, name, k2)), "--out", str(out),
                     "--quiet"]) == 0
        outs.append(str(out))
    figure = tmp_path / "cmp.png"
    assert main(["compare", *outs, "--out", str(figure)]) == 0
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["compare", str(tmp_path / "missing"), "--out", str(figure), "--force"]) == 2
    assert "no results.csv" in capsys.readouterr().err
    # the one --force rule: an existing figure is refused without it, replaced with it only
    # when railcosim wrote it
    before = figure.read_bytes()
    assert main(["compare", *outs, "--out", str(figure)]) == 2
    assert "exists" in capsys.readouterr().err and figure.read_bytes() == before
    assert main(["compare", *outs, "--out", str(figure), "--force"]) == 0
    foreign = tmp_path / "holiday.png"
    foreign.write_bytes(before.replace(b"railcosim", b"somebody"))  # a PNG not from railcosim
    assert main(["compare", *outs, "--out", str(foreign), "--force"]) == 2
    assert "not a railcosim figure" in capsys.readouterr().err
    assert b"somebody" in foreign.read_bytes()
    # a corrupt results.csv, an unwritable or a non-PNG output: one line, exit 2
    (tmp_path / "soft" / "results.csv").write_text("time,x\n0.0,1.0\n0.1,abc\n")
    assert main(["compare", outs[0], "--out", str(tmp_path / "c2.png")]) == 2
    err = capsys.readouterr().err
    assert "not a railcosim results.csv" in err and len(err.strip().splitlines()) == 1
    assert main(["compare", outs[1], "--out", str(foreign / "sub" / "c.png")]) == 2
    assert "is not a folder" in capsys.readouterr().err
    assert main(["compare", outs[1], "--out", str(tmp_path / "c.xyz")]) == 2
    assert ".png" in capsys.readouterr().err
    # another format is written, but --force never replaces it (only railcosim's marked PNG
    # is recognisable as a railcosim figure)
    assert main(["compare", outs[1], "--out", str(tmp_path / "c.svg")]) == 0
    assert main(["compare", outs[1], "--out", str(tmp_path / "c.svg"), "--force"]) == 2
    assert "not a railcosim figure" in capsys.readouterr().err
    assert not list(tmp_path.glob(".*"))  # no staging file left


def test_build_fmus_writes_both_units(tmp_path, capsys):
    assert main(["build-fmus", "--out", str(tmp_path)]) == 0
    for name in ("TrackTrain", "CatenaryPantograph"):
        info = inspect_fmu(tmp_path / f"{name}.fmu")
        assert info.model_name == name
    assert main(["build-fmus", "--out", str(tmp_path / "a+b")]) == 2  # pythonfmu crashes there
    # the one --force rule: refused without it; with it railcosim's FMUs are replaced,
    # anything else of that name is not
    assert main(["build-fmus", "--out", str(tmp_path)]) == 2
    assert "exists" in capsys.readouterr().err
    assert main(["build-fmus", "--out", str(tmp_path), "--force"]) == 0
    assert inspect_fmu(tmp_path / "TrackTrain.fmu").model_name == "TrackTrain"
    (tmp_path / "TrackTrain.fmu").write_text("my own notes")
    assert main(["build-fmus", "--out", str(tmp_path), "--force"]) == 2
    assert "not a railcosim FMU" in capsys.readouterr().err
    assert (tmp_path / "TrackTrain.fmu").read_text() == "my own notes"
    assert main(["build-fmus", "--out", str(tmp_path / "TrackTrain.fmu" / "x")]) == 2
    assert "is not a folder" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["CatenaryPantograph.fmu",
                                                          "TrackTrain.fmu"]


def test_info_lists_variables_with_units(fmu_paths, capsys):
    assert main(["info", str(fmu_paths["TrackTrain"]), str(fmu_paths["CatenaryPantograph"])]) == 0
    out = capsys.readouterr().out
    assert "TrackTrain" in out and "CatenaryPantograph" in out
    line = next(x for x in out.splitlines() if x.strip().startswith("pan1_base_z ")
                and "[m]" in x)
    assert "Real" in line


def test_python_dash_m_master(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    done = subprocess.run([sys.executable, "-m", "railcosim", "--version"], capture_output=True,
                          text=True, env=env, cwd=tmp_path)
    assert done.returncode == 0 and done.stdout.startswith("railcosim ")


def _buffered_env(**extra):
    """The environment with Python's standard streams buffered (a piped stdout is then
    block-buffered: what is not flushed before the process ends is lost)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
    env.update(extra)
    return env


def _console(code: str, tmp_path):
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=tmp_path, timeout=300, env=_buffered_env())


def test_the_command_runs_the_exit_handlers_and_skips_the_finalisation(tmp_path):
    """console() ends the process after ``main`` without finalising the interpreter: the
    exit handlers run (atexit), module teardown does not (a global's __del__ is not
    called), and the piped, block-buffered stdout still arrives whole."""
    code = f"""
import atexit
from pathlib import Path
from railcosim.cli import console
class Finalised:
    def __del__(self):
        Path({str(tmp_path / 'finalised')!r}).write_text("yes")
keep = Finalised()
atexit.register(lambda: Path({str(tmp_path / 'atexit')!r}).write_text("yes"))
console(["scenarios"])
"""
    done = _console(code, tmp_path)
    assert done.returncode == 0, done.stderr
    assert "paper-v60-soft" in done.stdout and done.stdout.endswith("\n")
    assert (tmp_path / "atexit").read_text() == "yes"
    assert not (tmp_path / "finalised").exists()


def test_the_command_waits_for_a_thread_that_still_runs(tmp_path):
    """With a non-daemon thread alive after ``main``, console() takes the normal exit,
    which lets the thread finish."""
    code = f"""
import threading, time
from pathlib import Path
from railcosim.cli import console
def late():
    time.sleep(0.5)
    Path({str(tmp_path / 'late')!r}).write_text("done")
threading.Thread(target=late).start()
console(["scenarios"])
"""
    done = _console(code, tmp_path)
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "late").read_text() == "done"


def test_a_run_through_the_command_says_everything_and_leaves_nothing(tmp_path, fmu_paths):
    """``python -m railcosim run`` (console()): the exit status, the whole summary on a
    piped stdout, the results, and no extraction folder left in the temporary folder;
    bad input still exits 2 with its message."""
    scenario = _short(tmp_path, fmu_paths, "short", 1.0e7)
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    env = _buffered_env(TMPDIR=str(tmp))
    out = tmp_path / "out"
    done = subprocess.run(
        [sys.executable, "-m", "railcosim", "run", str(scenario), "--out", str(out)],
        capture_output=True, text=True, cwd=tmp_path, env=env, timeout=300)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert lines[0].startswith("short: 150 steps") and "real-time factor" in lines[0]
    assert any(line.strip().startswith("pan1: mean") for line in lines)
    assert (out / "results.csv").is_file() and (out / "summary.json").is_file()
    assert sorted(p.name for p in tmp.iterdir()) == []
    bad = subprocess.run([sys.executable, "-m", "railcosim", "run", str(tmp_path / "no.toml")],
                         capture_output=True, text=True, cwd=tmp_path, env=env, timeout=300)
    assert bad.returncode == 2 and "no.toml" in bad.stderr


def test_the_command_runs_with_one_thread_blas_pools_unless_told(tmp_path, fmu_paths):
    """console() sizes the BLAS thread pools to one thread before numpy loads (where the
    environment does not size them): at the end of a run, with numpy, scipy and both FMUs
    loaded, the process has no thread but its own; with OPENBLAS_NUM_THREADS=2 given, the
    pools are there (numpy's and scipy's OpenBLAS each start one helper thread)."""
    scenario = _short(tmp_path, fmu_paths, "short", 1.0e7)
    code = f"""
import atexit, os, sys
from railcosim.cli import console
def count():
    assert "numpy" in sys.modules and "scipy.linalg" in sys.modules
    print("threads", len(os.listdir("/proc/self/task")), os.environ.get("OPENBLAS_NUM_THREADS"))
atexit.register(count)
console(["run", {str(scenario)!r}, "--out", {str(tmp_path / "out")!r}, "--force", "-q",
         "--lockstep"])
"""
    env = {k: v for k, v in _buffered_env().items() if k not in ("OPENBLAS_NUM_THREADS",
                                                                 "MKL_NUM_THREADS")}
    for given, expected in ((None, "1 1"), ("2", None)):
        run_env = dict(env, **({} if given is None else {"OPENBLAS_NUM_THREADS": given}))
        done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                              cwd=tmp_path, timeout=300, env=run_env)
        assert done.returncode == 0, done.stderr
        threads, value = next(line.split()[1:] for line in done.stdout.splitlines()
                              if line.startswith("threads "))
        if expected is not None:
            assert f"{threads} {value}" == expected
        else:
            assert value == given and int(threads) > 1


def test_the_helper_processes_get_one_thread_blas_pools_unless_told(monkeypatch):
    """The pipelined child and the figure workers start with OPENBLAS_NUM_THREADS and
    MKL_NUM_THREADS = 1, or with the values this process's environment gives."""
    from railcosim import pipeline_start
    from railcosim.figure_workers import FigureWorkers

    def environ(pid):
        raw = Path(f"/proc/{pid}/environ").read_bytes().split(b"\0")
        return dict(item.decode().split("=", 1) for item in raw if b"=" in item)

    for given in (None, "3"):
        monkeypatch.delenv("MKL_NUM_THREADS", raising=False)
        if given is None:
            monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
        else:
            monkeypatch.setenv("OPENBLAS_NUM_THREADS", given)
        child = pipeline_start._Child(16)
        workers = FigureWorkers(1)
        try:
            for pid in (child.process.pid, workers._workers[0].pid):
                env = environ(pid)
                assert env["OPENBLAS_NUM_THREADS"] == (given or "1")
                assert env["MKL_NUM_THREADS"] == "1"
        finally:
            child.discard()
            workers.close()
        assert "MKL_NUM_THREADS" not in os.environ   # this process's is left as it was
