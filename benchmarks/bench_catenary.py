"""Benchmark of the CatenaryPantograph FMU through FMI (fmpy), as a master drives it.

For the seed paper's 5-span and the EN 50318 10-span catenary at 300 km/h, 1 ms
communication step, base input written and all pantograph-1 outputs read every step:
µs per step (FMI), µs per step of the physics alone, the distribution of the
slack/contact iterations per step, and the peak memory (process peak RSS and the
Python-heap peak of the instance, tracemalloc).

Then the issue-12 targets, on the shipped scenarios' catenary parameters
(paper-v60-soft: 0.25 m elements, 1 lead-in and 2 lead-out spans, a moving base;
en50318-250 / -300: 10 spans, fixed base; and en50318-250 with 20 spans): the CPU time
inside doStep and inside the get/set of the inputs and outputs, per step, against the
floor = one LAPACK banded solve (dpbtrs) per step on the same factor and size (the
unit's own per-step solve, unit-diagonal dtbsv, is printed beside it), the ratio
doStep/floor (target <= 2.5) and the cost ratio 20 / 10 spans (target <= 2.2).
Prints figures; asserts nothing.

    python benchmarks/bench_catenary.py [--steps N] [--targets-only]
"""
from __future__ import annotations

import argparse
import math
import resource
import sys
import tempfile
import time
import tomllib
import tracemalloc
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))        # tests.fmi_helpers (the master's FMI wrapper in use)

from railcosim.fmus.build import build_fmu  # noqa: E402
from railcosim.fmus.catenary_pantograph.catenary_physics import (  # noqa: E402
    CatenaryParameters, CatenaryPantographModel)
from tests.fmi_helpers import fmu_instance  # noqa: E402
from scipy.linalg.lapack import dpbtrs  # noqa: E402

BLOCK = 500          # steps per timed block; the median and the best block are reported
OUTPUTS = ["pan1_contact_force", "pan1_head_z", "pan1_frame_z", "pan1_x", "monitor_uplift",
           "max_support_uplift"]


def heap_peak(fmu, n_spans, steps=300, h=1e-3):
    """Python-heap peak (tracemalloc: numpy arrays included) of one instance."""
    tracemalloc.start()
    with fmu_instance(fmu, {"n_spans": n_spans, "speed": 300 / 3.6}) as inst:
        for k in range(steps):
            inst.do_step(k * h, h)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return peak


def bench_fmu(fmu, n_spans, steps, h=1e-3):
    params = {"n_spans": n_spans, "speed": 300 / 3.6}
    with fmu_instance(fmu, params) as inst:
        out = inst.buffer(OUTPUTS)
        ints = inst.buffer(["iterations", "n_slack_droppers"], "Integer")
        base = inst.buffer(["pan1_base_z", "pan1_base_vz"])
        iterations = np.empty(steps, dtype=int)
        slack = np.empty(steps, dtype=int)
        for k in range(50):                          # warm-up (factorisation, caches)
            inst.do_step(k * h, h)
        blocks = []
        t0 = time.perf_counter()
        for k in range(50, 50 + steps):
            base.write((0.0, 0.0))
            inst.do_step(k * h, h)
            out.read()
            iterations[k - 50], slack[k - 50] = ints.read()
            if (k - 49) % BLOCK == 0:
                t1 = time.perf_counter()
                blocks.append((t1 - t0) / BLOCK * 1e6)
                t0 = t1
    return blocks, iterations, slack


def bench_physics(n_spans, steps, h=1e-3, **kw):
    model = CatenaryPantographModel(CatenaryParameters(n_spans=n_spans, speed=300 / 3.6,
                                                       **kw))
    for k in range(50):
        model.step(k * h, h)
    blocks = []
    t0 = time.perf_counter()
    for k in range(50, 50 + steps):
        model.step(k * h, h)
        if (k - 49) % BLOCK == 0:
            t1 = time.perf_counter()
            blocks.append((t1 - t0) / BLOCK * 1e6)
            t0 = t1
    return blocks, model.catenary.n_free


def scenario_parameters(name, **changes):
    """The catenary parameters of scenarios/NAME.toml (the train's speed included)."""
    with open(ROOT / "scenarios" / f"{name}.toml", "rb") as f:
        scenario = tomllib.load(f)
    params = dict(scenario["catenary_pantograph"].get("parameters", {}))
    params["speed"] = float(scenario["train"]["speed"])
    params.update(changes)
    return params


#: (label, parameters, moving base) of the issue-12 cases
TARGET_CASES = (
    ("paper-v60-soft", scenario_parameters("paper-v60-soft"), True),
    ("en50318-250", scenario_parameters("en50318-250"), False),
    ("en50318-300", scenario_parameters("en50318-300"), False),
    ("en50318-250, 20 spans", scenario_parameters("en50318-250", n_spans=20), False),
)


def floor_operands(params, h=1e-3, steps=20):
    """(DOFs, the factor's step operators, a right-hand side) of the case's S = K +
    c C + c' M, built in this process with the unit's physics (the same factor as
    inside the FMU)."""
    model = CatenaryPantographModel(CatenaryParameters(**params))
    for k in range(steps):                     # a state of the run, not the static one
        model.step(k * h, h)
    ops = model.operators(h)
    return model.catenary.n_free, ops, np.ascontiguousarray(model.u * 1e3)


def bench_target(fmu, params, moving, steps, h=1e-3, interleaved=False):
    """CPU µs per step inside doStep, inside the get/set, of one dpbtrs on the same
    factor (the floor) and of the unit's own solve: lists over blocks of BLOCK steps.

    Default: block by block, BLOCK steps of the unit (doStep with its get/set), then
    BLOCK floor solves, then BLOCK own solves, in turn (so that the machine's load drifts
    alike for all three), each on its own working set as in a run.  ``interleaved``: one
    floor and one own solve right after every step; those solves (a second factor and
    right-hand side) then push part of the unit's arrays out of the 2 MB L2 cache before
    every step, which costs the step ~30 % more: an upper bound, and the way this
    benchmark measured until the cache effect was found."""
    n_free, ops, r = floor_operands(params, h)
    work = r.copy()
    chol = ops.chol
    with fmu_instance(fmu, params) as inst:
        out = inst.buffer(OUTPUTS)
        ints = inst.buffer(["iterations", "n_slack_droppers"], "Integer")
        base = inst.buffer(["pan1_base_z", "pan1_base_vz"])
        steps = min(steps, int(inst.get_value("end_time") / h) - 60)
        clock = time.process_time
        blocks = {"do": [], "io": [], "floor": [], "own": []}
        acc = dict.fromkeys(blocks, 0.0)
        w = 2.0 * math.pi * 1.5                  # 5 mm, 1.5 Hz base motion (moving case)

        def floor_solve():
            t3 = clock()
            dpbtrs(chol, r, lower=0)
            t4 = clock()
            work[:] = r
            t5 = clock()
            ops.solve_in_place(work)
            t6 = clock()
            return t4 - t3, t6 - t5

        for k in range(50 + steps):
            t = k * h
            z, vz = ((0.005 * math.sin(w * (t + h)), 0.005 * w * math.cos(w * (t + h)))
                     if moving else (0.0, 0.0))
            t0 = clock()
            base.write((z, vz))
            t1 = clock()
            inst.do_step(t, h)
            t2 = clock()
            out.read()
            ints.read()
            t3 = clock()
            if interleaved:
                floor, own = floor_solve()
            if k >= 50:
                acc["do"] += t2 - t1
                acc["io"] += (t1 - t0) + (t3 - t2)
                if interleaved:
                    acc["floor"] += floor
                    acc["own"] += own
                if (k - 49) % BLOCK == 0:
                    if not interleaved:
                        solves = [floor_solve() for _ in range(BLOCK)]
                        acc["floor"] = sum(f for f, _ in solves)
                        acc["own"] = sum(o for _, o in solves)
                    for key in blocks:
                        blocks[key].append(acc[key] / BLOCK * 1e6)
                    acc = dict.fromkeys(blocks, 0.0)
    return n_free, blocks


def bench_span_ratio(fmu, params_10, params_20, steps, h=1e-3):
    """CPU µs per doStep of two instances (10 and 20 spans, fixed base) stepped in turn,
    so that the machine's load drifts alike for both: (10-span blocks, 20-span blocks)."""
    with fmu_instance(fmu, params_10, name="ten") as a, \
            fmu_instance(fmu, params_20, name="twenty") as b:
        steps = min(steps, int(min(a.get_value("end_time"), b.get_value("end_time")) / h) - 60)
        clock = time.process_time
        blocks_a, blocks_b = [], []
        acc_a = acc_b = 0.0
        for k in range(50 + steps):
            t0 = clock()
            a.do_step(k * h, h)
            t1 = clock()
            b.do_step(k * h, h)
            t2 = clock()
            if k >= 50:
                acc_a += t1 - t0
                acc_b += t2 - t1
                if (k - 49) % BLOCK == 0:
                    blocks_a.append(acc_a / BLOCK * 1e6)
                    blocks_b.append(acc_b / BLOCK * 1e6)
                    acc_a = acc_b = 0.0
    return blocks_a, blocks_b


def report_targets(fmu, steps):
    print("issue 12 targets: CPU us/step (median of blocks of "
          f"{BLOCK} steps) inside doStep, inside get/set, of one dpbtrs on the same factor "
          "(the floor) and of the unit's own solve; doStep/floor: median of the blocks' "
          "ratios; blocks of steps and of solves in turn, then (interleaved) one floor "
          "solve after every step, whose arrays evict part of the unit's from the cache")
    print(f"{'case':>22} {'DOFs':>6} {'doStep':>7} {'get/set':>8} {'floor':>6} "
          f"{'doStep/floor':>12} {'own solve':>9} {'interleaved: doStep':>19} "
          f"{'floor':>6} {'doStep/floor':>12}")
    medians = {}
    for label, params, moving in TARGET_CASES:
        n_free, b = bench_target(fmu, params, moving, steps)
        _, c = bench_target(fmu, params, moving, steps, interleaved=True)
        ratio = np.median(np.array(b["do"]) / np.array(b["floor"]))
        ratio_c = np.median(np.array(c["do"]) / np.array(c["floor"]))
        medians[label] = float(np.median(b["do"]))
        print(f"{label:>22} {n_free:6d} {np.median(b['do']):7.0f} {np.median(b['io']):8.1f} "
              f"{np.median(b['floor']):6.0f} {ratio:12.2f} {np.median(b['own']):9.0f} "
              f"{np.median(c['do']):19.0f} {np.median(c['floor']):6.0f} {ratio_c:12.2f}")
    ratio = medians["en50318-250, 20 spans"] / medians["en50318-250"]
    print(f"cost per step 20 / 10 spans (en50318-250, doStep medians of the rows above): "
          f"{ratio:.2f}")
    ten, twenty = bench_span_ratio(fmu, TARGET_CASES[1][1], TARGET_CASES[3][1], steps)
    ratio = np.median(np.array(twenty) / np.array(ten))
    print(f"cost per step 20 / 10 spans, the two instances stepped in turn: {ratio:.2f} "
          f"(doStep {np.median(ten):.0f} and {np.median(twenty):.0f} us)")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=4000,
                        help="timed steps per case (default 4000 = 333 m at 300 km/h)")
    parser.add_argument("--targets-only", action="store_true",
                        help="only the issue-12 targets (doStep against the solve floor)")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="railcosim_bench_") as tmp:
        fmu = build_fmu("CatenaryPantograph", tmp)
        report_targets(fmu, min(args.steps, 3000))
        if args.targets_only:
            return 0
        rows = []
        for n_spans in (5, 10):
            steps = min(args.steps, int((n_spans * 60.0 - 5.0) / (300 / 3.6) / 1e-3) - 60)
            us_fmi, its, slack = bench_fmu(fmu, n_spans, steps)
            us_phys, n_free = bench_physics(n_spans, steps)
            heap = heap_peak(fmu, n_spans)
            rows.append((n_spans, n_free, steps, us_fmi, us_phys, its, slack, heap))
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print("CatenaryPantograph, 300 km/h, h = 1 ms, element_length 0.5 m, base fixed")
    print("us/step: median (best) of blocks of", BLOCK, "steps")
    print(f"{'spans':>5} {'DOFs':>6} {'steps':>6} {'FMI us/step':>14} {'physics us/step':>16} "
          f"{'iter mean':>9} {'iter max':>8} {'share>1':>8} {'slack mean':>10} {'heap MB':>8}")
    for n_spans, n_free, steps, us_fmi, us_phys, its, slack, heap in rows:
        fmi = f"{np.median(us_fmi):.0f} ({min(us_fmi):.0f})"
        phys = f"{np.median(us_phys):.0f} ({min(us_phys):.0f})"
        print(f"{n_spans:5d} {n_free:6d} {steps:6d} {fmi:>14} {phys:>16} "
              f"{its.mean():9.3f} {its.max():8d} {np.mean(its > 1):8.3f} {slack.mean():10.2f} "
              f"{heap / 2 ** 20:8.1f}")
    if len(rows) == 2:
        print(f"cost ratio 10 / 5 spans (FMI, median): "
              f"{np.median(rows[1][3]) / np.median(rows[0][3]):.2f}")
    print(f"process peak RSS: {rss:.0f} MB (Python, numpy, scipy, fmpy and both instances)")
    # the integrator (rho_inf = 1: the Newmark path; < 1: generalized-alpha) and the
    # shipped paper geometry (5 analysed spans + 1 lead-in + 2 lead-out)
    print("physics alone, us/step median (best): rho_inf = 1 (Newmark) vs 0.9 (default)")
    for label, kw in (("10 spans", dict(n_spans=10)),
                      ("5 + 1 + 2 lead spans", dict(n_spans=5, lead_in_spans=1,
                                                   lead_out_spans=2))):
        steps = min(args.steps, 3000)
        cells = []
        for rho in (1.0, 0.9):
            us, _ = bench_physics(steps=steps, rho_inf=rho, **kw)
            cells.append(f"{np.median(us):.0f} ({min(us):.0f})")
        print(f"  {label:>22}: {cells[0]:>10} vs {cells[1]:>10}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
