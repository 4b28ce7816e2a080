"""A sweep's results (issue 30): one row per run, append-only (`ResultStore`: a part file per batch
under DIR/results.parts/, compacted into DIR/results.parquet at the end), read back as one table
(`read_results`), so an interrupted sweep resumes with only the missing runs.
"""
from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from hhbus_common.files import atomic_write

RESULTS_FILE = "results.parquet"
PARTS_DIR = "results.parts"  # the append-only journal beside results.parquet: one part file per batch of rows


class ResultStore:
    """The rows of a sweep, one per run_id, append-only (issue 30): each `flush` writes the rows
    added since the last one as one new part file, DIR/results.parts/part-<time_ns>-<pid>-<n>.parquet,
    atomically (temp file, fsync, rename); nothing already written is rewritten, so storing N rows
    costs O(N), not the O(N^2) of rewriting one file. `compact` (at the end of `execute`, also on
    Ctrl-C) writes DIR/results.parquet, every row of the dataset, atomically, and then deletes the
    parts it holds. The rows are read back as one table (`read_results`: pyarrow.dataset over
    results.parquet and the parts, schemas unified), the first row of each run_id kept: a crash
    between the compact file's rename and the parts' deletion leaves each of those rows twice on
    disk, once on read."""
    def __init__(self, directory):
        self.directory = Path(directory)
        self.path = self.directory / RESULTS_FILE
        self.parts = self.directory / PARTS_DIR
        self.rows: dict[str, dict] = {}
        self.pending: list[dict] = []
        self.write_s = 0.0          # s spent writing part files (the store's write cost)
        self.rows_written = 0
        self.parts_written = 0
        if result_files(self.directory):
            self.rows = {r["run_id"]: r for r in read_results(self.directory).to_pylist()}

    def add(self, row: dict) -> None:
        """A run's row; a run_id already stored is not stored again (one row per run)."""
        if row["run_id"] in self.rows:
            return
        self.rows[row["run_id"]] = row
        self.pending.append(row)

    def flush(self) -> Path | None:
        """The pending rows as one new part file (None when there are none)."""
        if not self.pending:
            return None
        started = time.perf_counter()
        self.parts.mkdir(parents=True, exist_ok=True)
        path = self.parts / f"part-{time.time_ns():020d}-{os.getpid()}-{self.parts_written:06d}.parquet"
        _write_parquet_atomic(path, self.pending)
        self.rows_written += len(self.pending)
        self.parts_written += 1
        self.pending = []
        self.write_s += time.perf_counter() - started
        return path

    def compact(self) -> Path:
        """DIR/results.parquet with every stored row (one per run_id), then the parts it holds deleted."""
        self.flush()
        self.directory.mkdir(parents=True, exist_ok=True)
        merged = result_files(self.directory)[1:] if self.path.is_file() else result_files(self.directory)
        _write_parquet_atomic(self.path, list(self.rows.values()))
        for part in merged:
            if part.parent == self.parts:
                part.unlink(missing_ok=True)
        return self.path


def _write_parquet_atomic(path: Path, rows: list[dict]) -> Path:
    import pyarrow as pa  # deferred: pyarrow, a heavy import only the store needs
    import pyarrow.parquet as pq

    columns = sorted({k for r in rows for k in r})
    sink = pa.BufferOutputStream()
    pq.write_table(pa.Table.from_pylist([{c: r.get(c) for c in columns} for r in rows]), sink)
    return atomic_write(path, sink.getvalue().to_pybytes())


def result_files(directory) -> list[Path]:
    """The files of a sweep's results, in the order they were written: results.parquet, then the parts."""
    directory = Path(directory)
    files = [directory / RESULTS_FILE] if (directory / RESULTS_FILE).is_file() else []
    parts = directory / PARTS_DIR
    if parts.is_dir():
        files += sorted(p for p in parts.glob("part-*.parquet") if p.is_file())
    return files


def pq_rows_on_disk(directory) -> int:
    """The rows of every results file before deduplication (what the store holds on disk)."""
    import pyarrow.parquet as pq
    return sum(pq.ParquetFile(f).metadata.num_rows for f in result_files(directory))


def read_results(directory, _attempts: int = 5):
    """Every row of a sweep directory as one pyarrow Table (pyarrow.dataset over results.parquet and
    the part files, their schemas unified: a column all null in one part takes the type the others
    give it), one row per run_id (the first written kept). Safe beside a running sweep: a part
    deleted by its compaction while read is read again from the compact file."""
    import pyarrow as pa
    import pyarrow.compute as pc
    import pyarrow.dataset as ds

    for attempt in range(_attempts):
        files = result_files(directory)
        if not files:
            return pa.table({"run_id": pa.array([], pa.string())})
        try:
            datasets = [ds.dataset(str(f), format="parquet") for f in files]
            schema = pa.unify_schemas([d.schema for d in datasets], promote_options="permissive")
            table = ds.dataset([str(f) for f in files], schema=schema, format="parquet").to_table()
            break
        except (FileNotFoundError, OSError):
            if attempt == _attempts - 1:
                raise
            time.sleep(0.05)
    if table.num_rows == 0:
        return table
    index = pa.array(np.arange(table.num_rows))
    first = table.append_column("_row", index).group_by("run_id").aggregate([("_row", "min")])
    keep = pc.sort_indices(first["_row_min"])
    return table.take(pc.take(first["_row_min"], keep))
