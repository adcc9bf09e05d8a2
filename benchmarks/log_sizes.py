"""Size of a run's sensor logs as CSV (before) and Parquet (after), and the run folder's total.

    PYOPENGL_PLATFORM=osmesa .venv/bin/python benchmarks/log_sizes.py [SCENARIO] [--duration S] [--out DIR]

Flies the scenario once writing every log table in both formats (``oins.io.LOG_FORMATS``),
prints bytes per log and the ratio, then the folder total as ``oins fly`` leaves it
(Parquet only), and checks that each CSV and Parquet pair holds the same values (the CSV
to its printed digits).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

from oins import io
from oins.scenarios.runner import fly
from oins.scenarios.schema import load_scenario


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("scenario", nargs="?", default="demo")
    p.add_argument("--duration", type=float, default=None)
    p.add_argument("--out", type=Path, default=None)
    a = p.parse_args(argv)
    out = a.out or Path(tempfile.mkdtemp(prefix="oins-logsizes-"))
    old = io.LOG_FORMATS
    io.LOG_FORMATS = ("parquet", "csv")
    try:
        fly(load_scenario(a.scenario), out, duration_s=a.duration)
    finally:
        io.LOG_FORMATS = old
    print(f"{a.scenario}, {a.duration or 'whole route'} s, in {out}")
    print(f"{'log':10s} {'csv bytes':>12s} {'parquet bytes':>14s} {'ratio':>6s} {'rows':>8s}")
    tot_c = tot_p = 0
    for pq in sorted(out.glob("*.parquet")):
        csv = pq.with_suffix(".csv")
        cols, d = io.read_table(pq)
        _, c = io.read_csv(csv)
        ok = np.allclose(np.nan_to_num(c), np.nan_to_num(d), rtol=1e-9, atol=5e-3)  # CSV: 2 to 12 digits
        sc, sp = csv.stat().st_size, pq.stat().st_size
        tot_c, tot_p = tot_c + sc, tot_p + sp
        print(f"{pq.stem:10s} {sc:12d} {sp:14d} {sc / sp:6.2f} {len(d):8d}" + ("" if ok else "  VALUES DIFFER"))
    print(f"{'logs':10s} {tot_c:12d} {tot_p:14d} {tot_c / max(tot_p, 1):6.2f}")
    rest = sum(f.stat().st_size for f in out.rglob("*") if f.is_file() and f.suffix not in (".csv", ".parquet")
               or (f.suffix == ".csv" and not f.with_suffix(".parquet").exists()))
    print(f"run folder as written by oins fly: {rest + tot_p} bytes (with CSV logs instead: {rest + tot_c})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
