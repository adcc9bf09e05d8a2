"""File output helpers: atomic writes, CSV with named columns, JSON.

Every writer goes to a temporary file in the destination folder and renames it into
place, so that an interrupted run never leaves a half-written file.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import tempfile
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np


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
        raise OSError(exc.errno, exc.strerror, str(path)) from None
    os.close(fd)
    tmp_path = Path(tmp)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp_path, 0o666 & ~umask)  # mkstemp makes 0600; an output file follows the umask
    try:
        yield tmp_path
        try:
            os.replace(tmp_path, path)
        except OSError as exc:
            raise OSError(exc.errno, exc.strerror, str(path)) from None
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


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
    with open(path, encoding="utf-8") as fh:
        header = fh.readline().strip().split(",")
    try:
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except ValueError as exc:  # ragged or non-numeric rows (a truncated or foreign file)
        from oins.errors import DataFormatError

        raise DataFormatError(path, None, f"malformed CSV: {str(exc).split(';')[0]}") from None
    if data.size and data.shape[1] != len(header):
        from oins.errors import DataFormatError

        raise DataFormatError(path, 1, f"{len(header)} column names for {data.shape[1]} columns of data")
    return header, data
