"""Starting the pipelined vehicle's child process (``railcosim.pipeline``), standard
library only: ``railcosim run`` starts it first thing, before this process imports numpy,
FMPy or the master's modules, so that the child's own imports (numpy, FMPy, scipy) run on
the second core while this process loads, checks the scenario and builds the plan."""
from __future__ import annotations

import ctypes
import multiprocessing as mp
import os
import signal
import subprocess
import sys
from typing import Optional

#: rows of outputs the child may run ahead of the parent (< the 64 KiB pipe capacity)
RING_ROWS = 1024
_PR_SET_PDEATHSIG = 1


#: the BLAS libraries' thread-pool sizes that the run's processes set to one thread (unless
#: the environment sets them): numpy's and scipy's OpenBLAS, MKL
BLAS_THREADS = ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def single_thread_blas(env) -> dict:
    """``env`` (a mapping, e.g. ``os.environ``) with every ``BLAS_THREADS`` variable it does
    not set set to 1; returns what it set.

    A run's processes each step one unit, and their BLAS calls are too small to gain from
    a second thread.  With the default pools (one thread per core, in numpy's OpenBLAS and
    again in scipy's) the helper threads that wake up for a call run on the other core,
    whose process is stepping the other unit: the pipelined catenary's process spent
    1.68-1.94 s on the loop with them, 1.52-1.62 s without (paper-v60-soft, 3 runs each),
    and the whole command took x0.91 / x0.96 of the time (farm-bench, 8 pairs, twice).
    A pool is sized when its library loads, so this acts on processes that have not
    imported numpy yet: the run's helper processes and the command's own process."""
    added = {}
    for key in BLAS_THREADS:
        if key not in env:
            env[key] = added[key] = "1"
    return added


def helper_environment() -> dict:
    """The environment of a run's helper processes (the pipelined child, the figure
    workers): this process's, with one-thread BLAS pools (``single_thread_blas``)."""
    env = dict(os.environ)
    single_thread_blas(env)
    return env


def die_with_parent(parent_pid: int) -> bool:
    """In a helper process: ask the kernel for SIGTERM when the parent dies
    (PR_SET_PDEATHSIG); False if the parent (``parent_pid``) already died before the
    request took effect (the helper should then just exit)."""
    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    return os.getppid() == parent_pid


def can_pipeline() -> Optional[str]:
    """None when a pipelined run is possible here, else the reason it is not."""
    if mp.current_process().daemon:
        return "this process is daemonic (e.g. a sweep worker)"
    if not sys.platform.startswith("linux"):
        return "the pipelined master needs Linux (memfd, parent-death signal)"
    cores = len(os.sched_getaffinity(0))
    if cores < 2:
        return f"only {cores} core is available to this process"
    return None


# ---------------------------------------------------------------- starting the child
class _Child:
    """A child process with its pipes and its (not yet sized) ring, before it has a unit."""

    def __init__(self, ring_rows: int, warm: bool = False):
        self.ring_rows = ring_rows
        self.process = None
        self.ring_fd = os.memfd_create("railcosim-pipeline-ring")
        to_child_r, self.control_out = os.pipe()
        self.control_in, from_child_w = os.pipe()
        self.rows_r, rows_w = os.pipe()
        free_r, self.free_w = os.pipe()
        child_fds = (to_child_r, from_child_w, self.ring_fd, rows_w, free_r)
        try:
            os.write(self.free_w, b"\x01" * ring_rows)
            self.process = subprocess.Popen(
                [sys.executable, "-m", "railcosim.pipeline", *map(str, child_fds),
                 str(os.getpid()), *(["--warm"] if warm else [])],
                pass_fds=child_fds, close_fds=True, env=helper_environment())
        except BaseException:
            self.discard()
            raise
        finally:
            for fd in child_fds[:2] + child_fds[3:]:
                os.close(fd)

    def discard(self) -> None:
        """End a child that never got a unit: it holds no FMU and no files yet (it may
        still be importing), so it is killed."""
        if self.process is not None:
            self.process.kill()
            self.process.wait()
        for fd in (self.control_out, self.control_in, self.rows_r, self.free_w, self.ring_fd):
            try:
                os.close(fd)
            except OSError:
                pass


_prestarted: Optional[_Child] = None


def prestart() -> None:
    """Start the next pipelined unit's child process now, so that it imports numpy, FMPy
    and scipy while this process still checks the scenario and builds the plan; the next
    ``PipelinedUnit`` (with the default ring) adopts it.  ``discard_prestarted`` ends it
    when no unit took it.  Does nothing where a run cannot be pipelined."""
    global _prestarted
    if _prestarted is None and can_pipeline() is None:
        _prestarted = _Child(RING_ROWS, warm=True)


def take_prestarted(ring_rows: int) -> Optional[_Child]:
    global _prestarted
    child = _prestarted
    if child is None or child.ring_rows != ring_rows or child.process.poll() is not None:
        return None
    _prestarted = None
    return child


def discard_prestarted() -> None:
    global _prestarted
    child, _prestarted = _prestarted, None
    if child is not None:
        child.discard()
