"""Cost per step of libcosim (the Open Simulation Platform's C++ master, `libcosimpy`) on
the SSP that `railcosim export-ssp` writes, against railcosim's own loop on the same case.

    python benchmarks/bench_libcosim.py [SCENARIO] [--seconds 2.0] [--runs 3]

For SCENARIO (default paper-v60-soft) cut to --seconds of simulated time: libcosim's
fixed-step algorithm stepping the exported system (a last-value observer, as a user
records results), and railcosim's loop with `coupling = "jacobi"` (what an SSP encodes),
lockstep and pipelined.  Each runs --runs times in a fresh process; min and median wall
µs per step of the stepping alone (instantiation and initialisation excluded) are
printed (libcosim without its first step, railcosim with it: the first step factorises
the units' matrices, ~0.1 s, i.e. ~50 us a step over 2 s).  Nothing is asserted.
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

LIBCOSIM = r"""
import json, sys, time
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimObserver import CosimObserver
execution = CosimExecution.from_ssp_file(sys.argv[1])
observer = CosimObserver.create_last_value()
execution.add_observer(observer)
n = int(sys.argv[2])
execution.step()  # the first step (the units' first factorisations) is not timed
start = time.perf_counter()
for _ in range(n - 1):
    execution.step()
wall = time.perf_counter() - start
execution.stop()
print("RESULT " + json.dumps({"us_per_step": 1e6 * wall / (n - 1)}), flush=True)
"""

OURS = r"""
import json, os, sys
from railcosim.pipeline_start import single_thread_blas
single_thread_blas(os.environ)  # as the command does (cli.console), before numpy loads
from railcosim.runner import execute, prepare
from railcosim.scenario import apply_overrides, load_scenario
scenario = apply_overrides(load_scenario(sys.argv[1]), {{"run.stop_time": float(sys.argv[2]),
                                                         "run.coupling": "jacobi"}})
plan = prepare(scenario)
result = execute(plan, pipeline={pipeline})
print("RESULT " + json.dumps({{"us_per_step": 1e6 * result.wall_seconds / result.n_steps,
                              "pipelined": result.pipelined}}))
"""


def _run(code: str, *args) -> dict:
    done = subprocess.run([sys.executable, "-c", code, *map(str, args)], check=True,
                          capture_output=True, text=True)
    # libcosim logs to stdout: the result is the line marked RESULT
    line = next(l for l in done.stdout.splitlines() if l.startswith("RESULT "))
    return json.loads(line[len("RESULT "):])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scenario", nargs="?", default="paper-v60-soft")
    parser.add_argument("--seconds", type=float, default=2.0)
    parser.add_argument("--runs", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="railcosim_bench_") as tmp:
        ssp = Path(tmp) / "case.ssp"
        subprocess.run([sys.executable, "-m", "railcosim", "export-ssp", args.scenario,
                        "--set", f"run.stop_time={args.seconds}", "--set",
                        "run.coupling=jacobi", "--out", str(ssp)], check=True,
                       capture_output=True)
        n = int(round(args.seconds / 1e-3))
        rows = {"libcosim (exported SSP)": [], "railcosim jacobi, lockstep": [],
                "railcosim jacobi, pipelined": []}
        for _ in range(args.runs):  # alternating, so that load changes hit all alike
            rows["libcosim (exported SSP)"].append(_run(LIBCOSIM, ssp, n)["us_per_step"])
            rows["railcosim jacobi, lockstep"].append(
                _run(OURS.format(pipeline="False"), args.scenario, args.seconds)["us_per_step"])
            rows["railcosim jacobi, pipelined"].append(
                _run(OURS.format(pipeline="None"), args.scenario, args.seconds)["us_per_step"])
        print(f"{args.scenario}, {args.seconds:g} s simulated ({n} steps), {args.runs} runs:")
        base = statistics.median(rows["railcosim jacobi, lockstep"])
        for label, values in rows.items():
            median = statistics.median(values)
            print(f"  {label:30s} min {min(values):8.1f}  median {median:8.1f} us/step"
                  f"  ({median / base:.2f} x railcosim lockstep)")


if __name__ == "__main__":
    main()
