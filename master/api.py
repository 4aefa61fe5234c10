"""The Python API: what scripts use instead of the command line.

    import railcosim
    result = railcosim.run("paper-v60-soft", overrides={"train.speed": 70.0})
    result.summary["pan1"]["std_N"], result.time, result.column("pan1_contact_force")

``run`` does what ``railcosim run`` does (the same checks, the same co-simulation, the
same summary); with ``out`` it also writes the result folder atomically.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, List, Optional

import numpy as np

from .scenario import Scenario, load_scenario
from .simulation import RunResult


@dataclass
class Result:
    """One run: ``summary`` (the summary.json content), ``time`` and ``column(name)``."""

    summary: Dict[str, Any]
    record: RunResult
    out: Optional[Path] = None

    @property
    def columns(self) -> List[str]:
        return list(self.record.columns)

    @property
    def time(self) -> np.ndarray:
        return self.record.column("time")

    @property
    def units(self) -> Dict[str, Optional[str]]:
        """{column: unit} (summary.json's ``columns``, from the FMUs' model descriptions)."""
        return dict(self.summary.get("columns", {}))

    def column(self, name: str) -> np.ndarray:
        """The recorded values of output ``name`` (a copy; SI units)."""
        if not self.record.has(name):
            raise KeyError(f"no column {name!r} in this run (columns: "
                           f"{', '.join(self.record.columns)})")
        return np.array(self.record.column(name))


def run(scenario: "Scenario | Path | str", overrides: Optional[Dict[str, Any]] = None,
        out: "Path | str | None" = None, force: bool = False,
        pipeline: Optional[bool] = None) -> Result:
    """Run a scenario (a Scenario, a TOML path or a shipped scenario's name).

    ``overrides`` maps dotted keys to values (``{"track_train.parameters.k2": 2.2e6}``);
    with ``out`` the result folder is written as ``railcosim run --out`` writes it (an
    existing ``out`` is refused, with ``force`` only an earlier railcosim result is
    replaced: ``railcosim.results.OutputError``).
    ``pipeline``: None (default) runs the vehicle ahead in a second process when a second
    core is free, False steps both units here (lockstep); the results are identical.
    With ``out``, the figures are drawn by helper processes started before the run (as
    ``railcosim run`` does; ended before this returns), unless matplotlib is already
    loaded here or ``RAILCOSIM_HELPERS=0``: then they are drawn in this process.
    Raises ScenarioError for bad input and SimulationError when the run fails; Ctrl-C
    raises KeyboardInterrupt."""
    from .runner import execute, has_vehicle, prepare, summarise

    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    if overrides:
        from .scenario import apply_overrides
        scenario = apply_overrides(scenario, overrides)
    if out is not None:  # the one --force rule, before any work (OutputError otherwise)
        from .results import check_output
        check_output(Path(out), force, "run")
    plan = prepare(scenario)
    workers = _figure_workers(plan, pipeline) if out is not None else None
    try:
        record = execute(plan, pipeline=pipeline)
        summary = summarise(plan, record)
        written = None
        if out is not None:
            from .plots import start_figures
            from .results import write_results
            columns = {name: record.data[:, i] for i, name in enumerate(record.columns)}
            written = write_results(Path(out), record, summary,
                                    lambda folder: start_figures(
                                        columns, scenario.name, folder,
                                        moving_base=has_vehicle(plan), summary=summary,
                                        workers=workers),
                                    force=force, overlap=True)
    finally:
        if workers is not None:
            workers.close()
    return Result(summary, record, written)


def _figure_workers(plan, pipeline: Optional[bool]):
    """The figure processes of ``railcosim run`` for a run that writes its folder, or None:
    they import matplotlib while the run steps (one; two for a run that is not pipelined)
    and draw the figures while results.csv is written.  None where they cannot gain: one
    core, ``RAILCOSIM_HELPERS=0``, or matplotlib already loaded in this process (a script's
    second run), whose drawing here then costs no import."""
    import os
    import sys

    from .figure_workers import FigureWorkers, available
    from .runner import use_pipeline

    if (os.environ.get("RAILCOSIM_HELPERS", "1") == "0" or "matplotlib" in sys.modules
            or available() is not None):
        return None
    return FigureWorkers(1 if use_pipeline(plan, pipeline) else 2)
