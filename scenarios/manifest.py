"""The run manifest of ``oins fly``: what a run wrote, recorded as it writes it.

``OUT/manifest.json`` is rewritten (atomically) after every file the run puts in place::

    {"format": "oins-run-manifest-1", "scenario": "demo", "seed": 7,
     "status": "running" | "complete" | "interrupted" | "failed", "error": null | "...",
     "files": {"truth.csv": {"bytes": 123, "mtime_ns": ...}, ...}}

A later run into the same folder removes exactly the files of that list that are still as
the run left them (same size and modification time) -- a file of the user's, or one the
user changed since, is never deleted -- then empty folders the run made. An interrupted
run (Ctrl-C, SIGTERM) keeps its files and says ``"interrupted"``; a run refused on its
input or output (an :class:`oins.errors.OinsError` or an ``OSError``) removes what it wrote.
"""

from __future__ import annotations

import contextlib

import json
import logging
from pathlib import Path

log = logging.getLogger(__name__)

MANIFEST = "manifest.json"
FORMAT = "oins-run-manifest-1"


class RunManifest:
    """Files written by one run into ``out_dir`` (paths relative to it)."""

    def __init__(self, out_dir: Path, scenario: str, seed: int):
        self.out_dir = Path(out_dir)
        self.path = self.out_dir / MANIFEST
        self.info = {"format": FORMAT, "scenario": scenario, "seed": seed, "status": "running", "error": None}
        self.files: dict[str, dict] = {}

    def add(self, path: Path) -> None:
        """Record ``path`` (called by :func:`oins.io.recording` after each file is in place)."""
        path = Path(path)
        if path.resolve() == self.path.resolve():
            return
        try:
            rel = path.resolve().relative_to(self.out_dir.resolve()).as_posix()
        except ValueError:  # written outside the run folder: not ours to list
            return
        st = path.stat()
        self.files[rel] = {"bytes": st.st_size, "mtime_ns": st.st_mtime_ns}
        self.write()

    def names(self) -> list[str]:
        return sorted(self.files)

    def write(self) -> None:
        from oins import io

        text = json.dumps({**self.info, "files": self.files}, indent=1) + "\n"
        with io.recording(lambda _p: None):
            io.write_text_atomic(self.path, text)

    def finish(self, status: str, error: str | None = None) -> None:
        """Mark the run ``complete``, ``interrupted`` or ``failed`` (best effort: never raises)."""
        self.info.update(status=status, error=error)
        try:
            self.write()
        except OSError as exc:  # e.g. the disk that filled up
            log.warning("cannot update %s: %s", self.path, exc)

    def discard(self) -> None:
        """Remove every file of this run (still as it left it) and the manifest."""
        remove_listed(self.out_dir, self.files)
        self.path.unlink(missing_ok=True)


def remove_listed(out_dir: Path, files: dict) -> None:
    """Delete the files of ``files`` (name -> recorded size and mtime) still unchanged, then
    the folders left empty below ``out_dir``."""
    root = Path(out_dir).resolve()
    for rel, rec in files.items():
        p = (root / str(rel)).resolve()
        if root not in p.parents or not p.is_file():
            continue
        st = p.stat()
        if isinstance(rec, dict) and (st.st_size != rec.get("bytes") or st.st_mtime_ns != rec.get("mtime_ns")):
            log.warning("%s changed since the run that wrote it; kept", p)
            continue
        p.unlink()
        for d in p.parents:
            if d == root or any(d.iterdir()):
                break
            d.rmdir()


def remove_previous_outputs(out_dir: Path) -> None:
    """Delete what the previous run into ``out_dir`` wrote, as listed in its manifest."""
    path = Path(out_dir) / MANIFEST
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return
    except (OSError, ValueError) as exc:
        log.warning("%s unreadable (%s): the previous run's files are kept", path, exc)
        return
    files = data.get("files") if isinstance(data, dict) and data.get("format") == FORMAT else None
    if not isinstance(files, dict):
        log.warning("%s is not an oins run manifest: the previous run's files are kept", path)
        return
    remove_listed(Path(out_dir), files)
    path.unlink(missing_ok=True)


__all__ = ["RunManifest", "remove_previous_outputs", "discard_run", "MANIFEST"]


def discard_run(manifest: RunManifest, created) -> None:
    """A run refused on its input or output: remove what it wrote (``manifest.discard``) and the
    folders it created (``created``, innermost first), leaving nothing behind."""
    manifest.discard()
    for d in created:
        try:
            d.rmdir()
        except OSError:
            break


@contextlib.contextmanager
def guarded_run(manifest: RunManifest, created):
    """Around the work of a run: refused on its input or output (:class:`OinsError`, ``OSError``,
    e.g. a disk that filled up) it leaves nothing behind (:func:`discard_run`); Ctrl-C or SIGTERM
    keep what is done and mark it ``interrupted``; any other error marks it ``failed``; else
    ``complete``."""
    from oins.errors import OinsError

    try:
        yield
    except (OinsError, OSError):
        discard_run(manifest, created)
        raise
    except KeyboardInterrupt:
        manifest.finish("interrupted")
        raise
    except BaseException as exc:
        manifest.finish("failed", f"{type(exc).__name__}: {exc}")
        raise
    manifest.finish("complete")
