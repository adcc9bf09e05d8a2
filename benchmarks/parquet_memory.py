"""Memory of writing a big log table: peak resident memory over the table itself while
``oins.io.write_table`` writes it as Parquet (row group by row group).

    .venv/bin/python benchmarks/parquet_memory.py [--rows 4000000]

A random table shaped like the front end's features (13 columns, 4 of them integers; 4
million rows: the whole seed route has 6 million) is written once; the figure is
``ru_maxrss`` after the write minus before it (a fresh process: nothing else has grown it).
"""

from __future__ import annotations

import argparse
import resource
import tempfile
from pathlib import Path

import numpy as np

from oins import io
from oins.vision.frontend import FEATURE_COLUMNS
from oins.vision.stage import FEATURE_DECIMALS, FEATURE_FORMATS


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=4_000_000)
    a = ap.parse_args()
    rng = np.random.default_rng(0)
    d = rng.standard_normal((a.rows, len(FEATURE_COLUMNS)))
    for j in (1, 2, 6, 10):
        d[:, j] = rng.integers(0, 1000, a.rows)
    with tempfile.TemporaryDirectory() as tmp:
        before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        io.write_table(Path(tmp) / "features", FEATURE_COLUMNS, d, formats=("parquet",), fmt=FEATURE_FORMATS,
                       decimals=FEATURE_DECIMALS)
        after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(f"table {d.nbytes / 1e6:.0f} MB ({a.rows} x {len(FEATURE_COLUMNS)}); peak resident memory while writing "
          f"it: {(after - before) / 1e3:.0f} MB over the table (row groups of {getattr(io, 'PARQUET_ROWS_PER_GROUP', 'all')} rows)")


if __name__ == "__main__":
    main()
