"""From a scenario to results: resolve and check the FMUs, run, summarise.

``prepare`` does every check that needs no FMU instance (the scenario schema, the
FMU files, parameter names and types against the model descriptions, the vehicle
contract) so that bad input fails before any work starts.  ``execute`` then
instantiates the units, runs the co-simulation and returns the record;
``summarise`` computes the summary (statistics, EN 50318 verdict, provenance).
"""
from __future__ import annotations

import logging
import math
import re
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Callable, Dict, List, Optional, Tuple

import numpy as np

from .fmus.build import BuildError, cached_fmu

from . import en50318, interrupts
from .fmu import FmuError, FmuInfo, inspect_fmu
from .scenario import (CATENARY_UNIT, VEHICLE_CONTRACT, VEHICLE_UNIT, Scenario, ScenarioError,
                       did_you_mean, load_scenario)
from .simulation import (FmuUnit, LoopState, RunResult, SimulationError, StepLimitError,
                         check_record_size, column_names, cosimulate, n_steps_for, wiring)
from .statistics import contact_force_statistics

log = logging.getLogger("railcosim.master")

BUILTIN_UNITS = {VEHICLE_UNIT: "TrackTrain", CATENARY_UNIT: "CatenaryPantograph"}
#: the version of the summary.json layout (and of results.csv's naming rule); raised
#: whenever a key is renamed, removed or changes meaning
SUMMARY_SCHEMA_VERSION = 1
#: EN 50367: the train speed may be at most this share of the contact wire's wave speed
WAVE_SPEED_LIMIT = 0.7
_PAN_OUTPUT = re.compile(r"^pan(\d+)_")
_PYTHON_TYPES = {"Real": (int, float), "Integer": (int,), "Boolean": (bool,), "String": (str,)}


@dataclass
class Plan:
    """A checked scenario with its FMUs and the values to set on each."""

    scenario: Scenario
    fmus: Dict[str, FmuInfo]                       # unit key -> model description
    parameters: Dict[str, Dict[str, object]]       # unit key -> FMI name -> value
    warnings: List[str] = field(default_factory=list)
    #: catenary input -> the vehicle output feeding it (by name, or by [connections])
    connections: Dict[str, str] = field(default_factory=dict)

    def parameter_value(self, unit: str, name: str) -> Optional[float]:
        """The value a parameter will have: set by the scenario, else the FMU's start."""
        if name in self.parameters.get(unit, {}):
            return self.parameters[unit][name]
        var = self.fmus[unit].variables.get(name) if unit in self.fmus else None
        if var is None or var.start is None:
            return None
        try:
            return float(var.start)
        except ValueError:
            return None


def has_vehicle(plan: Plan) -> bool:
    """Whether a vehicle unit moves the pantograph bases (else they are fixed)."""
    return VEHICLE_UNIT in plan.fmus


def pantograph_count(plan: Plan, key: str) -> Optional[int]:
    """The unit's ``n_pantographs`` (scenario value or FMU start), None if it has none."""
    if key not in plan.fmus or "n_pantographs" not in plan.fmus[key].variables:
        return None
    value = plan.parameter_value(key, "n_pantographs")
    return None if value is None else int(value)


def recorded_outputs(plan: Plan, key: str) -> List[str]:
    """The outputs of unit ``key`` that this run has: a unit with an ``n_pantographs``
    parameter has no ``pan<k>_*`` outputs for k > n_pantographs (they are not read, not
    connected and not recorded)."""
    count = pantograph_count(plan, key)
    names = []
    for var in plan.fmus[key].of_causality("output"):
        match = _PAN_OUTPUT.match(var.name)
        if count is not None and match and int(match.group(1)) > count:
            continue
        names.append(var.name)
    return names


def absent_inputs(plan: Plan, key: str) -> List[str]:
    """The inputs of unit ``key`` that belong to pantographs it does not have."""
    count = pantograph_count(plan, key)
    if count is None:
        return []
    return [v.name for v in plan.fmus[key].of_causality("input")
            if (m := _PAN_OUTPUT.match(v.name)) and int(m.group(1)) > count]


def _warn(warnings: List[str], text: str) -> None:
    """Record a warning (summary.json) and log it (the console)."""
    log.warning("%s", text)
    warnings.append(text)


def resolve_fmu(scenario: Scenario, key: str) -> Path:
    spec = scenario.units[key]
    if spec.fmu is not None:
        return spec.fmu
    return cached_fmu(BUILTIN_UNITS[key])  # the built-in units, built from source on demand


def _check_range(path, where: str, info: FmuInfo, var, value) -> None:
    """Refuse a parameter value outside the min/max (and type range) the FMU declares."""
    if isinstance(value, bool) or var.type not in ("Real", "Integer"):
        return
    why = var.out_of_range(value)
    if why is not None:
        raise ScenarioError(f"{path}: {where} = {value!r} is not allowed: "
                            f"{info.model_name}.{var.name} {why}")


def prepare(scenario: Scenario | Path | str) -> Plan:
    """Check everything that can be checked without instantiating an FMU."""
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    path = scenario.path
    fmus: Dict[str, FmuInfo] = {}
    parameters: Dict[str, Dict[str, object]] = {}
    for key, spec in scenario.units.items():
        where = f"{key}.fmu" if spec.fmu is not None else f"[{key}] (built-in unit)"
        try:
            info = inspect_fmu(resolve_fmu(scenario, key))
        except (FmuError, BuildError) as exc:
            raise ScenarioError(f"{path}: {where}: {exc}") from None
        values: Dict[str, object] = {}
        for name, value in spec.parameters.items():
            var = info.variables.get(name)
            where = f"{key}.parameters.{name}"
            if var is None or var.causality != "parameter":
                hint = did_you_mean(name, [v.name for v in info.of_causality("parameter")])
                raise ScenarioError(f"{path}: {where} = {value!r}: {info.model_name} has no "
                                    f"parameter {name!r}{hint}")
            allowed = _PYTHON_TYPES.get(var.type)
            if allowed is None or not isinstance(value, allowed) or (
                    var.type != "Boolean" and isinstance(value, bool)):
                raise ScenarioError(f"{path}: {where} = {value!r} is not allowed: "
                                    f"{info.model_name}.{name} is an FMI {var.type}")
            _check_range(path, where, info, var, value)
            values[name] = value
        speed = info.variables.get("speed")
        if speed is not None and speed.causality == "parameter":
            if speed.unit not in (None, "m/s"):
                raise ScenarioError(f"{path}: {info.model_name}.speed has unit {speed.unit!r}, "
                                    "train.speed is in m/s")
            _check_range(path, "train.speed", info, speed, scenario.speed)
            values["speed"] = scenario.speed
        fmus[key] = info
        parameters[key] = values

    if scenario.en50318 and en50318.reference_speed(scenario.speed) is None:
        raise ScenarioError(f"{path}: analysis.en50318 = true needs train.speed at 250 or "
                            f"300 km/h (69.444 or 83.333 m/s), not {scenario.speed!r} m/s")
    warnings: List[str] = []
    catenary = fmus[CATENARY_UNIT]
    for name in VEHICLE_CONTRACT:
        var = catenary.variables.get(name)
        if var is None or var.causality != "input":
            raise ScenarioError(f"{path}: {CATENARY_UNIT}: {catenary.path.name} has no input "
                                f"{name!r}: it cannot be driven by a vehicle unit")
    plan = Plan(scenario, fmus, parameters, warnings)
    plan.connections = _check_connections(plan, warnings)
    _check_wave_speed(plan, warnings)
    return plan


def _check_connections(plan: Plan, warnings: List[str]) -> Dict[str, str]:
    """catenary input -> vehicle output: by name, or as ``[connections]`` maps it; each
    mapped pair checked (names, causality, type, units) before any FMU is instantiated."""
    scenario, path = plan.scenario, plan.scenario.path
    mapping = scenario.connections
    if VEHICLE_UNIT not in plan.fmus:
        if mapping:
            raise ScenarioError(f"{path}: [connections] maps catenary inputs to vehicle "
                                f"outputs, but the scenario has no [{VEHICLE_UNIT}] unit")
        return {}
    vehicle, catenary = plan.fmus[VEHICLE_UNIT], plan.fmus[CATENARY_UNIT]
    inputs = [v.name for v in catenary.of_causality("input") if v.type == "Real"]
    outputs = [v.name for v in vehicle.of_causality("output") if v.type == "Real"]
    for name, source in mapping.items():
        where = f"connections.{name} = {source!r}"
        if name not in inputs:
            raise ScenarioError(f"{path}: {where}: {catenary.model_name} has no Real input "
                                f"{name!r}{did_you_mean(name, inputs)} (inputs: "
                                f"{', '.join(inputs)})")
        var = vehicle.variables.get(source)
        if var is None or var.causality != "output" or var.type != "Real":
            kind = "no variable" if var is None else f"a {var.type} {var.causality}, not a Real output,"
            raise ScenarioError(f"{path}: {where}: {vehicle.model_name} has {kind} named "
                                f"{source!r}{did_you_mean(source, outputs)}")
    wired: Dict[str, str] = {}
    for name in inputs:
        source = mapping.get(name, name)
        var = vehicle.variables.get(source)
        if var is None or var.causality != "output" or var.type != "Real":
            continue
        wired[name] = source
    for name, unit in VEHICLE_CONTRACT.items():
        if name not in wired:
            raise ScenarioError(
                f"{path}: {VEHICLE_UNIT}: {vehicle.path.name} lacks the Real output {name!r} "
                f"({unit}) that a vehicle FMU must expose to drive the catenary; name the "
                f"output that stands for it in [connections] ({name} = \"...\")")
    for name, source in wired.items():
        expected = catenary.variables[name].unit
        got = vehicle.variables[source].unit
        label = source if source == name else f"{source} (connected to {name})"
        if expected and got and got != expected:
            raise ScenarioError(f"{path}: {VEHICLE_UNIT}: output {label} of "
                                f"{vehicle.path.name} has unit {got!r}, {expected!r} required")
        if expected and got is None:
            _warn(warnings, f"{vehicle.path.name}: output {label} declares no unit; taken as "
                            f"{expected}")
    return wired


def _check_wave_speed(plan: Plan, warnings: List[str]) -> None:
    """EN 50367: the speed should stay below 70 % of the contact wire's wave speed
    c = sqrt(T / m'), computed from the catenary's parameters (scenario or FMU default)."""
    tension = plan.parameter_value(CATENARY_UNIT, "contact_tension")
    mass = plan.parameter_value(CATENARY_UNIT, "contact_mass_per_length")
    if not tension or not mass or tension <= 0 or mass <= 0:
        return
    _wave_speed_warning(plan, math.sqrt(tension / mass),
                        "sqrt(contact_tension / contact_mass_per_length)", warnings)


def _wave_speed_warning(plan: Plan, wave: float, source: str, warnings: List[str]) -> None:
    speed = plan.scenario.speed
    if speed > WAVE_SPEED_LIMIT * wave:
        _warn(warnings, f"train.speed = {speed:g} m/s is {100 * speed / wave:.0f} % of the "
                        f"contact wire's wave speed {wave:.1f} m/s ({source}), above the 70 % "
                        "that EN 50367 allows: expect poor contact and contact loss")


def stop_time(plan: Plan, units: Dict[str, FmuUnit]) -> float:
    """The scenario's stop_time, else the earliest ``end_time`` a unit reports.

    A stop_time beyond a unit's end_time (the pantograph would leave the wire, the train
    the track) is refused before any step, as a ScenarioError naming both."""
    ends = {}
    for key, unit in units.items():
        if "end_time" in unit.info.variables:
            value = float(unit.value("end_time"))
            if math.isfinite(value) and value > 0.0:
                ends[key] = value
    if plan.scenario.stop_time is not None:
        for key, end in ends.items():
            if plan.scenario.stop_time > end + 1e-9:
                raise ScenarioError(
                    f"{plan.scenario.path}: run.stop_time = {plan.scenario.stop_time!r} is not "
                    f"allowed: {key} ends at end_time = {end:.6g} s (the end of its modelled "
                    "section); use a shorter stop_time or \"auto\"")
        return plan.scenario.stop_time
    if not ends:
        raise SimulationError("run.stop_time is \"auto\" but no unit reports an end_time: "
                              "set run.stop_time")
    return min(ends.values())


def instantiate(plan: Plan, pipeline: bool = False) -> Dict[str, FmuUnit]:
    """Instantiate and initialize the units, vehicle first; the catenary's inputs are set
    in its initialization mode to the vehicle's initial outputs.  With ``pipeline`` the
    vehicle runs in a child process ahead of the catenary (``railcosim.pipeline``)."""
    units: Dict[str, FmuUnit] = {}
    early = None
    try:
        initial_inputs: Dict[str, float] = {}
        for key in (VEHICLE_UNIT, CATENARY_UNIT):
            if key not in plan.fmus:
                continue
            if pipeline and key == VEHICLE_UNIT:
                from .fmu import FmuInstance
                from .pipeline import PipelinedUnit
                # the child initializes the vehicle while this process instantiates the
                # catenary (its imports); the catenary is initialized once the vehicle's
                # initial outputs are known
                unit = PipelinedUnit(key, plan.fmus[key], plan.parameters[key], wait=False,
                                     outputs=recorded_outputs(plan, key),
                                     step=plan.scenario.step)
                units[key] = unit
                early = FmuInstance(plan.fmus[CATENARY_UNIT], CATENARY_UNIT)
                unit.ready()
            else:
                unit = FmuUnit(key, plan.fmus[key], plan.parameters[key], initial_inputs,
                               instance=early if key == CATENARY_UNIT else None,
                               outputs=recorded_outputs(plan, key))
                early = None  # owned by the unit now (FmuUnit closes it on failure)
            units[key] = unit
            produced = dict(zip(unit.output_names, unit.read_outputs()))
            initial_inputs = {name: produced[source] for name, source in
                              plan.connections.items() if source in produced}
    except BaseException:
        if early is not None:
            early.close()
        for unit in units.values():
            unit.close()
        raise
    return units


def position_warnings(plan: Plan, units: Dict[str, FmuUnit]) -> List[str]:
    """Where both units report a pantograph's position (pan*_x), they should agree at the
    start: the same pantograph runs on the car and under the wire.  Units may use other
    origins, so a difference is a warning, not an error."""
    if VEHICLE_UNIT not in units:
        return []
    vehicle, catenary = units[VEHICLE_UNIT], units[CATENARY_UNIT]
    warnings = []
    for pan in ("pan1", "pan2"):
        name = f"{pan}_x"
        if name in vehicle.output_names and name in catenary.output_names \
                and pan in pantographs_of(plan):
            xv, xc = float(vehicle.value(name)), float(catenary.value(name))
            if abs(xv - xc) > 1e-3:
                _warn(warnings, f"{pan} starts at x = {xv:g} m on the track but at x = "
                                f"{xc:g} m under the wire: check the start positions and the "
                                "pantograph spacing of the two units")
    return warnings


def _step_count(plan: Plan, units: Dict[str, FmuUnit]) -> int:
    """The run's step count, checked against the step and memory limits (ScenarioError)."""
    scenario = plan.scenario
    try:
        n = n_steps_for(stop_time(plan, units), scenario.step)
        check_record_size(n, scenario.output_every, len(column_names(list(units.values()))))
    except StepLimitError as exc:
        raise ScenarioError(f"{scenario.path}: {exc}") from None
    return n


def check(plan: Plan) -> int:
    """Everything that can be checked without stepping (``railcosim run --check``): the
    units are instantiated and initialized with the scenario's values (the units' own
    refusals, their end_time), the step count and the record size; returns the step
    count.  ScenarioError for bad input, SimulationError when a unit refuses."""
    with interrupts.deferred():
        units: Dict[str, FmuUnit] = {}
        try:
            units = instantiate(plan)
            position_warnings(plan, units)
            return _step_count(plan, units)
        except FmuError as exc:
            interrupts.check()
            raise SimulationError(str(exc)) from None
        finally:
            for unit in units.values():
                unit.close()


def resolve_stop_time(plan: Plan) -> float:
    """The stop time the run will have (instantiates the units to read their end_time)."""
    return check(plan) * plan.scenario.step


def use_pipeline(plan: Plan, pipeline: Optional[bool]) -> bool:
    """Whether the vehicle unit runs ahead in a second process: asked for (True/False), or
    by default (None) whenever there is a vehicle unit and a second core to run it on
    (never in a daemonic sweep worker).  The results are the same either way."""
    if VEHICLE_UNIT not in plan.fmus or CATENARY_UNIT not in plan.fmus:
        return False
    vehicle_inputs = [v for v in plan.fmus[VEHICLE_UNIT].of_causality("input")]
    if vehicle_inputs and pipeline:
        raise ScenarioError(f"{plan.scenario.path}: the vehicle unit has inputs "
                            f"({vehicle_inputs[0].name}, ...): it cannot run ahead pipelined")
    if vehicle_inputs or pipeline is False:
        return False
    from .pipeline import can_pipeline
    reason = can_pipeline()
    if reason is not None and pipeline:
        raise SimulationError(f"a pipelined run is not possible here: {reason}")
    return reason is None


def execute(plan: Plan, progress: Optional[Callable[[int, int], None]] = None,
            pipeline: Optional[bool] = None, *,
            checkpoint_dir: Optional[Path] = None, checkpoint_every: Optional[float] = None,
            resume: bool = False, on_checkpoint: Optional[Callable[[float], None]] = None
            ) -> RunResult:
    """Instantiate the units, run them (lockstep, or the vehicle pipelined ahead: see
    ``use_pipeline``; bit-identical results), free them.

    With ``checkpoint_dir`` and ``checkpoint_every`` (simulated seconds) the latest
    checkpoint is kept there (``railcosim.checkpoint``; ``on_checkpoint(t)`` is told);
    with ``resume`` the run continues from the checkpoint there (CheckpointError if
    there is none or it belongs to another run); a checkpointed run is always lockstep
    (both FMU states live in this process).  A SIGINT during the run raises
    ``interrupts.Interrupted`` (a KeyboardInterrupt) after the current step."""
    from .checkpoint import Checkpointer, fingerprint

    scenario = plan.scenario
    units: Dict[str, FmuUnit] = {}
    checkpointing = checkpoint_dir is not None and bool(checkpoint_every or resume)
    if checkpointing and pipeline:
        raise ScenarioError(f"{scenario.path}: a checkpointed run steps both units in one "
                            "process: it cannot be pipelined")
    pipelined = use_pipeline(plan, False if checkpointing else pipeline)
    if not pipelined:  # a child started ahead for this run (railcosim run) is not needed
        from .pipeline_start import discard_prestarted
        discard_prestarted()
    with interrupts.deferred():
        try:
            units = instantiate(plan, pipeline=pipelined)
            calculated = {key: {v.name: unit.value(v.name)
                                for v in unit.info.of_causality("calculatedParameter")}
                          for key, unit in units.items()}
            warnings = position_warnings(plan, units)
            catenary = plan.fmus[CATENARY_UNIT].variables
            wave = calculated.get(CATENARY_UNIT, {}).get("contact_wave_speed")
            if "contact_tension" not in catenary and wave is not None and wave > 0:
                # a catenary FMU without the built-in's parameters: its own wave speed
                _wave_speed_warning(plan, float(wave), "the catenary unit's "
                                    "contact_wave_speed", warnings)
            n = _step_count(plan, units)
            take, every, start = None, 0, None
            if checkpointing:
                every = 0 if not checkpoint_every else max(1, round(checkpoint_every /
                                                                    scenario.step))
                keeper = Checkpointer(checkpoint_dir, fingerprint(plan, n), every,
                                      on_checkpoint, scenario.step)
                if resume:
                    saved = keeper.load()
                    every = every or saved.every_steps
                    keeper.every_steps = every
                    for key, unit in units.items():
                        unit.instance.set_state_bytes(saved.fmu_states[key])
                    start = LoopState(saved.k, saved.row, saved.data, saved.outputs)
                    log.info("%s: resuming at step %d (t = %.6f s) from %s", scenario.name,
                             saved.k, saved.k * scenario.step, checkpoint_dir)

                def take(state: LoopState) -> None:
                    keeper.save(state, {key: unit.instance.get_state_bytes()
                                        for key, unit in units.items()})
            log.info("%s: %d steps of %g s to t = %.6f s (%s)", scenario.name, n, scenario.step,
                     n * scenario.step, scenario.coupling)
            connections = {CATENARY_UNIT: dict(plan.connections)}
            result = cosimulate(list(units.values()), scenario.step, n,
                                coupling=scenario.coupling, output_every=scenario.output_every,
                                progress=progress, connections=connections,
                                unused_inputs={CATENARY_UNIT: absent_inputs(plan,
                                                                            CATENARY_UNIT)},
                                resume=start, checkpoint=take, checkpoint_every=every)
            result.warnings[:0] = plan.warnings + warnings
            result.calculated = calculated
            result.pipelined = pipelined
            _add_held_input_columns(plan, result, units, connections)
            return result
        except FmuError as exc:
            interrupts.check()  # an interrupt, not a failure, if a signal came first
            raise SimulationError(str(exc)) from None
        finally:
            for unit in units.values():
                unit.close()


def _add_held_input_columns(plan: Plan, result: RunResult, units: Dict[str, FmuUnit],
                            connections: Dict[str, Dict[str, str]]) -> None:
    """A pantograph base that no vehicle output drives (no vehicle unit: a fixed base, or
    a vehicle with fewer pantographs) is held at its initial value: record that value as
    the ``pan<k>_base_z``/``_vz`` column, for the catenary's pantographs only.  No
    acceleration column is made up for it."""
    catenary = units[CATENARY_UNIT]
    count = pantograph_count(plan, CATENARY_UNIT)
    feeds = wiring(list(units.values()), connections)[-1]
    extra = {}
    for name, value, feed in zip(catenary.input_names, catenary.input_values, feeds):
        match = _PAN_OUTPUT.match(name)
        if feed is not None or result.has(name) or not name.endswith(("_base_z", "_base_vz")):
            continue
        if count is not None and match and int(match.group(1)) > count:
            continue
        extra[name] = value
    if extra:
        result.columns.extend(extra)
        result.sources.update({name: (CATENARY_UNIT, name) for name in extra})
        result.data = np.hstack([result.data, np.tile(list(extra.values()),
                                                      (len(result.data), 1))])


def analysis_section(plan: Plan, result: RunResult) -> Optional[Tuple[float, float]]:
    """[x_start, x_end] of the statistics: the scenario's, else the catenary unit's
    (calculated parameters analysis_section_start/end), else None (the whole run)."""
    if plan.scenario.section is not None:
        return plan.scenario.section
    values = result.calculated.get(CATENARY_UNIT, {})
    lo, hi = values.get("analysis_section_start"), values.get("analysis_section_end")
    if lo is not None and hi is not None and hi > lo:
        return float(lo), float(hi)
    return None


def _position_column(result: RunResult, pan: str) -> Optional[str]:
    """The catenary's contact-point column of ``pan`` (the last unit keeps bare names)."""
    name = f"{pan}_x"
    if result.has(name) and result.sources.get(name, (CATENARY_UNIT,))[0] == CATENARY_UNIT:
        return name
    return None


def _analysis_window(plan: Plan, result: RunResult, pan: str) -> np.ndarray:
    section = analysis_section(plan, result)
    x_name = _position_column(result, pan)
    if section is None or x_name is None:
        return np.ones(len(result.data), dtype=bool)
    x = result.column(x_name)
    return (x >= section[0]) & (x <= section[1])


def pantographs_of(plan: Plan) -> List[str]:
    """pan1, and pan2 unless the catenary unit says it has one pantograph only."""
    count = pantograph_count(plan, CATENARY_UNIT)
    return ["pan1", "pan2"] if count is None or count >= 2 else ["pan1"]


def pantographs(plan: Plan, result: RunResult) -> List[str]:
    """The pantographs of the run whose contact force was recorded."""
    return [pan for pan in pantographs_of(plan) if result.has(f"{pan}_contact_force")]


def package_versions() -> Dict[str, str]:
    versions = {}
    for name in ("railcosim", "fmpy", "pythonfmu", "numpy", "scipy"):
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


def performance(result: RunResult) -> Dict[str, object]:
    """Wall time split into the units' doStep, the FMI get/set of the exchange, the master."""
    n, simulated = result.n_steps, result.n_steps * result.step
    inside = sum(result.unit_step_seconds.values()) + sum(result.unit_exchange_seconds.values())
    return {
        "wall_s": result.wall_seconds,
        "real_time_factor": result.wall_seconds / simulated,
        "us_per_step": 1e6 * result.wall_seconds / n,
        "unit_dostep_us_per_step": {k: 1e6 * v / n for k, v in result.unit_step_seconds.items()},
        "unit_get_set_us_per_step": {k: 1e6 * v / n
                                     for k, v in result.unit_exchange_seconds.items()},
        "master_own_us_per_step": 1e6 * (result.wall_seconds - inside) / n,
        # pipelined: the vehicle's "doStep" is the master's wait for the child's row
        "pipelined": result.pipelined,
    }


def column_units(plan: Plan, result: RunResult) -> Dict[str, Optional[str]]:
    """{column: unit} of results.csv, from the FMUs' model descriptions: the declared unit;
    "1" for an Integer or Boolean without one (a count, a flag); None for a Real whose
    FMU declares no unit."""
    units: Dict[str, Optional[str]] = {}
    for column in result.columns:
        if column == "time":
            units[column] = "s"
            continue
        unit, name = result.sources.get(column, (None, column))
        var = plan.fmus[unit].variables.get(name) if unit in plan.fmus else None
        if var is None:
            units[column] = None
        elif var.unit:
            units[column] = var.unit
        else:
            units[column] = "1" if var.type in ("Integer", "Boolean") else None
    return units


#: low-pass cut-off of the reported rail acceleration (README "Reproducing the paper":
#: below the element-passing frequency v / element_length, 240 Hz at 60 m/s on 0.25 m)
RAIL_ACC_LOWPASS_HZ = 100.0


def rail_summary(result: RunResult, interval: float) -> Optional[Dict[str, object]]:
    """Rail-level results of a vehicle unit with a monitored rail point (TrackTrain):
    rail acceleration (low-pass filtered and raw) and deflection there, wheel-rail forces
    of car 1 (static = their value at t = 0, the static equilibrium)."""
    if not result.has("rail_monitor_acc"):
        return None
    from .statistics import lowpass

    acc, defl = result.column("rail_monitor_acc"), result.column("rail_monitor_deflection")
    forces = np.array([result.column(f"wheel{i}_contact_force") for i in range(1, 5)
                       if result.has(f"wheel{i}_contact_force")])
    cutoff = RAIL_ACC_LOWPASS_HZ if RAIL_ACC_LOWPASS_HZ < 0.5 / interval else None
    out: Dict[str, object] = {
        "monitor_x_m": result.calculated.get(VEHICLE_UNIT, {}).get("rail_monitor_x"),
        "acc_lowpass_hz": cutoff,           # None: the output interval is too coarse
        "max_abs_acc_filtered_ms2": (float(np.abs(lowpass(acc, interval, cutoff)).max())
                                     if cutoff else None),
        "max_abs_acc_raw_ms2": float(np.abs(acc).max()),
        "deflection_range_mm": [float(1e3 * defl.min()), float(1e3 * defl.max())],
    }
    if forces.size:
        out["wheel_force_static_N"] = [float(f) for f in forces[:, 0]]
        out["wheel_force_range_N"] = [float(forces.min()), float(forces.max())]
    return out


def _vehicle_column(result: RunResult, name: str) -> Optional[str]:
    """The column of the vehicle unit's output ``name`` (prefixed when the catenary has it
    too), or None."""
    for column, (unit, output) in result.sources.items():
        if unit == VEHICLE_UNIT and output == name:
            return column
    return None


def _window_statistics(a: np.ndarray, x: np.ndarray, window: Tuple[float, float]
                       ) -> Dict[str, object]:
    """max |a| and RMS of ``a`` over the samples whose ``x`` lies in ``window`` (m,
    closed); without two such samples (the run did not get there) only the window."""
    inside = (x >= window[0]) & (x <= window[1])
    out: Dict[str, object] = {"window_x_m": [float(window[0]), float(window[1])],
                              "samples": int(inside.sum())}
    if inside.sum() >= 2:
        values = a[inside]
        out["covered_x_m"] = [float(x[inside].min()), float(x[inside].max())]
        out["max_abs_acc_ms2"] = float(np.max(np.abs(values)))
        out["rms_acc_ms2"] = float(np.sqrt(np.mean(values * values)))
    return out


def step_passage(plan: Plan, result: RunResult) -> Optional[Dict[str, object]]:
    """Pantograph-1 base acceleration around the stiffness step and away from it.

    The windows are the scenario's ``[analysis] step_window`` / ``background_window`` (m of
    pantograph-1 position, the vehicle unit's ``pan1_x``, relative to its ``step_position``);
    the statistics of each are max |a| and the RMS of the (unfiltered) ``pan1_base_az``.
    The background window, before the step, holds what the track alone (its random
    irregularity) does to the base in the same run.  None for a vehicle without a
    ``step_position`` parameter or without these outputs."""
    step_x = plan.parameter_value(VEHICLE_UNIT, "step_position")
    a_name, x_name = (_vehicle_column(result, n) for n in ("pan1_base_az", "pan1_x"))
    if step_x is None or a_name is None or x_name is None:
        return None
    step_x = float(step_x)
    a, x = result.column(a_name), result.column(x_name)
    out: Dict[str, object] = {"step_x_m": step_x}
    k1, k2 = (plan.parameter_value(VEHICLE_UNIT, n) for n in ("k1", "k2"))
    if k1 is not None and k2 is not None and float(k1) > 0:
        out["stiffness_ratio"] = float(k2) / float(k1)
    ramp = plan.parameter_value(VEHICLE_UNIT, "transition_length")
    if ramp is not None:
        out["transition_length_m"] = float(ramp)
    for key, window in (("step", plan.scenario.step_window),
                        ("background", plan.scenario.background_window)):
        out[key] = _window_statistics(a, x, (step_x + window[0], step_x + window[1]))
    return out


def summarise(plan: Plan, result: RunResult) -> Dict[str, object]:
    """summary.json content: statistics per pantograph over the analysis window, etc."""
    scenario = plan.scenario
    interval = scenario.output_interval
    summary: Dict[str, object] = {"schema_version": SUMMARY_SCHEMA_VERSION, "scenario": {
        "name": scenario.name, "file": str(scenario.path), "description": scenario.description,
        "speed_ms": scenario.speed, "speed_kmh": scenario.speed * 3.6,
        "step_s": scenario.step, "stop_time_s": result.n_steps * scenario.step,
        "n_steps": result.n_steps, "coupling": scenario.coupling,
        "lowpass_hz": scenario.lowpass_hz, "filter_order": scenario.filter_order,
        "parameters": plan.parameters, "raw": scenario.raw,
    }}
    section = analysis_section(plan, result)
    summary["analysis_section_m"] = list(section) if section else None
    for pan in pantographs(plan, result):
        window = _analysis_window(plan, result, pan)
        if window.sum() < 2:
            _warn(result.warnings,
                  f"{pan} never ran through the analysis section {section} m: its statistics "
                  "are taken over the whole run")
            window = np.ones(len(result.data), dtype=bool)
        lost = result.column(f"{pan}_contact_lost") > 0.5 \
            if result.has(f"{pan}_contact_lost") else None
        x_name = _position_column(result, pan)
        stats = contact_force_statistics(result.column(f"{pan}_contact_force"), window,
                                         interval, scenario.lowpass_hz, scenario.filter_order,
                                         lost)
        if x_name is not None:
            x = result.column(x_name)[window]
            stats["window_x_m"] = [float(x.min()), float(x.max())]
        t = result.column("time")[window]
        stats["window_t_s"] = [float(t.min()), float(t.max())]
        summary[pan] = stats
    if result.has("max_support_uplift"):
        summary["max_support_uplift_mm"] = float(1e3 * result.column("max_support_uplift")[-1])
    for name in ("pan1_base_az", "pan2_base_az"):
        if result.has(name):
            key = "max_abs_base_acc" if name == "pan1_base_az" else "max_abs_pan2_base_acc"
            summary[key] = float(np.max(np.abs(result.column(name))))
    passage = step_passage(plan, result)
    if passage is not None:
        summary["step_passage"] = passage
    if result.has("pan1_base_z"):
        z = result.column("pan1_base_z")
        summary["pan1_base_z_range_m"] = [float(z.min()), float(z.max())]
    if result.has("min_wheel_contact_force"):            # TrackTrain: running minimum
        running = result.column("min_wheel_contact_force")
        low = float(np.min(running))
        summary["min_wheel_contact_force_N"] = low
        if low < 0.0:
            when = float(result.column("time")[int(np.argmax(running < 0.0))])
            result.warnings.append(
                f"wheel lift: a wheel-rail contact force turns tensile from t = {when:.3f} s "
                f"(smallest {low:.0f} N); the vehicle model keeps its wheels in contact, so the "
                "results after it are not physical")
    rail = rail_summary(result, interval)
    if rail is not None:
        summary["rail"] = rail
    if scenario.en50318 and "pan1" in summary:
        values = dict(summary["pan1"])
        if "max_support_uplift_mm" in summary:
            values["max_support_uplift_mm"] = summary["max_support_uplift_mm"]
        summary["en50318"] = en50318.check(values, scenario.speed)
    summary["columns"] = column_units(plan, result)
    summary["fmus"] = {key: {"model_name": info.model_name, "guid": info.guid,
                             "file": str(info.path), "generation_tool": info.generation_tool,
                             "calculated_parameters": result.calculated.get(key, {})}
                       for key, info in plan.fmus.items()}
    summary["versions"] = package_versions()
    summary["performance"] = performance(result)
    summary["warnings"] = result.warnings
    return summary
