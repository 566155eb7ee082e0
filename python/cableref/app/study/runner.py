"""Run a study: the cases not yet in its dataset, on a pool of local worker processes (the
default) or on a Dask distributed cluster, their rows written in batches as they come.

Both schedulers call the same :func:`~cableref.app.study.worker.execute` (a case in a worker
process of its own, with the case's timeout), so a case gives the same row wherever it runs.
The rows are written by this process only: a Dask worker needs the package, not ``DIR``.
"""

from __future__ import annotations

import os
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cableref.app.study.cases import check_case, payload
from cableref.app.study.spec import Case, StudySpec
from cableref.app.study.store import StudyStore
from cableref.app.study.worker import close_all_workers, execute, failed_row
from cableref.base.errors import InputError

OK_STATUSES = ("converged",)
FAILED_STATUSES = ("error", "timeout", "crashed")


@dataclass
class StudyProgress:
    """What the progress bar shows: cases done (this run and before), failed, the total."""

    total: int
    done_before: int
    done: int = 0
    failed: int = 0
    started: float = field(default_factory=time.perf_counter)

    @property
    def rate_per_min(self) -> float:
        dt = time.perf_counter() - self.started
        return 60.0 * self.done / dt if dt > 0 else 0.0


Progress = Callable[[StudyProgress, dict[str, Any] | None], None]


def check_cases(spec: StudySpec, cases: list[Case]) -> None:
    """Check every axis value once (the first case with each value): a value the cell refuses
    is a ConfigError before anything runs."""
    seen: set[tuple[str, str]] = set()
    chosen: list[Case] = []
    for case in cases:
        new = {(k, repr(v)) for k, v in case.values.items()} - seen
        if new or not chosen:
            chosen.append(case)
            seen |= new
        if len(chosen) > 200:  # a Latin hypercube's values are all new: a sample is enough
            break
    with tempfile.TemporaryDirectory(prefix="cableref-study-") as tmp:
        for case in chosen:
            check_case(spec, case, Path(tmp))


def _local(
    payloads: list[dict[str, Any]], timeout: float, workers: int
) -> Iterator[dict[str, Any]]:
    pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="study")
    try:
        todo = iter(payloads)
        running: set[Future[dict[str, Any]]] = set()
        for p in todo:  # at most 2 per worker queued: an interrupt leaves few to cancel
            running.add(pool.submit(execute, p, timeout))
            if len(running) >= 2 * workers:
                break
        while running:
            finished, running = wait(running, return_when=FIRST_COMPLETED)
            for f in finished:
                yield f.result()
                nxt = next(todo, None)
                if nxt is not None:
                    running.add(pool.submit(execute, nxt, timeout))
    finally:
        pool.shutdown(wait=False, cancel_futures=True)
        close_all_workers()
        pool.shutdown(wait=True)


def _dask(payloads: list[dict[str, Any]], timeout: float, client: Any) -> Iterator[dict[str, Any]]:
    from distributed import as_completed

    futures = client.map(
        execute,
        payloads,
        [timeout] * len(payloads),
        key=[f"case-{p['case_id']}" for p in payloads],
        pure=False,
    )
    of = {f.key: p for f, p in zip(futures, payloads, strict=True)}
    try:
        for f in as_completed(futures):
            try:
                yield f.result()
            except Exception as exc:  # noqa: BLE001 (a worker lost past dask's retries)
                yield failed_row(of[f.key], "crashed", f"dask: {type(exc).__name__}: {exc}", 0.0)
    finally:
        client.cancel(futures)


def connect(scheduler: str) -> Any:
    """A Dask client of the scheduler at ``scheduler`` (``tcp://HOST:PORT``)."""
    try:
        from distributed import Client
    except ImportError:  # pragma: no cover - a dependency
        raise InputError("--scheduler: needs dask.distributed (pip install distributed)") from None
    try:
        return Client(scheduler, timeout=10)
    except (OSError, TimeoutError) as exc:
        raise InputError(f"--scheduler {scheduler}: cannot connect: {exc}") from None


def run_study(
    spec: StudySpec,
    root: Path,
    *,
    workers: int | None = None,
    client: Any = None,
    force: bool = False,
    progress: Progress | None = None,
    batch: int | None = None,
    flush_s: float = 30.0,
) -> StudyProgress:
    """Run the cases of ``spec`` that ``root`` does not hold yet; ``client``: a Dask client
    (None: ``workers`` local processes, default the CPU count). Rows are flushed every
    ``batch`` rows (default: a twentieth of the cases, 1 to 64) or ``flush_s`` seconds."""
    cases = spec.cases()
    check_cases(spec, cases)
    store = StudyStore(root, spec)
    done = store.open(force=force)
    try:
        todo = [payload(spec, c) for c in cases if c.case_id not in done]
        state = StudyProgress(total=len(cases), done_before=len(cases) - len(todo))
        if progress is not None:
            progress(state, None)
        n = workers if workers is not None else (os.cpu_count() or 1)
        rows: Iterable[dict[str, Any]] = (
            _dask(todo, spec.timeout_s, client)
            if client is not None
            else _local(todo, spec.timeout_s, max(1, n))
        )
        size = batch if batch is not None else max(1, min(64, len(cases) // 20))
        buf: list[dict[str, Any]] = []
        last = time.monotonic()
        try:
            for row in rows:
                buf.append(row)
                state.done += 1
                state.failed += row.get("status") in FAILED_STATUSES
                if len(buf) >= size or time.monotonic() - last >= flush_s:
                    store.write(buf)
                    buf, last = [], time.monotonic()
                if progress is not None:
                    progress(state, row)
        finally:
            store.write(buf)  # what finished is kept, however the study ends
        return state
    finally:
        store.close()


__all__ = ["StudyProgress", "check_cases", "connect", "run_study"]
