"""File output helpers: atomic writes, CSV with named columns, JSON, output-path checks.

Every writer goes to a temporary file in the destination folder and renames it into
place, so that an interrupted run never leaves a half-written file. A failed write names
the user's path (not the temporary one). Inside :func:`recording`, every file written is
reported to a callback as soon as it is in place (the run manifest of ``oins fly``).
:func:`check_output` refuses an output path before any work is done.
"""

from __future__ import annotations

import contextlib
import contextvars
import errno
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Callable, Iterator, Sequence

import numpy as np

#: Called with the path of every file put in place by :func:`atomic_path` (see :func:`recording`).
_RECORDER: contextvars.ContextVar[Callable[[Path], None] | None] = contextvars.ContextVar("oins_io_recorder",
                                                                                         default=None)


@contextlib.contextmanager
def recording(callback: Callable[[Path], None]) -> Iterator[None]:
    """Within the block, ``callback(path)`` is called after each file written by this module."""
    token = _RECORDER.set(callback)
    try:
        yield
    finally:
        _RECORDER.reset(token)


def _named(exc: OSError, path: Path) -> OSError:
    """The same error, naming ``path`` (the user's file) instead of a temporary one."""
    return OSError(exc.errno, exc.strerror or str(exc), str(path))


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; on success rename it to ``path``."""
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(errno.EISDIR, "is a folder, expected a file path", str(path))
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:  # name the user's path, not the temporary one
        raise _named(exc, path) from None
    os.close(fd)
    tmp_path = Path(tmp)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp_path, 0o666 & ~umask)  # mkstemp makes 0600; an output file follows the umask
    try:
        try:
            yield tmp_path
        except OSError as exc:  # e.g. "No space left on device" while writing: say which file
            raise _named(exc, path) from None
        try:
            os.replace(tmp_path, path)
        except OSError as exc:
            raise _named(exc, path) from None
    finally:
        if tmp_path.exists():
            tmp_path.unlink()
    callback = _RECORDER.get()
    if callback is not None:
        callback(path)


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def write_json(path: str | os.PathLike, obj) -> None:
    """Write ``obj`` as indented JSON atomically (keys kept in insertion order)."""
    write_text_atomic(path, json.dumps(obj, indent=2, default=_json_default) + "\n")


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def write_csv(path: str | os.PathLike, columns: Sequence[str], data: np.ndarray, fmt: str | Sequence[str] = "%.17g") -> None:
    """Write a 2-D array with a header row atomically. ``data`` has shape (rows, len(columns))."""
    data = np.asarray(data)
    if data.ndim != 2 or data.shape[1] != len(columns):
        raise ValueError(f"write_csv({path}): data shape {data.shape} does not match {len(columns)} columns")
    with atomic_path(path) as tmp:
        np.savetxt(tmp, data, delimiter=",", header=",".join(columns), comments="", fmt=fmt)


def read_csv(path: str | os.PathLike) -> tuple[list[str], np.ndarray]:
    """Read a numeric CSV written by :func:`write_csv`: (column names, array (rows, cols))."""
    import warnings

    from oins.errors import DataFormatError

    try:
        with open(path, encoding="utf-8") as fh:
            header = fh.readline().strip().split(",")
    except UnicodeDecodeError as exc:
        raise DataFormatError(path, 1, f"not UTF-8 text (byte {exc.start}): not a CSV of oins") from None
    try:
        with warnings.catch_warnings():  # "input contained no data": an empty table is returned, and judged by the caller
            warnings.simplefilter("ignore", UserWarning)
            data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except (ValueError, UnicodeDecodeError) as exc:  # ragged or non-numeric rows (a truncated or foreign file)
        raise DataFormatError(path, None, f"malformed CSV: {str(exc).split(';')[0]}") from None
    if not data.size:  # a header and no rows (a run without rejections)
        return header, np.zeros((0, len(header)))
    if data.shape[1] != len(header):
        raise DataFormatError(path, 1, f"{len(header)} column names for {data.shape[1]} columns of data")
    return header, data


def _existing_ancestor(path: Path) -> Path:
    p = path.absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def check_output(path: str | os.PathLike, what: str = "--out", kind: str = "file", need_bytes: float = 0.0) -> None:
    """Refuse an output path before any work: raises :class:`oins.errors.InputError`.

    Parameters
    ----------
    path : the file or folder the command will write
    what : the option or key that gave it (named in the message)
    kind : ``"file"`` or ``"folder"``
    need_bytes : the output's estimated size; refused when the file system has less free

    Checks: a folder that is an existing file (or a file that is an existing folder) is
    refused; the nearest existing folder above must accept a new file (tried with a
    temporary file, removed at once: permissions, read-only or pseudo file systems such
    as ``/proc``); and ``need_bytes`` must be free there.
    """
    from oins.errors import InputError

    p = Path(path)
    if not str(path).strip():
        raise InputError(f"{what}: expected a path, got {str(path)!r}")
    if kind == "folder" and p.exists() and not p.is_dir():
        raise InputError(f"{what} {p}: is a file, expected a folder")
    if kind == "file" and p.is_dir():
        raise InputError(f"{what} {p}: is a folder, expected a file path")
    base = _existing_ancestor(p if kind == "folder" else p.parent)
    if not base.is_dir():
        raise InputError(f"{what} {p}: {base} is a file, so no folder can be made there")
    try:
        fd, probe = tempfile.mkstemp(prefix=".oins-probe-", dir=base)
    except OSError as exc:
        raise InputError(f"{what} {p}: cannot write into {base}: {exc.strerror or exc}") from None
    os.close(fd)
    os.unlink(probe)
    if need_bytes > 0:
        free = shutil.disk_usage(base).free
        if free < need_bytes:
            raise InputError(f"{what} {p}: {free / 1e6:.1f} MB free on the file system of {base}, "
                             f"the outputs need about {need_bytes / 1e6:.1f} MB")


# --- log tables (Parquet) -------------------------------------------------------------

#: File formats of the big logs written by :func:`write_table` (the sensor logs the stages
#: record: IMU increments, GNSS epochs, baro, radar altimeter, front-end measurements). Parquet
#: keeps every value exactly (float64 / int64), which a replay of the estimator needs; ``oins
#: export RUN_DIR --csv`` writes CSV copies that read back to the same bits.
LOG_FORMATS: tuple[str, ...] = ("parquet",)
_SUFFIX = {"parquet": ".parquet", "csv": ".csv"}
#: Parquet column compression (zstd on byte-stream-split floats: 2-4x smaller than CSV, exact).
PARQUET_COMPRESSION = "zstd"


def write_table(path_stem: str | os.PathLike, columns: Sequence[str], data: np.ndarray,
                formats: Sequence[str] | None = None, fmt: str | Sequence[str] = "%.17g",
                decimals: dict[str, int] | None = None) -> list[Path]:
    """Write a log table (rows, len(columns)) in each of ``formats`` (default :data:`LOG_FORMATS`).

    Parameters
    ----------
    path_stem : path without suffix, e.g. ``run/imu``; ``.parquet`` / ``.csv`` is appended
    columns : column names
    data : (rows, len(columns)) numbers
    formats : ``"parquet"`` and/or ``"csv"``
    fmt : CSV number format(s) (as :func:`write_csv`). In Parquet a column whose format is
        ``"%d"`` is stored as int64 when all its values are integers; every other column is
        float64 with the exact values of ``data`` (no rounding to ``fmt``).
    decimals : columns stored rounded to that many decimals (``np.round``) in Parquet, for
        evaluation-only columns whose last bits carry no information (2-3x smaller there);
        never for what the estimator reads.

    Returns the paths written. Each file is written atomically. A table too big to hold goes
    through :class:`TableWriter` a chunk at a time (the same files).
    """
    data = np.asarray(data)
    if data.ndim != 2 or data.shape[1] != len(columns):
        raise ValueError(f"write_table({path_stem}): data shape {data.shape} does not match {len(columns)} columns")
    fmts = _formats(path_stem, columns, fmt)
    ints = [name for j, (name, f) in enumerate(zip(columns, fmts)) if f.strip() == "%d" and _integral(data[:, j])]
    with TableWriter(path_stem, columns, formats=formats, fmt=fmt, decimals=decimals, int_columns=ints) as w:
        w.append(data)
    return w.paths


def _formats(where, columns: Sequence[str], fmt) -> list[str]:
    fmts = [fmt] * len(columns) if isinstance(fmt, str) else list(fmt)
    if len(fmts) != len(columns):
        raise ValueError(f"write_table({where}): {len(fmts)} formats for {len(columns)} columns")
    return fmts


def _integral(col) -> bool:
    """True when every value of ``col`` is an integer that float64 holds exactly."""
    col = np.asarray(col, dtype=float)
    return bool(np.all(np.isfinite(col)) and np.all(col == np.rint(col)) and np.all(np.abs(col) < 2.0**53))


#: Rows per Parquet row group: a table is converted and written a group at a time, and read
#: back a group at a time (:func:`iter_table`), so the whole seed route's features (5 million
#: rows x 13 columns, 0.5 GB as float64) cost about 27 MB of pending rows while they are
#: written and a few times that while a group is converted or read (1 << 20 rows held 4x as
#: much: 0.3 GB of the whole route's 1.77 GB peak, measured with the run's RSS sampled).
PARQUET_ROWS_PER_GROUP = 1 << 18


class TableWriter:
    """A log table written as it grows: ``append(rows)`` any number of times, then ``close()``
    (or use it as a context manager; an exception aborts and leaves nothing).

    The files are the same as :func:`write_table` of the whole table would write (Parquet
    row groups of exactly :data:`PARQUET_ROWS_PER_GROUP` rows, the same CSV lines), so a run
    that streams its big logs holds at most one row group of them in memory. Each file is
    written to a temporary name and renamed into place on ``close()``.

    Parameters
    ----------
    path_stem, formats, fmt, decimals : as :func:`write_table`
    int_columns : columns stored as int64 in Parquet (every appended value must be an
        integer there: ``ValueError`` otherwise); the others are float64
    """

    def __init__(self, path_stem: str | os.PathLike, columns: Sequence[str], formats: Sequence[str] | None = None,
                 fmt: str | Sequence[str] = "%.17g", decimals: dict[str, int] | None = None,
                 int_columns: Sequence[str] = ()):
        self.columns = list(columns)
        self.formats = LOG_FORMATS if formats is None else tuple(formats)
        self.fmt = fmt
        self.decimals = dict(decimals or {})
        self.int_columns = set(int_columns)
        unknown = (set(self.decimals) | self.int_columns) - set(self.columns)
        if unknown:
            raise ValueError(f"TableWriter({path_stem}): decimals or int_columns for unknown columns {sorted(unknown)}")
        bad = [f for f in self.formats if f not in _SUFFIX]
        if bad or not self.formats:
            raise ValueError(f"TableWriter({path_stem}): formats must be among {sorted(_SUFFIX)}, got {self.formats!r}")
        _formats(path_stem, self.columns, fmt)
        stem = Path(path_stem)
        self.paths = [stem.with_name(stem.name + _SUFFIX[f]) for f in self.formats]
        self._stack = contextlib.ExitStack()
        # Parquet rows not yet in a row group, column by column (each column contiguous: pyarrow
        # takes it without a copy), grown up to one row group
        self._buf = np.zeros((len(self.columns), 0))
        self._n_pending = 0
        self._parquet = None  # (pyarrow.parquet.ParquetWriter) opened with the first row group
        self._parquet_tmp = None
        self._csv = None
        self._opened = False
        self.rows = 0

    def _open(self) -> None:
        """The temporary files, made at the first rows (inside the caller's :func:`recording`)."""
        self._opened = True
        for f, path in zip(self.formats, self.paths):
            tmp = self._stack.enter_context(atomic_path(path))
            if f == "csv":
                self._csv = self._stack.enter_context(open(tmp, "w", encoding="utf-8"))
                self._csv.write(",".join(self.columns) + "\n")
            else:
                self._parquet_tmp = tmp

    def append(self, rows: np.ndarray) -> None:
        """Add rows (n, len(columns)) at the end of the table."""
        if self._stack is None:
            raise ValueError(f"TableWriter({self.paths[0]}): append after close")
        if not self._opened:
            self._open()
        rows = np.asarray(rows, dtype=float)
        if rows.ndim != 2 or rows.shape[1] != len(self.columns):
            raise ValueError(f"TableWriter({self.paths[0]}): rows of shape {rows.shape}, expected "
                             f"(n, {len(self.columns)})")
        for name in self.int_columns:
            if not _integral(rows[:, self.columns.index(name)]):
                raise ValueError(f"TableWriter({self.paths[0]}): column {name} is int64 and got a non-integer value")
        self.rows += len(rows)
        if self._csv is not None and len(rows):
            np.savetxt(self._csv, rows, delimiter=",", fmt=self.fmt)
        if self._parquet_tmp is not None:
            i = 0
            while i < len(rows):
                k = self._n_pending
                m = min(len(rows) - i, PARQUET_ROWS_PER_GROUP - k)
                if k + m > self._buf.shape[1]:  # grow (doubling) up to one row group
                    cap = min(max(2 * self._buf.shape[1], k + m, 4096), PARQUET_ROWS_PER_GROUP)
                    buf = np.empty((len(self.columns), cap))
                    buf[:, :k] = self._buf[:, :k]
                    self._buf = buf
                self._buf[:, k:k + m] = rows[i:i + m].T
                self._n_pending += m
                i += m
                if self._n_pending == PARQUET_ROWS_PER_GROUP:
                    self._write_group()

    def _write_group(self) -> None:
        """Write the pending rows as one row group."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        n = self._n_pending
        arrays = []
        for j, name in enumerate(self.columns):
            col = self._buf[j, :n]
            arrays.append(pa.array(col.astype(np.int64) if name in self.int_columns
                                   else np.round(col, self.decimals[name]) if name in self.decimals else col))
        table = pa.Table.from_arrays(arrays, names=self.columns)
        if self._parquet is None:
            # byte-stream split for the full-precision floats (rounded decimals compress best without)
            floats = [c for c in self.columns if c not in self.int_columns and c not in self.decimals]
            self._parquet = pq.ParquetWriter(self._parquet_tmp, table.schema, compression=PARQUET_COMPRESSION,
                                             use_byte_stream_split=floats or False, use_dictionary=False,
                                             write_statistics=False)
        self._parquet.write_table(table, row_group_size=PARQUET_ROWS_PER_GROUP)
        del table, arrays  # they may share the buffer's memory, which the next rows overwrite
        self._n_pending = 0

    def close(self) -> list[Path]:
        """Write what is left and put the files in place; returns their paths."""
        if self._stack is None:
            return self.paths
        try:
            if not self._opened:
                self._open()
            if self._parquet_tmp is not None and (self._n_pending or self._parquet is None):
                self._write_group()
            if self._parquet is not None:
                self._parquet.close()
            if self._csv is not None:
                self._csv.close()
        except BaseException:
            self.abort()
            raise
        stack, self._stack = self._stack, None
        stack.close()
        return self.paths

    def abort(self) -> None:
        """Drop the table: nothing is put in place."""
        if self._stack is None:
            return
        if self._parquet is not None:
            with contextlib.suppress(Exception):
                self._parquet.close()
        stack, self._stack = self._stack, None
        with contextlib.suppress(_Aborted):
            stack.__exit__(_Aborted, _Aborted(), None)

    def __enter__(self) -> "TableWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


class _Aborted(Exception):
    """Raised into the temporary files' contexts by :meth:`TableWriter.abort` (their files are removed)."""


def table_path(path_stem: str | os.PathLike) -> Path | None:
    """The log table written for ``path_stem`` (``.parquet`` first, else ``.csv``), or None."""
    stem = Path(path_stem)
    if stem.suffix in (".parquet", ".csv"):
        return stem if stem.is_file() else None
    for suffix in (".parquet", ".csv"):
        p = stem.with_name(stem.name + suffix)
        if p.is_file():
            return p
    return None


def read_table(path: str | os.PathLike, columns=None) -> tuple[list[str], np.ndarray]:
    """Read a log table: (column names, float64 array (rows, cols)).

    ``path`` is a ``.parquet`` or ``.csv`` file, or a stem (``run/imu``) resolved by
    :func:`table_path`. Integer columns come back as floats (exact below 2**53).
    ``columns``: read only these (those of them the table has, in the table's order; from
    Parquet only they are read, which is what keeps the whole seed route's 5.6 M feature rows
    affordable).
    """
    p = table_path(path)
    if p is None:
        raise FileNotFoundError(errno.ENOENT, "no such log table (.parquet or .csv)", str(path))
    wanted = None if columns is None else set(columns)
    if p.suffix == ".csv":
        cols, data = read_csv(p)
        if wanted is None:
            return cols, data
        keep = [j for j, c in enumerate(cols) if c in wanted]
        return [cols[j] for j in keep], data[:, keep]
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        # ParquetFile.read, not pq.read_table: the latter goes through pyarrow.dataset, which
        # imports pandas (4 s on the shared machine, for a 1 MB log read in 20 ms)
        with pq.ParquetFile(p) as pf:
            names = pf.schema_arrow.names
            table = pf.read(columns=None if wanted is None else [c for c in names if c in wanted])
    except (pa.ArrowInvalid, OSError) as exc:
        from oins.errors import DataFormatError

        raise DataFormatError(p, None, f"not a readable Parquet file: {exc}") from None
    cols = list(table.column_names)
    if not cols:
        return cols, np.zeros((0, 0))
    # column by column into one array (no list of whole-column copies beside it)
    data = np.empty((table.num_rows, len(cols)))
    for j, c in enumerate(cols):
        data[:, j] = table.column(c).to_numpy()
    return cols, data


def table_columns(path: str | os.PathLike) -> list[str]:
    """The column names of a log table (its Parquet schema or CSV header), read without its rows."""
    p = table_path(path)
    if p is None:
        raise FileNotFoundError(errno.ENOENT, "no such log table (.parquet or .csv)", str(path))
    if p.suffix == ".csv":
        with open(p, encoding="utf-8", errors="replace") as fh:
            return fh.readline().strip().split(",")
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        return list(pq.read_schema(p).names)
    except (pa.ArrowInvalid, OSError) as exc:
        from oins.errors import DataFormatError

        raise DataFormatError(p, None, f"not a readable Parquet file: {exc}") from None


def iter_table(path: str | os.PathLike, columns: Sequence[str] | None = None) -> Iterator[tuple[list[str], np.ndarray]]:
    """A log table in blocks: ``(column names, float64 array)`` per Parquet row group (so a
    big log is read in bounded memory), the whole table at once for CSV. ``columns`` picks
    some of them (all by default; a missing one raises :class:`oins.errors.DataFormatError`)."""
    p = table_path(path)
    if p is None:
        raise FileNotFoundError(errno.ENOENT, "no such log table (.parquet or .csv)", str(path))
    from oins.errors import DataFormatError

    if p.suffix == ".csv":
        cols, data = read_csv(p)
        pick = list(cols) if columns is None else list(columns)
        absent = [c for c in pick if c not in cols]
        if absent:
            raise DataFormatError(p, 1, f"missing columns {absent}")
        yield pick, data[:, [cols.index(c) for c in pick]]
        return
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        pf = pq.ParquetFile(p)
    except (pa.ArrowInvalid, OSError) as exc:
        raise DataFormatError(p, None, f"not a readable Parquet file: {exc}") from None
    with pf:
        names = pf.schema_arrow.names
        pick = list(names) if columns is None else list(columns)
        absent = [c for c in pick if c not in names]
        if absent:
            raise DataFormatError(p, None, f"missing columns {absent}")
        for g in range(pf.num_row_groups):
            t = pf.read_row_group(g, columns=pick)
            yield pick, (np.column_stack([np.asarray(t.column(c).to_numpy(), dtype=float) for c in pick])
                         if t.num_rows else np.zeros((0, len(pick))))


def export_csv(parquet_path: str | os.PathLike, csv_path: str | os.PathLike) -> Path:
    """Write a Parquet log table as CSV (header row, ``,`` separated) atomically.

    Floats are written in the shortest form that reads back to the same float64 (NaN as
    ``nan``), integers as integers, so :func:`read_csv` of the result equals
    :func:`read_table` of the Parquet file bit for bit.
    """
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    table = pq.read_table(parquet_path)
    csv_path = Path(csv_path)
    with atomic_path(csv_path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write((",".join(table.column_names) + "\n").encode())
            if table.num_rows:
                pacsv.write_csv(table, fh, write_options=pacsv.WriteOptions(include_header=False,
                                                                           quoting_style="none"))
    return csv_path
