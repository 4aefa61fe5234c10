"""The ``railcosim`` command (also ``python -m railcosim``).

    railcosim run SCENARIO [--set KEY=VALUE ...] [--out DIR] [--force] [--quiet] [--check]
                  [--checkpoint-every T] [--resume] [--lockstep]
    railcosim sweep STUDY [--out DIR] [--workers N | --scheduler ADDRESS] [--set KEY=VALUE ...]
                    [--resume | --force] [--keep-results] [--quiet]
    railcosim report DIR [--out FOLDER] [--force]
    railcosim scenarios
    railcosim show NAME
    railcosim vehicles [NAME]
    railcosim compare DIR... [--out FILE] [--force]
    railcosim build-fmus [--out DIR] [--source SCRIPT.py ...] [--force]
    railcosim new-vehicle NAME [--out DIR]
    railcosim export-ssp SCENARIO [--set KEY=VALUE ...] [--out FILE.ssp] [--force]
    railcosim schema [--study] [--out FILE.json] [--force]
    railcosim info [FMU...]

Exit status: 0 success, 1 the run failed (FMU error, numerical blow-up; for a sweep:
some points failed), 2 bad input (scenario, study, paths, an existing output without
--force, or one --force may not replace: only an earlier railcosim output is ever
replaced), 130 / 143 interrupted by SIGINT / SIGTERM (nothing written; a sweep keeps its
finished points).
"""
from __future__ import annotations

import argparse
import logging
import math
import os
import sys
import time
from pathlib import Path
from typing import List, Optional

from . import __version__

log = logging.getLogger("railcosim")


class _Progress:
    """A tqdm bar on a terminal, plain lines every 10 % otherwise; checkpoint times are
    shown on the bar (or as a line)."""

    def __init__(self, label: str, quiet: bool):
        self.label, self.quiet, self.bar, self.next_report = label, quiet, None, 0.1
        self.start = time.perf_counter()
        self.last_checkpoint: Optional[float] = None

    def checkpoint(self, t: float) -> None:
        self.last_checkpoint = t
        if self.quiet:
            return
        if self.bar is not None:
            self.bar.set_postfix_str(f"checkpoint at t = {t:.3f} s", refresh=True)
        elif not sys.stderr.isatty():
            print(f"{self.label}: checkpoint at t = {t:.3f} s", file=sys.stderr, flush=True)

    def __call__(self, done: int, total: int) -> None:
        if self.quiet:
            return
        if sys.stderr.isatty():
            if self.bar is None:
                from tqdm import tqdm
                self.bar = tqdm(total=total, desc=self.label, unit="step", unit_scale=True,
                                file=sys.stderr)
                self.bar.update(done)  # a resumed run starts part-way
                if self.last_checkpoint is not None:
                    self.bar.set_postfix_str(f"checkpoint at t = {self.last_checkpoint:.3f} s")
            self.bar.update(done - self.bar.n)
            if done == total:
                self.bar.close()
        elif done / total >= self.next_report - 1e-12 or done == total:
            elapsed = time.perf_counter() - self.start
            print(f"{self.label}: {100 * done / total:5.1f} % ({done}/{total} steps, "
                  f"{elapsed:.1f} s)", file=sys.stderr, flush=True)
            self.next_report = (int(10 * done / total) + 1) / 10


def _fail(message: str, status: int) -> int:
    print(f"railcosim: error: {_printable(message)}", file=sys.stderr)
    return status


def _printable(text: str) -> str:
    """``text`` with every non-printable character escaped (a control character in a
    path a message quotes, e.g. \\x1e, would otherwise break the one-line error)."""
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


def _one_line(message: str, verbose: bool) -> str:
    """A failure report as one line: its first line and the FMU's own error messages
    (its log's ERROR lines); the whole FMU log goes to the log (shown with -v)."""
    lines = [line.strip() for line in str(message).splitlines() if line.strip()]
    if len(lines) <= 1:
        return lines[0] if lines else ""
    log.info("FMU log of the failure:\n%s", "\n".join(lines[1:]))
    errors = [line[len("[ERROR]"):].strip() for line in lines[1:] if line.startswith("[ERROR]")]
    return lines[0] + (f"; FMU: {' / '.join(errors)}" if errors else "") + (
        "" if verbose else " (-v shows the FMU log)")


def _bad_input_errors():
    from .checkpoint import CheckpointError
    from .results import OutputError
    from .scenario import ScenarioError
    return (ScenarioError, OutputError, CheckpointError)


def cmd_run(args) -> int:
    # a run: its helper processes start first, before this process imports numpy, FMPy and
    # the master's modules, and import what they need on the other core while this
    # process loads the scenario and checks it against the FMUs (prepare): the vehicle's
    # pipelined child (pipeline_start.prestart; ended by execute when the run is not
    # pipelined, and with the command) and a figure process, which loads matplotlib
    # (figure_workers; a second one for a run that is not pipelined, see _run_and_write)
    workers = None
    if not args.check and os.environ.get("RAILCOSIM_HELPERS", "1") != "0":
        from .figure_workers import FigureWorkers, available
        from .pipeline_start import prestart
        if not (args.lockstep or args.checkpoint_every or args.resume):
            prestart()
        workers = FigureWorkers(1) if available() is None else None
    try:
        return _load_prepare_run_write(args, workers)
    finally:
        from .pipeline_start import discard_prestarted
        discard_prestarted()
        if workers is not None:
            workers.close()


def _load_prepare_run_write(args, workers) -> int:
    from .checkpoint import folder_for
    from .results import check_output, is_railcosim_output, write_results, _remove
    from .runner import check, execute, has_vehicle, prepare, summarise
    from .scenario import ScenarioError, apply_overrides, load_scenario, parse_override
    from .simulation import SimulationError

    bad_input = _bad_input_errors()
    try:
        scenario = load_scenario(args.scenario)
        if args.set:
            scenario = apply_overrides(scenario, dict(parse_override(t) for t in args.set))
        out_dir = Path(args.out) if args.out else Path("out") / scenario.name
        check_output(out_dir, args.force, "run")
        checkpoint_dir = folder_for(out_dir)
        if args.checkpoint_every is not None and not (
                math.isfinite(args.checkpoint_every)
                and args.checkpoint_every >= scenario.step * (1 - 1e-9)):
            raise ScenarioError(f"--checkpoint-every {args.checkpoint_every!r} is not allowed: "
                                f"simulated seconds, at least run.step = {scenario.step:g} s "
                                "(rounded to whole steps)")
        if args.resume:
            if not is_railcosim_output(checkpoint_dir, "checkpoint"):
                raise ScenarioError(f"--resume: no checkpoint at {checkpoint_dir} (a run with "
                                    f"--out {out_dir} --checkpoint-every T keeps one)")
        elif os.path.lexists(checkpoint_dir):
            if not args.force:
                raise ScenarioError(f"{checkpoint_dir} holds the checkpoint of an interrupted "
                                    "run: --resume continues it, --force discards it")
            check_output(checkpoint_dir, True, "checkpoint")
        elif args.checkpoint_every is not None:
            check_output(checkpoint_dir, False, "checkpoint")
    except bad_input as exc:
        return _fail(str(exc), 2)
    return _prepare_run_write(args, scenario, out_dir, checkpoint_dir, workers)


def _prepare_run_write(args, scenario, out_dir, checkpoint_dir, workers) -> int:
    from .runner import check, prepare
    from .simulation import SimulationError

    bad_input = _bad_input_errors()
    try:
        plan = prepare(scenario)
    except bad_input as exc:
        return _fail(str(exc), 2)
    # prepare() and execute() log every warning as they find it (the console, stderr)
    if args.check:
        try:
            n = check(plan)
        except bad_input as exc:
            return _fail(str(exc), 2)
        except SimulationError as exc:
            return _fail(f"{scenario.name}: refused: {_one_line(exc, args.verbose)}", 1)
        print(f"{scenario.name}: ok, {n} steps of {scenario.step:g} s to "
              f"t = {n * scenario.step:.6g} s -> {out_dir} (--check: nothing run)")
        return 0
    return _run_and_write(args, plan, scenario, out_dir, checkpoint_dir, workers)


def _run_and_write(args, plan, scenario, out_dir, checkpoint_dir, workers) -> int:
    from .results import is_railcosim_output, write_results, _remove
    from .runner import execute, has_vehicle, summarise, use_pipeline
    from .simulation import SimulationError

    bad_input = _bad_input_errors()
    progress = _Progress(scenario.name, args.quiet)
    checkpointing = bool(args.checkpoint_every or args.resume)
    args._checkpoint_dir = checkpoint_dir if checkpointing else None
    pipeline = False if (args.lockstep or checkpointing) else None
    if workers is not None and not use_pipeline(plan, pipeline):
        workers.add(1)  # the second core is free during the run: one worker per figure
    try:
        result = execute(plan, progress=progress, pipeline=pipeline,
                         checkpoint_dir=checkpoint_dir if checkpointing else None,
                         checkpoint_every=args.checkpoint_every, resume=args.resume,
                         on_checkpoint=progress.checkpoint)
    except bad_input as exc:  # found once the units report their end_time
        return _fail(str(exc), 2)
    except SimulationError as exc:
        if args.checkpoint_every and not args.resume:
            _remove(checkpoint_dir)
        return _fail(f"{scenario.name}: run failed, nothing written: "
                     f"{_one_line(exc, args.verbose)}", 1)
    summary = summarise(plan, result)
    columns = {name: result.data[:, i] for i, name in enumerate(result.columns)}
    from .plots import start_figures  # matplotlib: loaded only where a figure is drawn
    try:
        write_results(out_dir, result, summary,
                      lambda folder: start_figures(columns, scenario.name, folder,
                                                   moving_base=has_vehicle(plan),
                                                   summary=summary, workers=workers),
                      force=args.force, overlap=True)
    except bad_input as exc:
        return _fail(str(exc), 2)
    except OSError as exc:
        return _fail(f"{scenario.name}: writing the results into {out_dir} failed, nothing "
                     f"written: {exc}", 1)
    if is_railcosim_output(checkpoint_dir, "checkpoint"):
        _remove(checkpoint_dir)  # the run is complete: its checkpoint has served
    if checkpointing:  # what a SIGKILL mid-checkpoint left behind
        for stale in checkpoint_dir.parent.glob(f".{checkpoint_dir.name}.partial-*"):
            _remove(stale)
    perf = summary["performance"]
    print(f"{scenario.name}: {result.n_steps} steps, t = {result.n_steps * scenario.step:.3f} s "
          f"in {perf['wall_s']:.1f} s (real-time factor {perf['real_time_factor']:.3f}) "
          f"-> {out_dir}")
    for pan in ("pan1", "pan2"):
        if pan in summary:
            s = summary[pan]
            print(f"  {pan}: mean {s['mean_N']:.1f} N, std {s['std_N']:.1f} N, "
                  f"max {s['max_N']:.1f} N, min {s['min_N']:.1f} N, "
                  f"contact loss {s['contact_loss_percent']:.2f} %")
    if "max_support_uplift_mm" in summary:
        print(f"  max uplift at support: {summary['max_support_uplift_mm']:.1f} mm")
    for key, pan in (("max_abs_base_acc", "pan1"), ("max_abs_pan2_base_acc", "pan2")):
        if key in summary:
            print(f"  max |{pan} base acceleration|: {summary[key]:.3f} m/s²")
    if "min_wheel_contact_force_N" in summary:
        low = summary["min_wheel_contact_force_N"]
        print(f"  min wheel-rail force: {low / 1e3:.1f} kN" + ("  (WHEEL LIFT)" if low < 0 else ""))
    if "en50318" in summary:
        verdict = summary["en50318"]
        print(f"  EN 50318:2002 at {verdict['speed_kmh']} km/h: "
              f"{'PASS' if verdict['pass'] else 'FAIL'}")
        for quantity, c in verdict["checks"].items():
            value = "not computed" if c["value"] is None else f"{c['value']:9.2f}"
            print(f"    {quantity:34s} {value:>9s}  [{c['range'][0]:g}, {c['range'][1]:g}]"
                  f"  {'ok' if c['pass'] else 'OUT'}")
    return 0


def cmd_sweep(args) -> int:
    from .results import OutputExistsError
    from .scenario import ScenarioError, parse_override
    from .study import load_study
    from .sweeper import sweep

    if args.workers is not None and args.workers < 1:
        return _fail(f"--workers {args.workers}: at least 1 worker", 2)
    import distributed  # noqa: F401  (configures its loggers on import: quieten them after)
    if not args.verbose:
        logging.getLogger("distributed").setLevel(logging.WARNING)
    announce = (lambda text: None) if args.quiet else \
        (lambda text: print(text, file=sys.stderr, flush=True))
    try:
        overrides = dict(parse_override(t) for t in args.set)
        study = load_study(args.study, overrides)
        out = Path(args.out) if args.out else Path("out") / study.name
        table = sweep(study, out, workers=args.workers, scheduler=args.scheduler,
                      force=args.force, resume=args.resume, keep_results=args.keep_results,
                      quiet=args.quiet, announce=announce)
    except (ScenarioError, OutputExistsError) as exc:
        return _fail(str(exc), 2)
    except KeyboardInterrupt:
        print(f"railcosim: interrupted: the finished points are kept in {out}; continue with "
              "--resume", file=sys.stderr)
        return 130
    timing = table.info["timing"]
    print(f"{study.name}: {table.n_done} done, {table.n_failed} failed of "
          f"{len(study.points)} points ({table.info['resumed']} from before) in "
          f"{timing['wall_s']:.1f} s -> {out}/{'sweep.csv'}")
    for row in table.rows:
        if row["status"] == "failed":
            print(f"  {row['point']} failed: {row['error']}")
    return 1 if table.n_failed else 0


def cmd_report(args) -> int:
    from .report import ReportError, write_report

    try:
        paths = write_report(args.folder, args.out, force=args.force or args.out is None)
    except ReportError as exc:
        return _fail(str(exc), 2)
    for path in paths:
        print(path)
    return 0


def cmd_scenarios(args) -> int:
    from .scenario import ScenarioError, load_scenario, shipped_scenarios

    for name, path in shipped_scenarios().items():
        try:
            description = load_scenario(path).description
        except ScenarioError as exc:  # a shipped scenario must load; say so if not
            description = f"(invalid: {exc})"
        print(f"{name:28s} {description}")
    from .study import shipped_studies
    import tomllib
    print("\nshipped studies (railcosim sweep NAME):")
    for name, path in shipped_studies().items():
        try:
            description = tomllib.loads(path.read_text(encoding="utf-8")).get("description", "")
        except (OSError, ValueError) as exc:  # a shipped study must parse; say so if not
            description = f"(invalid: {exc})"
        print(f"{name:28s} {description}")
    return 0


def cmd_show(args) -> int:
    from .scenario import ScenarioError, scenario_path

    try:
        path = scenario_path(args.name)
    except ScenarioError as exc:
        return _fail(str(exc), 2)
    sys.stdout.write(path.read_text(encoding="utf-8"))
    return 0


def cmd_vehicles(args) -> int:
    from .vehicles import VehicleError, load_vehicle, vehicle_library

    if args.name:
        try:
            vehicle = load_vehicle(args.name)
        except VehicleError as exc:
            return _fail(str(exc), 2)
        sys.stdout.write(vehicle.path.read_text(encoding="utf-8"))
        return 0
    print(f"{'name':16s} {'body kg':>8s} {'bounce Hz':>9s} {'pitch Hz':>8s} {'pan1 m':>7s}  "
          "title")
    for name, vehicle in vehicle_library().items():
        bounce, pitch = vehicle.body_frequencies()
        print(f"{name:16s} {vehicle.parameters['body_mass']:8.0f} {bounce:9.3f} {pitch:8.3f} "
              f"{vehicle.parameters['pan1_offset']:7.3f}  {vehicle.title}")
    print("(bounce, pitch: car-body natural frequencies computed by the TrackTrain car model; "
          "pan1: the pan1_offset above the car's leading axle; `railcosim vehicles NAME` "
          "prints a set with its source and assumptions; use one with "
          "--set track_train.vehicle=NAME)")
    return 0


def cmd_compare(args) -> int:
    from .plots import compare_figure, figure_formats
    from .results import (ResultsFormatError, check_output, mark_png, publish, read_csv,
                          staging_file, _remove)

    out = Path(args.out) if args.out else Path("out") / "compare.png"
    formats = figure_formats()
    if out.suffix[1:].lower() not in formats:
        return _fail(f"--out {out}: the figure's format is taken from its suffix, which must "
                     f"be one of {', '.join('.' + f for f in formats)}", 2)
    png = out.suffix.lower() == ".png"
    try:  # --force replaces a railcosim comparison: a PNG carrying railcosim's mark
        check_output(out, args.force, "figure")
    except _bad_input_errors() as exc:
        return _fail(str(exc), 2)
    runs = []
    for folder in args.dirs:
        csv = Path(folder) / "results.csv"
        try:
            if not csv.is_file():
                return _fail(f"{folder}: no results.csv (not a railcosim result folder)", 2)
            runs.append((Path(folder).name, read_csv(csv)))
        except ResultsFormatError as exc:
            return _fail(str(exc), 2)
        except (OSError, ValueError) as exc:  # NUL, over-long names, unreadable
            return _fail(f"{folder}: unreadable result folder ({exc})", 2)
    staging = staging_file(out)
    try:
        compare_figure(runs, staging)
        if png:
            mark_png(staging)
        publish(staging, out, args.force, "figure")
    except ValueError as exc:  # none of the runs has a quantity the figure shows
        return _fail(f"{', '.join(args.dirs)}: {exc}", 2)
    except _bad_input_errors() as exc:
        return _fail(str(exc), 2)
    finally:
        _remove(staging)
    print(f"compared {len(runs)} runs -> {out}")
    return 0


def cmd_build(args) -> int:
    from .fmus.build import UNITS, BuildError, build_all, build_plugin, plugin_source, safe_path
    from .results import check_output, check_path, publish, staging_dir, _remove

    dest = Path(args.out)
    if dest.exists() and not dest.is_dir():
        return _fail(f"--out {args.out}: exists and is not a folder (build-fmus writes "
                     "the FMUs into a folder)", 2)
    try:
        check_path(dest / "x", "build-fmus --out")
        safe_path(dest, "FMU destination")
        names = [plugin_source(s).model_name for s in args.source] if args.source \
            else list(UNITS)  # every script checked before the first build
        targets = {name: check_output(dest / f"{name}.fmu", args.force, "fmu")
                   for name in names}
    except BuildError as exc:
        return _fail(str(exc), 2)
    except _bad_input_errors() as exc:
        return _fail(str(exc), 2)
    staging = staging_dir(dest / ".railcosim-build")
    try:
        if args.source:
            built = {plugin_source(s).model_name: build_plugin(s, staging) for s in args.source}
        else:
            built = build_all(staging)
        for name, target in targets.items():
            publish(built[name], target, args.force, "fmu")
            print(f"{name}: {target}")
    except BuildError as exc:
        return _fail(str(exc), 2)
    except _bad_input_errors() as exc:
        return _fail(str(exc), 2)
    finally:
        _remove(staging)
    return 0


def cmd_new_vehicle(args) -> int:
    from .fmus.build import BuildError, new_vehicle
    try:
        script = new_vehicle(args.name, Path(args.out))
    except BuildError as exc:
        return _fail(str(exc), 2)
    print(f"{script}  (edit it, then: railcosim build-fmus --source {script} --out DIR)")
    return 0


def cmd_export_ssp(args) -> int:
    from .results import check_output, publish, staging_file, umask_mode, _remove
    from .runner import prepare, resolve_stop_time
    from .scenario import apply_overrides, load_scenario, parse_override
    from .simulation import SimulationError
    from .ssp import export_ssp

    try:
        scenario = load_scenario(args.scenario)
        if args.set:
            scenario = apply_overrides(scenario, dict(parse_override(t) for t in args.set))
        out = Path(args.out) if args.out else Path("out") / f"{scenario.name}.ssp"
        if out.suffix.lower() != ".ssp":
            return _fail(f"--out {out}: an SSP archive's name must end in .ssp", 2)
        check_output(out, args.force, "ssp")
        plan = prepare(scenario)
        stop = resolve_stop_time(plan)
    except _bad_input_errors() as exc:
        return _fail(str(exc), 2)
    except SimulationError as exc:
        return _fail(_one_line(exc, args.verbose), 1)
    staging = staging_file(out)
    try:
        export_ssp(plan, staging, stop)
        umask_mode(staging)
        publish(staging, out, args.force, "ssp")
    except _bad_input_errors() as exc:
        return _fail(str(exc), 2)
    finally:
        _remove(staging)
    note = "" if scenario.coupling == "jacobi" else \
        " (SSP masters couple Jacobi-style; the scenario's gauss-seidel has no SSP encoding)"
    print(f"{scenario.name} -> {out}{note}")
    return 0


def cmd_schema(args) -> int:
    import json

    from .fmus.build import BuildError
    from .schema import STUDY_SCHEMA, scenario_schema

    kind = "study" if args.study else "scenario"
    try:
        text = json.dumps(STUDY_SCHEMA if args.study else scenario_schema(), indent=2) + "\n"
    except BuildError as exc:
        return _fail(str(exc), 1)
    if args.out is None:
        sys.stdout.write(text)
        return 0
    from .results import check_output, publish, staging_file, _remove

    out = Path(args.out)
    if out.suffix != ".json":
        return _fail(f"--out {out}: a JSON Schema file's name must end in .json", 2)
    staging = None
    try:
        check_output(out, args.force, "schema")
        staging = staging_file(out)
        staging.write_text(text, encoding="utf-8")
        publish(staging, out, args.force, "schema")
    except _bad_input_errors() as exc:
        return _fail(str(exc), 2)
    finally:
        if staging is not None:
            _remove(staging)
    print(f"{kind} schema -> {out}  (first line of a {kind} file: #:schema {out})")
    return 0


def cmd_info(args) -> int:
    from .fmu import FmuError, inspect_fmu
    if args.fmus:
        paths = [Path(p) for p in args.fmus]
    else:
        from .fmus.build import UNITS, cached_fmu
        paths = [cached_fmu(name) for name in UNITS]
    for path in paths:
        try:
            info = inspect_fmu(path)
        except FmuError as exc:
            return _fail(str(exc), 2)
        print(f"{info.model_name}  ({path})\n  {info.description}\n  guid {info.guid}")
        for causality in ("parameter", "calculatedParameter", "input", "output"):
            variables = info.of_causality(causality)
            if not variables:
                continue
            print(f"  {causality}s:")
            for v in variables:
                start = f" = {v.start}" if v.start is not None else ""
                unit = f" [{v.unit}]" if v.unit else ""
                print(f"    {v.name:30s} {v.type:8s}{unit}{start}  {v.description or ''}")
        print()
    return 0


def _verbosity_options(parser: argparse.ArgumentParser, defaults: bool) -> None:
    """-v/-q, accepted before and after the subcommand (the subcommand's copy does not
    overwrite what was given before it)."""
    default = False if defaults else argparse.SUPPRESS
    parser.add_argument("-v", "--verbose", action="store_true", default=default,
                        help="show the FMUs' log messages")
    parser.add_argument("-q", "--quiet", action="store_true", default=default,
                        help="no progress output")


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (exit 2), like every other railcosim error."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see `{self.prog} --help`)\n")


def parser() -> argparse.ArgumentParser:
    p = _Parser(prog="railcosim", description=__doc__.split("\n\n")[0])
    p.add_argument("--version", action="version", version=f"railcosim {__version__}")
    _verbosity_options(p, defaults=True)
    common = _Parser(add_help=False)
    _verbosity_options(common, defaults=False)
    sub = p.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", parents=[common],
                         help="run a scenario and write results.csv, summary.json, "
                              "fig5.png, fig6.png")
    run.add_argument("scenario", help="scenario TOML file or shipped scenario name")
    run.add_argument("--set", action="append", metavar="KEY=VALUE", default=[],
                     help="override a scenario value by its dotted key, the value in TOML "
                          "(e.g. --set track_train.parameters.k2=2.2e6); repeatable")
    run.add_argument("--out", help="output folder (default out/<scenario name>)")
    run.add_argument("--force", action="store_true",
                     help="replace an earlier railcosim result folder (nothing else)")
    run.add_argument("--check", action="store_true",
                     help="check everything that can be checked without stepping (scenario, "
                          "FMUs, parameters, the units' initialization, step count, output "
                          "path), then exit 0, 1 or 2")
    run.add_argument("--checkpoint-every", type=float, metavar="T",
                     help="keep the latest checkpoint, every T simulated seconds, in "
                          "OUT.checkpoint/ until the run completes")
    run.add_argument("--resume", action="store_true",
                     help="continue the interrupted run from OUT.checkpoint/")
    run.add_argument("--lockstep", action="store_true",
                     help="step both units in this process, the vehicle in blocks ahead "
                          "(default: the vehicle runs ahead in a second process when a second "
                          "core is free; same results; checkpointed runs are always lockstep)")
    run.set_defaults(func=cmd_run)
    swp = sub.add_parser("sweep", parents=[common],
                         help="run every point of a study (TOML) on Dask; writes sweep.csv, "
                              "study.json, points/ and sweep-*.png (or the study's report)")
    swp.add_argument("study", help="study TOML file or shipped study name")
    swp.add_argument("--out", help="output folder (default out/<study name>)")
    where = swp.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, metavar="N",
                       help="local Dask cluster of N process workers (default: the cores)")
    where.add_argument("--scheduler", metavar="ADDRESS",
                       help="use the running Dask cluster at ADDRESS (tcp://host:port)")
    swp.add_argument("--set", action="append", metavar="KEY=VALUE", default=[],
                     help="override a scenario value of every point (as run --set); repeatable")
    again = swp.add_mutually_exclusive_group()
    again.add_argument("--resume", action="store_true",
                       help="continue the study in DIR: points already done are not run again")
    again.add_argument("--force", action="store_true",
                       help="start over, replacing an earlier railcosim output in DIR")
    swp.add_argument("--keep-results", action="store_true",
                     help="also write each point's results.csv")
    swp.set_defaults(func=cmd_sweep)
    rep = sub.add_parser("report", parents=[common],
                         help="write a finished sweep's report (its study's [report]): "
                              "report.md, report.json, report-*.png")
    rep.add_argument("folder", help="the sweep's output folder (sweep.csv, study.json)")
    rep.add_argument("--out", help="write the report here (default: into the sweep folder)")
    rep.add_argument("--force", action="store_true",
                     help="replace report files that exist in --out")
    rep.set_defaults(func=cmd_report)
    scen = sub.add_parser("scenarios", parents=[common],
                          help="list the shipped scenarios and studies with their descriptions")
    scen.set_defaults(func=cmd_scenarios)
    show = sub.add_parser("show", parents=[common], help="print a shipped scenario's TOML")
    show.add_argument("name", help="shipped scenario name (see `railcosim scenarios`)")
    show.set_defaults(func=cmd_show)
    veh = sub.add_parser("vehicles", parents=[common],
                         help="list the vehicle library (or print one set)")
    veh.add_argument("name", nargs="?", help="a vehicle set to print")
    veh.set_defaults(func=cmd_vehicles)
    cmp_ = sub.add_parser("compare", parents=[common],
                          help="overlay the results of several runs")
    cmp_.add_argument("dirs", nargs="+", help="result folders")
    cmp_.add_argument("--out", help="figure file (default out/compare.png)")
    cmp_.add_argument("--force", action="store_true",
                      help="replace an earlier railcosim comparison PNG (nothing else)")
    cmp_.set_defaults(func=cmd_compare)
    build = sub.add_parser("build-fmus", parents=[common], help="write TrackTrain.fmu and CatenaryPantograph.fmu")
    build.add_argument("--out", default=".", help="destination folder (default .)")
    build.add_argument("--source", action="append", metavar="SCRIPT.py", default=[],
                       help="build this slave script (e.g. from new-vehicle) instead of the "
                            "built-in units; repeatable")
    build.add_argument("--force", action="store_true",
                       help="replace earlier railcosim-built FMUs there (nothing else)")
    build.set_defaults(func=cmd_build)
    new = sub.add_parser("new-vehicle", parents=[common],
                         help="write a vehicle FMU script in Python to start from (NAME.py)")
    new.add_argument("name", help="model name, a Python class name (e.g. MyVehicle)")
    new.add_argument("--out", default=".", help="folder for NAME.py (default .)")
    new.set_defaults(func=cmd_new_vehicle)
    ssp = sub.add_parser("export-ssp", parents=[common], help="write the scenario as an SSP 1.0 file "
                                            "(FMUs, connections, parameters, fixed step)")
    ssp.add_argument("scenario", help="scenario TOML file or shipped scenario name")
    ssp.add_argument("--set", action="append", metavar="KEY=VALUE", default=[],
                     help="override a scenario value by its dotted key, as for run; repeatable")
    ssp.add_argument("--out", help="SSP file (default out/<scenario name>.ssp)")
    ssp.add_argument("--force", action="store_true",
                     help="replace an earlier railcosim SSP file (nothing else)")
    ssp.set_defaults(func=cmd_export_ssp)
    schema = sub.add_parser("schema", parents=[common],
                            help="print the JSON Schema of scenario files (for TOML editors)")
    schema.add_argument("--study", action="store_true",
                        help="the schema of study files (railcosim sweep) instead")
    schema.add_argument("--out", help="write it to this .json file instead")
    schema.add_argument("--force", action="store_true",
                        help="replace an earlier railcosim schema file (nothing else)")
    schema.set_defaults(func=cmd_schema)
    info = sub.add_parser("info", parents=[common], help="list the units' variables and units")
    info.add_argument("fmus", nargs="*", help="FMU files (default: the built-in units)")
    info.set_defaults(func=cmd_info)
    return p


def main(argv: Optional[List[str]] = None) -> int:
    """The command; SIGINT / SIGTERM end it with "interrupted", exit 130 / 143, nothing
    written and nothing left behind (see ``railcosim.interrupts``)."""
    from .interrupts import Interrupted, handled

    args = None
    with handled():
        try:
            args = parser().parse_args(argv)
            logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                                format="%(levelname)s %(name)s: %(message)s")
            if not args.verbose:
                logging.getLogger("railcosim.fmu").setLevel(logging.CRITICAL + 1)
            return args.func(args)
        except Interrupted as exc:
            note = ""
            checkpoint = getattr(args, "_checkpoint_dir", None)
            if checkpoint is not None and (Path(checkpoint) / "checkpoint.json").is_file():
                note = f" (the checkpoint in {checkpoint} is kept: --resume continues from it)"
            print(f"railcosim: interrupted{note}", file=sys.stderr, flush=True)
            return exc.exit_status
        except KeyboardInterrupt:
            print("railcosim: interrupted", file=sys.stderr, flush=True)
            return 130
        except Exception as exc:  # noqa: BLE001 - one line, not a traceback (-v shows it)
            if args is None or args.verbose:
                raise
            return _fail(f"{args.command} failed: {type(exc).__name__}: {exc} (run with -v "
                         "for the traceback)", 1)


def console(argv: Optional[List[str]] = None) -> None:
    """The ``railcosim`` executable and ``python -m railcosim``: ``main``, then the exit
    without the interpreter's finalisation.

    Finalising an interpreter that has numpy, scipy, FMPy and the FMUs' modules loaded
    tears every module down and collects everything left: 75-115 ms at the end of a
    ``railcosim run`` of the paper scenario (5 % of the whole command), spent after the
    last result is written.  By the time ``main`` has returned the command is done: its
    files are written and closed, the FMU instances freed, their extraction folders
    removed and its helper processes ended.  So the exit handlers run (``atexit``:
    logging's shutdown, temporary folders, those of the FMU support code), the standard
    streams are flushed, and the process ends with ``main``'s exit status.  While another
    (non-daemon) thread still runs, the normal exit is taken, which waits for it.

    The process's BLAS thread pools are set to one thread first (where the environment
    does not size them), before numpy loads: see ``pipeline_start.single_thread_blas``."""
    import atexit
    import threading

    from .pipeline_start import single_thread_blas
    single_thread_blas(os.environ)  # before numpy loads here (see single_thread_blas)
    code = main(argv)
    status = 0 if code is None else code
    others = [t for t in threading.enumerate()
              if t is not threading.main_thread() and t.is_alive() and not t.daemon]
    if others or not isinstance(status, int):
        raise SystemExit(status)
    atexit._run_exitfuncs()  # noqa: SLF001 - what the normal exit runs, in its order
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe or stream: nothing left to say
            pass
    os._exit(status)


if __name__ == "__main__":
    console()
