"""A study's results: an Apache Parquet dataset in ``DIR`` (``pyarrow.parquet.read_table(DIR)``
reads it as one table), one row per case, written in batches, each batch one file renamed into
place (a kill loses at most the rows not yet flushed, which a restart runs again; it never leaves
half a file or a row twice).

``DIR/_study.json`` holds the spec (its canonical form and digest); a restart with another spec
is refused unless forced, which discards the old rows. ``DIR/_lock`` is held while a study runs
(one study per ``DIR``). Names starting with ``_`` or ``.`` are not part of the dataset.
"""

from __future__ import annotations

import fcntl
import json
import os
import uuid
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from cableref.app.study.spec import StudySpec, kind_of
from cableref.base.errors import ConfigError, InputError
from cableref.base.files import atomic_write_bytes, atomic_write_text

#: The columns every row has beside its axes, in order (``wall_s`` and ``worker`` say how long
#: and where a case ran: the only columns that differ between two runs of one case).
COMMON = [
    ("case_id", pa.string()),
    ("case", pa.int64()),
    ("replicate", pa.int64()),
    ("seed", pa.int64()),
]
OUTCOME = [
    ("sensor", pa.string()),
    ("cell", pa.string()),
    ("status", pa.string()),
    ("converged", pa.bool_()),
    ("iterations", pa.int64()),
    ("moves", pa.int64()),
    ("error_before_mm", pa.float64()),
    ("error_before_deg", pa.float64()),
    ("final_error_mm", pa.float64()),
    ("final_error_deg", pa.float64()),
    ("final_position_mm", pa.list_(pa.float64())),
    ("final_orientation_deg", pa.list_(pa.float64())),
    ("measured_error_mm", pa.float64()),
    ("measured_error_deg", pa.float64()),
    ("sim_time_s", pa.float64()),
    ("rog_estimate_error_deg", pa.float64()),
    ("message", pa.string()),
    ("error", pa.string()),
    ("version", pa.string()),
    ("wall_s", pa.float64()),
    ("worker", pa.string()),
]
#: Kept whatever a spec's ``outcomes`` say.
ALWAYS = ("sensor", "cell", "status", "error")
#: Not deterministic: how long and where.
RUN_COLUMNS = ("wall_s", "worker")
_KIND = {
    "bool": pa.bool_(),
    "int": pa.int64(),
    "float": pa.float64(),
    "str": pa.string(),
    "list": pa.list_(pa.float64()),
    "matrix": pa.list_(pa.list_(pa.float64())),
}


def schema(spec: StudySpec) -> pa.Schema:
    """The dataset's schema: identity, one column per axis and fixed value, the outcome."""
    fields = list(COMMON)
    for ax in spec.axes:
        fields.append((ax.name, _KIND[ax.kind]))
    for name, v in spec.fixed.items():
        fields.append((name, _KIND[kind_of(v)]))
    taken = {n for n, _ in fields}
    clash = [n for n, _ in OUTCOME if n in taken]
    if clash:
        raise ConfigError(f"axes.{clash[0]}: the name of an outcome column")
    keep = None if spec.outcomes is None else {*spec.outcomes, *ALWAYS}
    return pa.schema(fields + [f for f in OUTCOME if keep is None or f[0] in keep])


class StudyStore:
    """The dataset of one study in ``root``."""

    def __init__(self, root: Path, spec: StudySpec) -> None:
        self.root = Path(root)
        self.spec = spec
        self.schema = schema(spec)
        self._lock: int | None = None

    def open(self, *, force: bool = False) -> set[str]:
        """Lock ``root`` (created), check its spec against this one (refused when it differs,
        unless ``force``: the old rows are then removed) and return the case ids done."""
        self.root.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.root / "_lock", os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise InputError(f"{self.root}: another study is running in it") from None
        self._lock = fd
        meta = self.root / "_study.json"
        if meta.exists():
            old = json.loads(meta.read_text())
            if old.get("digest") != self.spec.digest:
                if not force:
                    self.close()
                    raise InputError(
                        f"{self.root}: holds a study of another spec (digest {old.get('digest')}, "
                        f"this one {self.spec.digest}); --force discards its rows"
                    )
                for f in self.parts():
                    f.unlink()
        elif self.parts() and not force:
            self.close()
            raise InputError(
                f"{self.root}: has Parquet files but no _study.json; --force discards them"
            )
        for f in self.root.glob(".part-*"):  # a batch a kill left half-written
            f.unlink()
        text = json.dumps(
            {"digest": self.spec.digest, "spec": json.loads(self.spec.canonical)}, indent=1
        )
        atomic_write_text(meta, text + "\n")
        return self.done()

    def parts(self) -> list[Path]:
        return sorted(self.root.glob("part-*.parquet"))

    def done(self) -> set[str]:
        if not self.parts():
            return set()
        t = pq.read_table(self.root, columns=["case_id"])
        return set(t.column("case_id").to_pylist())

    def write(self, rows: list[dict[str, Any]]) -> Path | None:
        """One batch of rows as one file, renamed into place."""
        if not rows:
            return None
        names = self.schema.names
        table = pa.Table.from_pylist(
            [{k: r.get(k) for k in names} for r in rows], schema=self.schema
        )
        sink = pa.BufferOutputStream()
        pq.write_table(table, sink)
        path = self.root / f"part-{uuid.uuid4().hex}.parquet"
        atomic_write_bytes(path, sink.getvalue().to_pybytes())
        return path

    def close(self) -> None:
        if self._lock is not None:
            os.close(self._lock)
            self._lock = None


def read_study(root: Path) -> pa.Table:
    """The rows of a study in ``root`` as one table (a ConfigError when it holds none)."""
    if not (Path(root) / "_study.json").exists():
        raise InputError(f"{root}: not a study (no _study.json)")
    if not list(Path(root).glob("part-*.parquet")):
        raise InputError(f"{root}: no rows yet")
    return pq.read_table(root)


__all__ = ["COMMON", "OUTCOME", "RUN_COLUMNS", "StudyStore", "read_study", "schema"]
