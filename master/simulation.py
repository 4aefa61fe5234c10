"""The co-simulation loop: units stepped in lockstep at one communication step.

Connections are made by variable name: every input of a unit is fed by the output
of the same name of a unit listed before it (here ``pan*_base_z`` and
``pan*_base_vz`` from the vehicle to the catenary), or by the output a unit's
``connections`` mapping names for it (a foreign vehicle's ``roof.z``).  Two orderings:

* ``gauss-seidel`` (default): in each step t -> t+h the upstream unit steps first
  and its end-of-step outputs (at t+h) are the downstream unit's inputs for the
  same step.  This is the paper's two-stage ("forward coupling") method exactly:
  stage 2 at step i uses W(t_{i+1}) computed by stage 1.
* ``jacobi``: every unit steps from the outputs at t (what parallel masters do).

The time grid is t_k = k*h for integer k (never accumulated), and the number of
steps is fixed before the run: ``n = round(stop_time / h)``.

An upstream unit whose inputs nothing feeds (the vehicle) does not depend on the others,
so in one process it is stepped in blocks of ``AHEAD_BLOCK`` steps ahead of them
(``AheadUnit``): the same numbers as stepping every unit every step in turn, with each
model's data in the caches for a whole block (a block never passes a checkpoint).
"""
from __future__ import annotations

import logging
import math
import time as _time
from dataclasses import dataclass, field
from typing import Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from . import interrupts
from .fmu import FmuInfo, FmuInstance

log = logging.getLogger("railcosim.master")

#: at most this many communication steps a run (at ~1 ms a step, 10^8 steps are more
#: than a day of computing): a larger count is a mistake (a tiny speed, a tiny step)
MAX_STEPS = 10**8
#: at most this much memory for the recorded rows (rows x columns x 8 bytes)
MAX_RECORD_BYTES = 2 * 1024**3

class SimulationError(RuntimeError):
    """The run failed; the message names the unit, the time and the FMU's log lines."""


class Unit:
    """What the loop needs of a unit (an FMU, or a recorded table)."""

    name: str
    output_names: List[str]
    input_names: List[str]
    input_values: List[float]   # the Real inputs' values after initialization

    def set_inputs(self, values: Sequence[float]) -> None: ...
    def do_step(self, t: float, h: float) -> None: ...
    def read_outputs(self) -> np.ndarray:
        """The outputs after the last step (an array the unit may reuse: read, don't keep)."""
    def close(self) -> None: ...


class FmuUnit(Unit):
    """An FMU instance with pre-built buffers for its outputs (all types) and Real inputs."""

    def __init__(self, name: str, info: FmuInfo, parameters: Dict[str, object],
                 initial_inputs: Optional[Dict[str, float]] = None,
                 instance: Optional[FmuInstance] = None,
                 outputs: Optional[Sequence[str]] = None):
        """``instance``: an already instantiated (not yet initialized) FmuInstance of
        ``info`` to take over, e.g. one instantiated while another unit was starting.
        ``outputs``: the outputs to read and record (default: all of them)."""
        self.name = name
        self.info = info
        self.instance = instance if instance is not None else FmuInstance(info, name)
        self.step_seconds = 0.0       # time spent inside doStep
        self.exchange_seconds = 0.0   # time spent inside the get/set calls of the coupling
        try:
            # outputs grouped by FMI type, so that each type is one get call into a slice
            types = ("Real", "Integer", "Boolean")
            wanted = None if outputs is None else set(outputs)
            outputs = [v for vtype in types for v in info.of_causality("output")
                       if v.type == vtype and (wanted is None or v.name in wanted)]
            self.output_names = [v.name for v in outputs]
            self.input_names = [v.name for v in info.of_causality("input") if v.type == "Real"]
            inputs = {k: v for k, v in (initial_inputs or {}).items() if k in self.input_names}
            self.instance.initialize(parameters, 0.0, None, inputs=inputs)
            #: the inputs' values after initialization (what an unconnected input keeps)
            self.input_values = [float(inputs[n]) if n in inputs else
                                 _start_value(info.variables[n]) for n in self.input_names]
            self._readers = []
            start = 0
            for vtype in types:
                names = [v.name for v in outputs if v.type == vtype]
                if names:
                    self._readers.append((slice(start, start + len(names)),
                                          self.instance.buffer(names, vtype)))
                    start += len(names)
            self._inputs = self.instance.buffer(self.input_names)
            self._out = np.zeros(len(self.output_names))
        except BaseException:
            self.instance.close()
            raise

    def value(self, name: str):
        return self.instance.get_value(name)

    def set_inputs(self, values: Sequence[float]) -> None:
        start = _time.perf_counter()
        self._inputs.write(values)
        self.exchange_seconds += _time.perf_counter() - start

    def do_step(self, t: float, h: float) -> None:
        start = _time.perf_counter()
        self.instance.do_step(t, h)
        self.step_seconds += _time.perf_counter() - start

    def read_outputs(self) -> np.ndarray:
        start = _time.perf_counter()
        out = self._out
        for part, reader in self._readers:
            out[part] = reader.read()
        self.exchange_seconds += _time.perf_counter() - start
        return out

    def close(self) -> None:
        self.instance.close()


def _start_value(variable) -> float:
    try:
        return float(variable.start) if variable.start is not None else 0.0
    except ValueError:
        return 0.0


class TableUnit(Unit):
    """Replays recorded outputs: after the k-th step its outputs are row k+1 of ``table``.

    Used to drive a unit from a stored history (the paper's two-stage method).
    """

    def __init__(self, name: str, columns: Dict[str, np.ndarray]):
        self.name = name
        self.output_names = list(columns)
        self.input_names = []
        self.input_values = []
        self._data = np.column_stack([np.asarray(columns[c], dtype=float)
                                      for c in self.output_names])
        self._k = 0
        self.step_seconds = 0.0
        self.exchange_seconds = 0.0

    def set_inputs(self, values) -> None:
        pass

    def do_step(self, t: float, h: float) -> None:
        self._k += 1
        if self._k >= len(self._data):
            raise SimulationError(f"{self.name}: recorded history ends at row "
                                  f"{len(self._data) - 1}, step {self._k} requested")

    def read_outputs(self) -> np.ndarray:
        return self._data[self._k]

    def close(self) -> None:
        pass


#: an upstream unit without connected inputs is stepped this many steps ahead of the
#: others in one process (``AheadUnit``); 1: every unit steps every step in turn
AHEAD_BLOCK = 256


class AheadUnit(Unit):
    """An upstream unit without connected inputs, stepped in blocks ahead of the loop, in
    this process: the outputs of the next ``block`` steps are made at once and handed out
    one step at a time.  Nothing the unit sees changes (no inputs; the same t_k = k h), so
    every number is the one of the step-by-step loop; only the order of the two models'
    work differs.  Stepped in turn, every step, each model evicts the other's arrays from
    the caches (TrackTrain's step ~220 us in the alternating loop against ~140 us alone,
    the catenary's ~220 against ~180); in blocks each runs on its own data.

    A failure of the unit at a step ahead is raised when the loop reaches that step (the
    other units have then stepped up to it, as in the step-by-step loop).  A block never
    passes a multiple of ``align`` (the checkpoint interval): at a checkpoint the unit is
    at the loop's step, so its saved state is the loop's."""

    def __init__(self, unit: Unit, n_steps: int, block: int = AHEAD_BLOCK, align: int = 0):
        self.unit = unit
        self.name, self.output_names = unit.name, unit.output_names
        self.input_names, self.input_values = unit.input_names, unit.input_values
        self._n, self._block, self._align = n_steps, max(1, int(block)), int(align)
        self._rows = np.empty((self._block, len(self.output_names)))
        self._out = np.array(unit.read_outputs(), dtype=float)
        self._first = self._ready = 0      # the rows hold steps first .. ready - 1
        self._failure: Optional[Tuple[int, BaseException]] = None
        self._k = None                     # the step the loop is at (its next do_step)

    @property
    def step_seconds(self) -> float:
        return self.unit.step_seconds

    @property
    def exchange_seconds(self) -> float:
        return self.unit.exchange_seconds

    def set_inputs(self, values) -> None:
        if len(values):
            raise SimulationError(f"{self.name}: a unit stepped ahead takes no connected "
                                  "inputs")

    def do_step(self, t: float, h: float) -> None:
        k = round(t / h) if self._k is None else self._k
        if self._failure is None and k >= self._ready:
            self._fill(k, h)
        if self._failure is not None and k >= self._failure[0]:
            raise self._failure[1]
        self._out[:] = self._rows[k - self._first]
        self._k = k + 1

    def _fill(self, k: int, h: float) -> None:
        end = min(self._n, k + self._block)
        if self._align:
            end = min(end, (k // self._align + 1) * self._align)
        unit, rows = self.unit, self._rows
        self._first = k
        for i in range(k, end):           # end > k: the loop's k < n, k < next multiple
            try:
                unit.do_step(i * h, h)
            except Exception as exc:  # noqa: BLE001 - raised when the loop gets there
                self._failure = (i, exc)
                break
            rows[i - k] = unit.read_outputs()
            self._ready = i + 1

    def read_outputs(self) -> np.ndarray:
        return self._out

    def close(self) -> None:
        self.unit.close()


@dataclass
class RunResult:
    columns: List[str]
    data: np.ndarray                        # rows: recorded times; first column is time
    n_steps: int
    step: float
    wall_seconds: float
    unit_step_seconds: Dict[str, float]
    unit_exchange_seconds: Dict[str, float]
    warnings: List[str] = field(default_factory=list)
    #: unit -> calculated parameter -> value, read after initialization
    calculated: Dict[str, Dict[str, float]] = field(default_factory=dict)
    #: whether the vehicle unit ran ahead in a second process (railcosim.pipeline)
    pipelined: bool = False
    #: column -> (unit name, variable name) it records
    sources: Dict[str, Tuple[str, str]] = field(default_factory=dict)

    def column(self, name: str) -> np.ndarray:
        return self.data[:, self.columns.index(name)]

    def has(self, name: str) -> bool:
        return name in self.columns


class StepLimitError(ValueError):
    """A run would take more steps or memory than allowed (bad input, found before any
    step)."""


def n_steps_for(stop_time: float, step: float) -> int:
    """Number of communication steps to reach ``stop_time`` on the grid k*step."""
    ratio = stop_time / step
    if not math.isfinite(ratio) or ratio > MAX_STEPS:
        raise StepLimitError(
            f"stop_time {stop_time:g} s at run.step = {step:g} s is {ratio:.3g} steps: more "
            f"than the {MAX_STEPS:.0e} allowed (at ~1 ms a step over a day of computing); "
            "use a larger run.step, a shorter run.stop_time or a higher train.speed")
    n = int(math.floor(ratio + 1e-9))
    if n < 1:
        raise SimulationError(f"stop_time {stop_time} s is shorter than one step {step} s")
    return n


def check_record_size(n_steps: int, output_every: int, n_columns: int) -> None:
    """Refuse a record that would not fit in MAX_RECORD_BYTES (StepLimitError)."""
    rows = n_steps // output_every + 1
    size = rows * n_columns * 8
    if size > MAX_RECORD_BYTES:
        raise StepLimitError(
            f"{rows} recorded rows of {n_columns} columns need {size / 1024**3:.3g} GiB, more "
            f"than the {MAX_RECORD_BYTES / 1024**3:g} GiB allowed: use a larger "
            "run.output_interval or a shorter run.stop_time")


def column_names(units: Sequence[Unit]) -> List[str]:
    """time, then every unit's outputs in unit order.

    The naming rule: the LAST unit (the downstream one, here the catenary) keeps the bare
    names of all its outputs; an output of an earlier unit is named ``<unit>.<output>``
    when a later unit has an output of the same name, and bare otherwise.  Since the
    catenary unit is in every run, a name does not change between scenarios that use the
    same FMUs: ``pan1_x`` is always the catenary's contact point, ``track_train.pan1_x``
    the vehicle's pantograph position, with or without the other quantities."""
    columns = ["time"]
    for i, unit in enumerate(units):
        later = {name for other in units[i + 1:] for name in other.output_names}
        for name in unit.output_names:
            columns.append(f"{unit.name}.{name}" if name in later else name)
    return columns


def wiring(units: Sequence[Unit], connections: Optional[Dict[str, Dict[str, str]]] = None
           ) -> List[List[Optional[Tuple[int, int]]]]:
    """For each unit, for each Real input, the (unit index, output index) feeding it, or
    None.  ``connections[unit name][input]`` names the upstream output feeding ``input``
    (default: the output of the same name of the nearest earlier unit having one)."""
    connections = connections or {}
    result = []
    for j, unit in enumerate(units):
        mapping = connections.get(unit.name, {})
        sources = []
        for name in unit.input_names:
            source = mapping.get(name, name)
            for i in range(j - 1, -1, -1):
                if source in units[i].output_names:
                    sources.append((i, units[i].output_names.index(source)))
                    break
            else:
                sources.append(None)
        result.append(sources)
    return result


@dataclass
class LoopState:
    """The master's own state after ``k`` steps: what a checkpoint keeps besides the units'
    FMU states (the recorded rows so far, each unit's latest outputs)."""

    k: int
    row: int
    data: np.ndarray              # rows 0..row
    outputs: List[np.ndarray]


def cosimulate(units: Sequence[Unit], step: float, n_steps: int, *, coupling: str = "gauss-seidel",
               output_every: int = 1, progress: Optional[Callable[[int, int], None]] = None,
               connections: Optional[Dict[str, Dict[str, str]]] = None,
               unused_inputs: Optional[Dict[str, Sequence[str]]] = None,
               resume: Optional[LoopState] = None,
               checkpoint: Optional[Callable[[LoopState], None]] = None,
               checkpoint_every: int = 0) -> RunResult:
    """Step ``units`` (upstream first) ``n_steps`` times and record their outputs.

    ``resume`` continues from a LoopState (the units already restored to that step);
    ``checkpoint(state)`` is called every ``checkpoint_every`` steps (never after the
    last).  A signal received during a step (``interrupts``) ends the loop after it.

    Every input left unconnected is held at its value after initialization; it is
    reported (a warning, also logged) when an upstream unit could have fed it, unless
    ``unused_inputs[unit name]`` lists it (an input of a part the run does not have)."""
    if coupling not in ("gauss-seidel", "jacobi"):
        raise ValueError(f"coupling = {coupling!r}: must be 'gauss-seidel' or 'jacobi'")
    wires = wiring(units, connections)
    warnings = []
    unused_inputs = unused_inputs or {}
    for j, (unit, feeds) in enumerate(zip(units, wires)):
        for name, src in zip(unit.input_names, feeds):
            if src is None and j > 0 and name not in unused_inputs.get(unit.name, ()):
                warning = f"{unit.name}.{name} is not connected: held at its start value"
                log.warning("%s", warning)
                warnings.append(warning)
    columns = column_names(units)
    sources = dict(zip(columns[1:], [(u.name, n) for u in units for n in u.output_names]))
    check_record_size(n_steps, output_every, len(columns))
    n_rows = n_steps // output_every + 1
    data = np.empty((n_rows, len(columns)))
    offsets = np.cumsum([1] + [len(u.output_names) for u in units])
    # the latest outputs of each unit: the unit's own array, refreshed in place or replaced
    outputs = [u.read_outputs() for u in units]

    def record(row: int, t: float) -> None:
        data[row, 0] = t
        for u, out in enumerate(outputs):
            data[row, offsets[u]:offsets[u + 1]] = out

    connected = [[(k, src) for k, src in enumerate(feeds) if src is not None]
                 for feeds in wires]
    # unconnected inputs keep the value they had after initialization
    buffers = [np.array(u.input_values, dtype=float) for u in units]

    def feed(j: int) -> None:
        if connected[j]:
            buf = buffers[j]
            for k, (i, o) in connected[j]:
                buf[k] = outputs[i][o]
            units[j].set_inputs(buf)

    first, row = 0, 0
    if resume is not None:
        if resume.data.shape[1] != len(columns) or resume.row + 1 > n_rows or \
                len(resume.outputs) != len(units):
            raise SimulationError("the checkpoint does not fit this run's record")
        if any(getattr(unit, "start", None) is not None for unit in units):
            raise SimulationError("a pipelined unit cannot resume from a checkpoint")
        first, row = resume.k, resume.row
        data[: row + 1] = resume.data[: row + 1]
        outputs = [np.array(o, dtype=float) for o in resume.outputs]
    else:
        record(0, 0.0)
    for unit in units:  # a pipelined unit learns the step grid before its first step
        start = getattr(unit, "start", None)
        if start is not None:
            start(step, n_steps)
    if AHEAD_BLOCK > 1 and len(units) > 1 and isinstance(units[0], FmuUnit) \
            and not connected[0]:  # the upstream unit steps ahead in blocks (AheadUnit)
        units = [AheadUnit(units[0], n_steps, AHEAD_BLOCK, checkpoint_every
                           if checkpoint is not None else 0)] + list(units[1:])
    wall = _time.perf_counter()
    report_every = max(1, n_steps // 200)
    for k in range(first, n_steps):
        t = k * step
        if coupling == "gauss-seidel":
            for j, unit in enumerate(units):
                feed(j)
                unit.do_step(t, step)
                outputs[j] = unit.read_outputs()
        else:
            for j in range(len(units)):
                feed(j)
            for unit in units:
                unit.do_step(t, step)
            for j, unit in enumerate(units):
                outputs[j] = unit.read_outputs()
        if (k + 1) % output_every == 0:
            row += 1
            record(row, (k + 1) * step)
        interrupts.check()
        if checkpoint is not None and checkpoint_every and (k + 1) % checkpoint_every == 0 \
                and k + 1 < n_steps:
            checkpoint(LoopState(k + 1, row, data[: row + 1], outputs))
        if progress is not None and ((k + 1) % report_every == 0 or k + 1 == n_steps):
            progress(k + 1, n_steps)
    wall = _time.perf_counter() - wall
    return RunResult(columns, data[: row + 1], n_steps, step, wall,
                     {u.name: u.step_seconds for u in units},
                     {u.name: u.exchange_seconds for u in units}, warnings,
                     sources=sources)
