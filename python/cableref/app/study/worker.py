"""The process a study's cases run in, and its supervisor.

``python -m cableref.app.study.worker`` reads one case payload per line (JSON) on stdin and
writes its row (JSON) on the line protocol's own descriptor; anything else the run prints goes to
stderr. A :class:`CaseWorker` keeps one such process, sends it a case, waits at most the case's
timeout and kills it when the case hangs or restarts it when it crashed: the case is then the row
of status ``timeout`` or ``crashed``, and the next case gets a fresh process.

:func:`execute` is what the local pool's threads and a Dask task both call, so a case runs the
same way (the same child process, the same JSON) wherever it is scheduled. A subprocess rather
than ``multiprocessing``: a Dask worker is a daemonic process, which may not start
``multiprocessing`` children.
"""

from __future__ import annotations

import json
import os
import selectors
import subprocess
import sys
import threading
import time
import weakref
from typing import IO, Any

#: A row of a case that never gave one (the process hung or died).
FAILED_FIELDS = ("case_id", "case", "replicate", "seed", "values", "sensor", "cell")


def failed_row(p: dict[str, Any], status: str, error: str, wall_s: float) -> dict[str, Any]:
    return {
        "case_id": p["case_id"],
        "case": p["case"],
        "replicate": p["replicate"],
        "seed": p["seed"],
        **p["values"],
        "sensor": p["sensor"],
        "cell": p["cell"],
        "status": status,
        "converged": False,
        "error": error,
        "wall_s": wall_s,
    }


class CaseWorker:
    """One worker process, started on first use and again after it died or was killed."""

    def __init__(self, stderr: IO[bytes] | int | None = subprocess.DEVNULL) -> None:
        self._proc: subprocess.Popen[bytes] | None = None
        self._stderr = stderr
        self._buf = b""
        _workers.add(self)

    def _start(self) -> subprocess.Popen[bytes]:
        if self._proc is None or self._proc.poll() is not None:
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "cableref.app.study.worker"],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                stderr=self._stderr,
                env={**os.environ, "MPLBACKEND": "Agg", "OMP_NUM_THREADS": "1"},
            )
            self._buf = b""
        return self._proc

    def run(self, p: dict[str, Any], timeout_s: float) -> dict[str, Any]:
        """The row of case ``p``; a hang past ``timeout_s`` or a crash is a failed row."""
        t0 = time.perf_counter()
        proc = self._start()
        assert proc.stdin is not None and proc.stdout is not None
        try:
            proc.stdin.write(json.dumps(p).encode() + b"\n")
            proc.stdin.flush()
        except OSError:
            return self._died(p, t0)
        line = self._readline(proc, t0 + timeout_s)
        if line is None:
            if time.perf_counter() >= t0 + timeout_s:  # not an end of the output: a hang
                self.close()
                wall = time.perf_counter() - t0
                return failed_row(p, "timeout", f"no row within {timeout_s:g} s", wall)
            return self._died(p, t0)
        row: dict[str, Any] = json.loads(line)
        return row

    def _died(self, p: dict[str, Any], t0: float) -> dict[str, Any]:
        assert self._proc is not None
        code = self._proc.wait()
        self._proc = None
        return failed_row(
            p, "crashed", f"worker process exited with code {code}", time.perf_counter() - t0
        )

    def _readline(self, proc: subprocess.Popen[bytes], deadline: float) -> bytes | None:
        assert proc.stdout is not None
        fd = proc.stdout.fileno()
        with selectors.DefaultSelector() as sel:
            sel.register(fd, selectors.EVENT_READ)
            while b"\n" not in self._buf:
                left = deadline - time.perf_counter()
                if left <= 0 or not sel.select(left):
                    return None
                chunk = os.read(fd, 1 << 16)
                if not chunk:
                    return None
                self._buf += chunk
        line, _, self._buf = self._buf.partition(b"\n")
        return line

    def close(self) -> None:
        if self._proc is not None:
            if self._proc.poll() is None:
                self._proc.kill()
            self._proc.wait()
            for f in (self._proc.stdin, self._proc.stdout):
                if f is not None:
                    f.close()
            self._proc = None


_local = threading.local()
_workers: weakref.WeakSet[CaseWorker] = weakref.WeakSet()


def execute(p: dict[str, Any], timeout_s: float) -> dict[str, Any]:
    """Run case ``p`` in this thread's worker process (started on first use): the local pool's
    threads and a Dask task call this."""
    w = getattr(_local, "worker", None)
    if w is None:
        w = _local.worker = CaseWorker()
    return w.run(p, timeout_s)


def close_all_workers() -> None:
    """Kill every worker process of this process (a study that ends or is interrupted)."""
    for w in list(_workers):
        w.close()


def main() -> None:
    """The worker process: one payload per line in, one row per line out."""
    from cableref.app.study.cases import run_case

    proto = os.fdopen(os.dup(1), "w", encoding="utf-8")
    os.dup2(2, 1)  # whatever a run prints goes to stderr, never into the protocol
    sys.stdout = sys.stderr
    for line in sys.stdin:
        if not line.strip():
            continue
        row = run_case(json.loads(line))
        proto.write(json.dumps(row) + "\n")
        proto.flush()


if __name__ == "__main__":
    main()
