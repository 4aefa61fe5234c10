"""The run's figures drawn in helper processes that load matplotlib while the run steps.

Importing matplotlib costs ~0.25 s and drawing fig5 and fig6 another ~0.25 s, one after
the other, at the end of every ``railcosim run``.  ``FigureWorkers`` starts fresh
interpreters (``python -m railcosim.figure_workers``) before the run: each imports
matplotlib at nice 19 (so it takes idle CPU, not the stepping loop's) and waits.  After
the run the figures' jobs (the plotting function's name in ``railcosim.plots`` and its
arguments, pickled on a pipe) are shared out over the workers, which draw them into the
staging folder and answer, while the master writes results.csv.  ``railcosim run``
starts one worker; a second (one figure each, in parallel) only for a run that is not
pipelined: in a pipelined run the second core is the vehicle's, and the idle time it
leaves (the vehicle steps faster than the catenary and waits for ring slots) is enough
for one matplotlib import, not for two (measured: with two, neither was ready when the
run ended, and the master drew both figures itself).  The figures are the bytes the same
functions draw in the master's process.
A worker says "ready" once matplotlib is loaded; where the machine left no idle CPU for
that during the run (a worker not ready when the run ends), the master draws the figures
itself as before (``plots.start_figures``), so a busy machine is no worse off.

Lifetime: a worker asks the kernel for SIGTERM when its parent dies (PR_SET_PDEATHSIG),
ignores SIGINT (the parent's Ctrl-C reaches the whole process group; the parent ends
the workers itself), and is killed by ``close`` (it holds nothing between jobs).  Any
failure of a worker
(it could not start, died, or its drawing raised) is reported by ``draw`` as the
exception it would have raised in the parent (a RuntimeError with the worker's
traceback); the caller then knows nothing was half-drawn: a figure is written to its
final name only after it is complete (``plots`` saves into the staging folder, which is
removed on failure).
"""
from __future__ import annotations

import os
import pickle
import select
import signal
import struct
import subprocess
import sys
import time
from typing import List, Optional, Sequence, Tuple

#: niceness of the workers: their matplotlib import takes CPU the stepping loop leaves
NICE = 19


def available() -> Optional[str]:
    """None when figure workers help here, else why not (one core: nothing to overlap)."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return "needs Linux"
    if cores < 2:
        return f"only {cores} core is available"
    return None


def _write_message(stream, message) -> None:
    data = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
    stream.write(struct.pack("<Q", len(data)) + data)
    stream.flush()


def _read_message(stream):
    head = stream.read(8)
    if len(head) < 8:
        raise EOFError
    (n,) = struct.unpack("<Q", head)
    data = stream.read(n)
    if len(data) < n:
        raise EOFError
    return pickle.loads(data)


class FigureWorkers:
    """``n`` warm figure processes; ``draw(jobs)`` runs one job per worker in parallel."""

    def __init__(self, n: int = 2):
        self._workers: List[subprocess.Popen] = []
        self._ready: List[bool] = []
        self.add(n)

    def add(self, n: int = 1) -> None:
        """Start ``n`` more workers (their jobs are shared out over all of them)."""
        from .pipeline_start import helper_environment

        try:
            for _ in range(n):
                self._workers.append(subprocess.Popen(
                    [sys.executable, "-m", "railcosim.figure_workers", str(os.getpid())],
                    stdin=subprocess.PIPE, stdout=subprocess.PIPE, close_fds=True,
                    env=helper_environment()))
                self._ready.append(False)
        except BaseException:
            self.close()
            raise

    def __enter__(self) -> "FigureWorkers":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def ready(self, timeout: float = 0.0) -> bool:
        """Whether every worker has loaded matplotlib and drawn its warm-up figure (waits
        at most ``timeout`` seconds).  A worker that is not ready yet (a busy machine left
        no idle CPU for its nice-19 import) would draw slower than this process: the
        caller then draws here instead."""
        if not self._workers:
            return False
        deadline = time.monotonic() + max(0.0, timeout)
        for i, worker in enumerate(self._workers):
            while not self._ready[i]:
                left = max(0.0, deadline - time.monotonic())
                readable, _, _ = select.select([worker.stdout], [], [], left)
                if not readable:
                    return False
                try:
                    message = _read_message(worker.stdout)
                except EOFError:
                    return False
                self._ready[i] = message == ("ready",)
                if not self._ready[i]:
                    return False
        return True

    def draw(self, jobs: Sequence[Tuple[str, tuple, dict]]) -> List[object]:
        """Run ``railcosim.plots.<name>(*args, **kwargs)`` for every job, job i on worker
        i mod n, and return their results in order.  Raises RuntimeError naming the
        first job that failed (its traceback, or that its worker died)."""
        return self.submit(jobs)()

    def submit(self, jobs: Sequence[Tuple[str, tuple, dict]]):
        """Send the jobs (as ``draw``) and return at once a function that waits for them
        and returns their results (raising as ``draw`` does)."""
        if not self._workers:
            raise RuntimeError("the figure workers are closed")
        self.ready(timeout=60.0)  # consume the ready messages (a worker still importing)
        batches = [list(range(i, len(jobs), len(self._workers)))
                   for i in range(len(self._workers))]
        failure = []
        pending = []
        for worker, batch in zip(self._workers, batches):
            if batch:
                try:
                    _write_message(worker.stdin, [jobs[i] for i in batch])
                    pending.append((worker, batch))
                except (BrokenPipeError, OSError) as exc:
                    failure.append(f"figure worker {worker.pid} is gone ({exc})")

        def collect() -> List[object]:
            results: List[object] = [None] * len(jobs)
            for worker, batch in pending:
                try:
                    status, payload = _read_message(worker.stdout)
                except EOFError:
                    failure.append(f"figure worker {worker.pid} ended (exit code "
                                   f"{worker.poll()}) drawing {jobs[batch[0]][0]}")
                    continue
                if status == "ok":
                    for i, value in zip(batch, payload):
                        results[i] = value
                else:
                    failure.append(payload)
            if failure:
                raise RuntimeError(failure[0])
            return results

        return collect

    def close(self) -> None:
        """End the workers.  They hold nothing between jobs (a job's figure is written
        before its answer, and ``collect`` waits for every answer), so they are killed:
        a worker still importing matplotlib does not delay the command's exit."""
        workers, self._workers = self._workers, []
        for worker in workers:
            worker.kill()
        for worker in workers:
            worker.wait()
            for stream in (worker.stdin, worker.stdout):
                try:
                    stream.close()
                except OSError:
                    pass


def _worker(parent_pid: int) -> int:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    from .pipeline_start import die_with_parent
    if not die_with_parent(parent_pid):
        return 0
    try:
        os.nice(NICE)
    except OSError:  # pragma: no cover - not allowed here: run at the same priority
        pass
    source, sink = sys.stdin.buffer, sys.stdout.buffer
    sys.stdout = sys.stderr  # nothing but messages on the pipe
    from . import plots
    plots.warm_up()
    try:
        _write_message(sink, ("ready",))
    except (BrokenPipeError, OSError):
        return 0
    while True:
        try:
            batch = _read_message(source)
        except EOFError:
            return 0
        try:
            answer = ("ok", [getattr(plots, name)(*args, **kwargs)
                             for name, args, kwargs in batch])
        except BaseException:  # noqa: BLE001 - the parent gets the message
            import traceback
            answer = ("error", f"drawing {batch[0][0]} failed:\n"
                               + traceback.format_exc(limit=6))
        try:
            _write_message(sink, answer)
        except (BrokenPipeError, OSError):
            return 0


if __name__ == "__main__":
    raise SystemExit(_worker(int(sys.argv[1])))
