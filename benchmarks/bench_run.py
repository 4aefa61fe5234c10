"""Benchmark of the whole `railcosim run` command (issue 12's end-to-end targets).

    python benchmarks/bench_run.py [SCENARIO] [--runs 5]

Prints, for SCENARIO (default paper-v60-soft), min and median over --runs runs:

* the whole command as a process (`railcosim run SCENARIO --out TMP --force -q`), wall
  seconds per simulated second (the end-to-end real-time factor), pipelined (the default
  with a second core) and `--lockstep`;
* a phase breakdown measured inside one fresh interpreter per run, doing what the command
  does (one-thread BLAS pools, the vehicle's pipelined child and one figure process
  started first, before the imports; `--lockstep`: no child and two figure processes),
  and once with everything in one
  process (lockstep, figures drawn in it): imports, `prepare` (build check, scenario and
  FMU checks), `execute` split into the stepping loop and the rest (instantiate,
  initialise, free), `summarise`, the figures (with figure processes: from sending the
  jobs, before results.csv is written, to the last figure done; in one process: drawing
  them, matplotlib's import included) and the whole write (results.csv, summary.json,
  figures, publishing); start-up = imports + prepare + (execute - loop).

Nothing is asserted: the figures go into the closing notes and the README.  The machine
is noisy: quote medians and ratios taken in one run of this script.
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

PHASES = r"""
import json, os, sys, time
t0 = time.perf_counter()
if {workers}:  # as the command does (cli.console): one-thread BLAS pools, before numpy loads
    from railcosim.pipeline_start import single_thread_blas
    single_thread_blas(os.environ)
workers = None
if {workers}:  # as the command does: the helper processes start first, before the imports
    from railcosim.figure_workers import FigureWorkers
    from railcosim.pipeline_start import prestart
    if {pipeline} is not False:
        prestart()
    workers = FigureWorkers(1 if {pipeline} is not False else 2)
from railcosim.runner import execute, has_vehicle, prepare, summarise
from railcosim.scenario import load_scenario
from railcosim.results import write_results
from railcosim.plots import start_figures
t1 = time.perf_counter()
scenario = load_scenario(sys.argv[1])
plan = prepare(scenario)
t2 = time.perf_counter()
result = execute(plan, pipeline={pipeline})
t3 = time.perf_counter()
summary = summarise(plan, result)
t4 = time.perf_counter()
marks = {{}}
def figures(folder):
    marks["start"] = time.perf_counter()
    columns = {{name: result.data[:, i] for i, name in enumerate(result.columns)}}
    finish = start_figures(columns, plan.scenario.name, folder, moving_base=has_vehicle(plan),
                           summary=summary, workers=workers)
    def wait():
        marks["wait"] = time.perf_counter()
        finish()
        marks["end"] = time.perf_counter()
    return wait
write_results(__import__("pathlib").Path(sys.argv[2]), result, summary, figures, force=True,
              overlap=True)
t5 = time.perf_counter()
if workers is not None:
    workers.close()
# figures: with workers from sending them (before results.csv is written) to the last one
# done; in this process the drawing after results.csv and summary.json
figures_s = marks["end"] - (marks["wait"] if workers is None else marks["start"])
print(json.dumps({{"imports": t1 - t0, "prepare": t2 - t1, "execute": t3 - t2,
                  "loop": result.wall_seconds, "summarise": t4 - t3,
                  "figures": figures_s, "write": t5 - t4,
                  "simulated": result.n_steps * result.step, "n_steps": result.n_steps,
                  "pipelined": result.pipelined,
                  "dostep_us": summary["performance"]["unit_dostep_us_per_step"],
                  "exchange_us": summary["performance"]["unit_get_set_us_per_step"],
                  "master_us": summary["performance"]["master_own_us_per_step"]}}))
"""


def _row(label: str, values, unit: str = "", scale: float = 1.0) -> str:
    values = [v * scale for v in values]
    return (f"  {label:34s} min {min(values):9.3f}  median {statistics.median(values):9.3f}"
            f"  {unit}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scenario", nargs="?", default="paper-v60-soft")
    parser.add_argument("--runs", type=int, default=5)
    args = parser.parse_args()
    railcosim = [sys.executable, "-m", "railcosim"]
    with tempfile.TemporaryDirectory(prefix="railcosim_bench_") as tmp:
        out = Path(tmp) / "out"
        # warm the FMU cache and the file system once
        subprocess.run(railcosim + ["run", args.scenario, "--out", str(out), "--force", "-q"],
                       check=True, capture_output=True)
        simulated = json.loads((out / "summary.json").read_text())["scenario"]["stop_time_s"]
        print(f"{args.scenario}: {simulated:g} s simulated, {args.runs} runs each")
        for label, extra in (("pipelined (default)", []), ("lockstep", ["--lockstep"])):
            walls = []
            for _ in range(args.runs):
                start = time.perf_counter()
                subprocess.run(railcosim + ["run", args.scenario, "--out", str(out), "--force",
                                            "-q", *extra], check=True, capture_output=True)
                walls.append(time.perf_counter() - start)
            print(f" whole command, {label}:")
            print(_row("wall", walls, "s"))
            print(_row("real-time factor", [w / simulated for w in walls]))
        for label, pipeline, workers in (("pipelined, as the command", "None", True),
                                         ("lockstep, as the command", "False", True),
                                         ("lockstep, everything in one process", "False",
                                          False)):
            runs = []
            for _ in range(args.runs):
                done = subprocess.run([sys.executable, "-c",
                                       PHASES.format(pipeline=pipeline, workers=workers),
                                       args.scenario, str(out)], check=True,
                                      capture_output=True, text=True)
                runs.append(json.loads(done.stdout.strip().splitlines()[-1]))
            print(f" phases inside one interpreter, {label} "
                  f"(pipelined = {runs[0]['pipelined']}):")
            startup = [r["imports"] + r["prepare"] + r["execute"] - r["loop"] for r in runs]
            for key in ("imports", "prepare"):
                print(_row(key, [r[key] for r in runs], "s"))
            print(_row("instantiate/initialise/free", [r["execute"] - r["loop"] for r in runs],
                       "s"))
            print(_row("start-up (sum of the above)", startup, "s"))
            print(_row("stepping loop", [r["loop"] for r in runs], "s"))
            print(_row("stepping loop per step", [r["loop"] / r["n_steps"] for r in runs],
                       "us", 1e6))
            for key in ("summarise", "figures", "write"):  # write: csv, json and figures
                print(_row(key, [r[key] for r in runs], "s"))
            for unit in runs[0]["dostep_us"]:
                print(_row(f"doStep {unit}", [r["dostep_us"][unit] for r in runs], "us/step"))
                print(_row(f"get/set {unit}", [r["exchange_us"][unit] for r in runs],
                           "us/step"))
            print(_row("master's own", [r["master_us"] for r in runs], "us/step"))


if __name__ == "__main__":
    main()
