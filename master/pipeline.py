"""Pipelined one-way coupling: the upstream (vehicle) unit steps ahead in a second process.

The coupling is one-way (the catenary never acts back on the vehicle), so the vehicle
does not have to wait for the catenary: a child process runs the vehicle FMU through the
same steps t_k = k h as the lockstep loop and writes its outputs after each step into a
ring of rows in shared memory; the parent steps the catenary and takes row k when it
needs it.  Every number the parent sees is the one the lockstep loop would have read, so
results are bit-identical; only the wall time changes (the two doSteps overlap on two
cores).  It is for a single run with a second core free; sweep workers (daemonic
processes, sharing the cores) run lockstep.

    parent                                child (python -m railcosim.pipeline)
    PipelinedUnit(info, parameters) ──►   instantiate + initialize the FMU
      .output_names, .value(name)   ◄──   initial outputs, variable values (control pipe)
      .start(h, n)                  ──►   for k in range(n): take a free-slot token;
      .do_step(t, h): take a row token ◄──    doStep(k h, h); outputs -> ring[k mod R];
      .read_outputs(): copy row k,             give a row token
                       give a slot token
      .close()                      ──►   stop; terminate/free the FMU; remove its files

The child is a fresh interpreter started with ``subprocess`` (not multiprocessing's
spawn, which would re-run the caller's ``__main__``).  The ring is an anonymous memfd
mapped by both; tokens are single bytes on two pipes (blocking reads, batched), so a dead
child shows as end-of-file at once.  Lifetime: the child asks the kernel for SIGTERM when
its parent dies (prctl PR_SET_PDEATHSIG) and on SIGTERM/SIGINT frees the FMU and removes
its extraction folder before exiting; the memfd has no name, so a SIGKILLed parent leaves
no process, segment or folder behind.
"""
from __future__ import annotations

import mmap
import os
import pickle
import signal
import struct
import subprocess
import sys
import time as _time
import traceback
from pathlib import Path
from typing import Dict, Optional, Sequence

import numpy as np

from .fmu import FmuError, FmuInfo, inspect_fmu
from .pipeline_start import (RING_ROWS, _Child, can_pipeline,  # noqa: F401 - API
                             die_with_parent, discard_prestarted, prestart, take_prestarted)
from .simulation import FmuUnit, SimulationError, Unit

#: free ring slots are given back to the child this many at a time (at most a quarter
#: of the ring)
FREE_BATCH = 64
#: set by SIGTERM/SIGINT in the child; checked between steps (a handler that raised would
#: raise inside the slave's Python code during a doStep, which pythonfmu makes fatal)
_stop_requested = False


# ---------------------------------------------------------------- messages on a pipe
def _send(fd: int, message) -> None:
    data = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
    os.write(fd, struct.pack("<Q", len(data)) + data)


def _read_exact(fd: int, n: int) -> bytes:
    chunks = []
    while n:
        chunk = os.read(fd, n)
        if not chunk:
            raise EOFError
        chunks.append(chunk)
        n -= len(chunk)
    return b"".join(chunks)


def _receive_message(fd: int):
    (length,) = struct.unpack("<Q", _read_exact(fd, 8))
    return pickle.loads(_read_exact(fd, length))


class _Tokens:
    """Counting tokens on a pipe: ``take`` blocks until one is there (reads in batches)."""

    def __init__(self, read_fd: int):
        self.fd, self.available = read_fd, 0

    def take(self) -> bool:
        """False at end-of-file (the other side is gone)."""
        if not self.available:
            got = os.read(self.fd, 4096)
            if not got:
                return False
            self.available = len(got)
        self.available -= 1
        return True


# ---------------------------------------------------------------- the child
def _child(fds, warm: bool = False) -> int:
    control_in, control_out, ring_fd, rows_w, free_r, parent_pid = fds

    def stop(signum, frame):
        global _stop_requested
        _stop_requested = True

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    if not die_with_parent(parent_pid):
        return 0
    unit = None
    if warm:  # started ahead of its unit (prestart): load what the built-in units import
        try:
            import scipy.linalg  # noqa: F401
            import scipy.sparse  # noqa: F401
        except ImportError:  # pragma: no cover - a plug-in vehicle without scipy
            pass
    try:
        path, name, parameters, outputs, first_h = _receive_message(control_in)
        try:
            unit = FmuUnit(name, inspect_fmu(Path(path)), parameters, outputs=outputs)
        except FmuError as exc:
            _send(control_out, ("error", str(exc)))
            return 1
        if _stop_requested:
            return 0
        _send(control_out, ("ready", unit.output_names, unit.input_names, unit.input_values,
                            np.array(unit.read_outputs()), _start_values(unit)))
        # the first step t = 0 -> h needs nothing from the parent: take it now, while the
        # parent initializes the catenary (TrackTrain's first step builds its operators)
        first = _first_step(unit, first_h) if first_h else None
        while True:
            request = _receive_message(control_in)
            if request[0] == "value":
                try:
                    _send(control_out, ("value", unit.value(request[1])))
                except Exception as exc:  # noqa: BLE001 - reported to the parent
                    _send(control_out, ("error", f"{name}: reading {request[1]}: {exc}"))
            elif request[0] == "run":
                return _run(unit, request[1], request[2], control_out, ring_fd, rows_w,
                            free_r, first)
            else:  # "stop"
                return 0
    except (SystemExit, EOFError, BrokenPipeError):
        return 0
    except BaseException:  # noqa: BLE001 - the parent gets the message
        try:
            _send(control_out, ("error", traceback.format_exc(limit=4)))
        except OSError:
            pass
        return 1
    finally:
        if unit is not None:
            unit.close()


def _start_values(unit: FmuUnit) -> Dict[str, object]:
    """The unit's outputs and calculated parameters after initialization, by name (what
    the parent asks before the run: end_time, the pantographs' start positions), so that
    it need not ask while the child takes the first step; a variable that cannot be read
    is left out (the parent's request then reports why)."""
    values = {}
    for causality in ("output", "calculatedParameter"):
        for var in unit.info.of_causality(causality):
            try:
                values[var.name] = unit.value(var.name)
            except Exception:  # noqa: BLE001 - asked for (and reported) by the parent
                pass
    return values


def _first_step(unit: FmuUnit, h: float):
    """doStep(0, h) ahead of the "run" request (whose h is the same: ``PipelinedUnit.start``
    refuses another): ("row", outputs) or ("error", message)."""
    try:
        unit.do_step(0.0, h)
    except FmuError as exc:
        return ("error", str(exc))
    return ("row", np.array(unit.read_outputs()))


def _run(unit: FmuUnit, h: float, n: int, control_out: int, ring_fd: int, rows_w: int,
         free_r: int, first=None) -> int:
    width = len(unit.output_names)
    ring = mmap.mmap(ring_fd, 0)
    rows = np.frombuffer(ring, dtype=np.float64).reshape(-1, width)
    slots, free = len(rows), _Tokens(free_r)
    try:
        for k in range(n):
            if _stop_requested or not free.take():
                return 0  # told to stop, or the parent is gone
            if k == 0 and first is not None:  # taken before the request (_first_step)
                if first[0] == "error":
                    _send(control_out, first)
                    return 1
                rows[0] = first[1]
                os.write(rows_w, b"\x01")
                continue
            try:
                unit.do_step(k * h, h)
            except FmuError as exc:
                _send(control_out, ("error", str(exc)))
                return 1
            rows[k % slots] = unit.read_outputs()
            os.write(rows_w, b"\x01")
        _send(control_out, ("done", unit.step_seconds, unit.exchange_seconds))
        return 0
    finally:
        del rows
        ring.close()


# ---------------------------------------------------------------- the parent's proxy
class PipelinedUnit(Unit):
    """An upstream unit without connected inputs, stepped ahead in a child process.

    Behaves as ``FmuUnit`` for the loop: ``output_names``, ``input_names``,
    ``input_values``, ``value`` (before ``start``), ``do_step``, ``read_outputs``,
    ``close``; ``start(h, n)`` must be called once before the first ``do_step``."""

    def __init__(self, name: str, info: FmuInfo, parameters: Dict[str, object],
                 ring_rows: int = RING_ROWS, wait: bool = True,
                 outputs: Optional[Sequence[str]] = None, step: Optional[float] = None):
        """Starts the child; with ``wait=False`` the caller may do other work (instantiate
        the downstream unit) and must call ``ready()`` before using the unit.
        ``outputs``: the outputs to read and record (default: all of them).  ``step``: the
        run's communication step, if known now: the child then takes the first step
        (t = 0 -> step) as soon as the unit is initialized, and ``start`` must be given
        the same step."""
        self.name, self.info = name, info
        self.step_seconds = 0.0        # parent: waiting for the child's rows
        self.exchange_seconds = 0.0    # parent: copying rows
        self.child_step_seconds = 0.0  # child: inside doStep (reported at the end)
        self._process = None
        self._started, self._k = False, 0
        self._freed = 0                # slots read but not yet given back
        # (a batch is at most a quarter of the ring: the child keeps slots to run ahead)
        self._free_batch = max(1, min(FREE_BATCH, ring_rows // 4))
        n_out = len(info.of_causality("output")) if outputs is None else len(
            [v for v in info.of_causality("output") if v.name in set(outputs)])
        child = take_prestarted(ring_rows) or _Child(ring_rows)
        self._process, self._ring_fd = child.process, child.ring_fd
        self._control_out, self._control_in = child.control_out, child.control_in
        self._free_w, self._rows_tokens = child.free_w, _Tokens(child.rows_r)
        try:
            os.ftruncate(self._ring_fd, 8 * max(1, ring_rows * n_out))
            self._ring = mmap.mmap(self._ring_fd, 0)
        except BaseException:
            self.close()
            raise
        self._n_out = n_out
        self._first_step = step
        self._values: Dict[str, object] = {}
        try:
            _send(self._control_out, (str(info.path), name, dict(parameters),
                                      None if outputs is None else list(outputs), step))
        except BaseException:
            self.close()
            raise
        if wait:
            self.ready()

    def ready(self) -> None:
        """Wait until the child has initialized the FMU; take its initial outputs."""
        try:
            message = self._receive("ready")
            (_, self.output_names, self.input_names, self.input_values, initial,
             self._values) = message
            if len(self.output_names) != self._n_out:
                raise FmuError(f"{self.name}: the child reports {len(self.output_names)} "
                               f"outputs, the model description {self._n_out}")
        except BaseException:
            self.close()
            raise
        self._rows = np.frombuffer(self._ring, dtype=np.float64).reshape(-1, self._n_out)
        self._out = np.array(initial, dtype=float)

    def _receive(self, kind: str):
        try:
            message = _receive_message(self._control_in)
        except EOFError:
            code = self._process.wait(5.0) if self._process else None
            raise FmuError(f"{self.name}: the pipelined unit's process ended "
                           f"(exit code {code})") from None
        if message[0] == "error":
            raise FmuError(message[1])
        if message[0] != kind:
            raise FmuError(f"{self.name}: expected {kind!r} from the child, got {message[0]!r}")
        return message

    def value(self, name: str):
        """A variable's value after initialization (before ``start`` only): outputs and
        calculated parameters as the child reported them with "ready" (the child may
        have taken the first step since), anything else asked of the child."""
        if self._started:
            raise RuntimeError("value() of a pipelined unit is available before start() only")
        if name in self._values:
            return self._values[name]
        _send(self._control_out, ("value", name))
        return self._receive("value")[1]

    def start(self, h: float, n_steps: int) -> None:
        if self._first_step is not None and h != self._first_step:
            raise FmuError(f"{self.name}: the child took its first step with h = "
                           f"{self._first_step!r} s; this run's step is {h!r} s")
        _send(self._control_out, ("run", h, n_steps))
        self._started = True

    def set_inputs(self, values) -> None:
        if len(values):
            raise SimulationError(f"{self.name}: a pipelined unit takes no connected inputs")

    def do_step(self, t: float, h: float) -> None:
        begin = _time.perf_counter()
        if not self._rows_tokens.take():
            self._receive("error")  # raises the child's message (or that it died)
            raise FmuError(f"{self.name}: the pipelined unit stopped at t = {t:.6f} s")
        self.step_seconds += _time.perf_counter() - begin
        self._k += 1

    def read_outputs(self) -> np.ndarray:
        if self._k:
            begin = _time.perf_counter()
            self._out[:] = self._rows[(self._k - 1) % len(self._rows)]
            # the slot is free again; the tokens go to the child in batches: a child that
            # runs ahead waits for slots, and each token written then wakes it on the
            # other core (~5 us of this loop's critical path per write)
            self._freed += 1
            if self._freed >= self._free_batch:
                try:
                    os.write(self._free_w, b"\x01" * self._freed)
                except BrokenPipeError:
                    pass  # the child has made all its rows and exited: it needs no more
                self._freed = 0
            self.exchange_seconds += _time.perf_counter() - begin
        return self._out

    def close(self) -> None:
        process, self._process = self._process, None
        try:
            if process is not None:
                if process.poll() is None and self._started:
                    try:  # a finished child reports its own doStep time, then exits
                        os.set_blocking(self._control_in, False)
                        done = _receive_message(self._control_in)
                        if done[0] == "done":
                            self.child_step_seconds = done[1]
                    except (BlockingIOError, EOFError, OSError):
                        pass
                if process.poll() is None:
                    # a child stepping ahead waits for free ring slots, not for "stop":
                    # end-of-file on the token pipe tells it to stop (and free its FMU)
                    if hasattr(self, "_free_w"):
                        try:
                            os.close(self._free_w)
                        except OSError:
                            pass
                        del self._free_w
                    try:
                        _send(self._control_out, ("stop",))
                    except OSError:
                        pass
                    try:
                        process.wait(2.0)
                    except subprocess.TimeoutExpired:
                        process.terminate()  # SIGTERM: the child frees its FMU and files
                        try:
                            process.wait(10.0)
                        except subprocess.TimeoutExpired:
                            process.kill()
                            process.wait()
        finally:
            rows = getattr(self, "_rows", None)
            if rows is not None:
                del self._rows, rows
            for fd in ("_control_in", "_control_out", "_free_w"):
                if hasattr(self, fd):
                    try:
                        os.close(getattr(self, fd))
                    except OSError:
                        pass
                    delattr(self, fd)
            tokens = getattr(self, "_rows_tokens", None)
            if tokens is not None:
                try:
                    os.close(tokens.fd)
                except OSError:
                    pass
                self._rows_tokens = None
            ring = getattr(self, "_ring", None)
            if ring is not None:
                try:
                    ring.close()
                except BufferError:
                    pass
                os.close(self._ring_fd)
                self._ring = None


if __name__ == "__main__":
    raise SystemExit(_child([int(a) for a in sys.argv[1:7]], warm="--warm" in sys.argv[7:]))
