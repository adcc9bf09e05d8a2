"""Argument types and the progress bar shared by every ``oins`` sub-command."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Callable


def number(kind: type = float, minimum: float | None = None, strict: bool = False) -> Callable[[str], float]:
    """An argparse ``type=`` that parses ``kind`` and checks ``value >= minimum`` (``>`` if ``strict``)."""
    word = "a number" if kind is float else "an integer"
    bound = "" if minimum is None else f" {'>' if strict else '>='} {minimum:g}"

    def parse(text: str):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {word}, got {text!r}") from None
        if not math.isfinite(v):  # inf overflows every later int(); nan passes no comparison
            raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
        if minimum is not None and not (v > minimum if strict else v >= minimum):
            raise argparse.ArgumentTypeError(f"expected {word}{bound}, got {text!r}")
        return v

    parse.__name__ = f"{kind.__name__}{bound.replace(' ', '')}"
    return parse


def out_path(text: str) -> Path:
    """An argparse ``type=`` for an output path: refuses an empty one (``Path("")`` is the
    current folder, so ``--out ""`` would write there)."""
    if not text.strip():
        raise argparse.ArgumentTypeError(f"expected a path, got {text!r}")
    return Path(text)


positive_float = number(float, 0.0, strict=True)
nonneg_float = number(float, 0.0)
nonneg_int = number(int, 0)


#: Fractions at which a stage's progress is logged when stderr is not a terminal.
LOG_PROGRESS_AT = (0.25, 0.5, 0.75, 1.0)


def log_progress(desc: str, min_s: float = 1.0) -> Callable[[float], None]:
    """A progress callback that logs a few lines (logger ``oins.progress``, INFO) at
    :data:`LOG_PROGRESS_AT`, for runs without a terminal (a batch job, a log file); nothing for
    a stage that ends within ``min_s`` seconds."""
    import logging
    import time

    log = logging.getLogger("oins.progress")
    t0 = time.perf_counter()
    state = {"next": 0}

    def update(frac: float) -> None:
        i = state["next"]
        while i < len(LOG_PROGRESS_AT) and frac >= LOG_PROGRESS_AT[i] - 1e-12:
            i += 1
        if i > state["next"]:
            state["next"] = i
            dt = time.perf_counter() - t0
            if dt >= min_s:
                log.info("%s: %3.0f %% (%.1f s)", desc, 100 * LOG_PROGRESS_AT[i - 1], dt)

    return update


def tqdm_progress(desc: str) -> Callable[[float], None]:
    """A progress callback (fraction 0..1): a tqdm bar on stderr when it is a terminal, else a
    few log lines (:func:`log_progress`)."""
    if not sys.stderr.isatty():
        return log_progress(desc)
    from tqdm import tqdm

    bar = tqdm(total=100, desc=desc, unit="%", leave=False, disable=None, file=sys.stderr,
               bar_format="{desc}: {percentage:3.0f}%|{bar}| {elapsed}<{remaining}")

    def update(frac: float) -> None:
        target = int(round(100 * min(max(frac, 0.0), 1.0)))
        if target > bar.n:
            bar.update(target - bar.n)
        if target >= 100:
            bar.close()

    return update


SET_HELP = ("override a scenario key before validation (repeatable): section.key=value, the value read "
            "as TOML (else a string), e.g. --set imu.grade=navigation --set camera.boresight_error_deg=[0.1,0,0]; "
            "a missing section is created")


def add_set_option(parser) -> None:
    """Add ``--set KEY=VALUE`` (repeatable) to a sub-command that loads a scenario; the texts land
    in ``args.set`` (a list, empty when none) for :func:`oins.scenarios.schema.load_scenario`."""
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help=SET_HELP)
