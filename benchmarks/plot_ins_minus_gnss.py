"""Plot INS-minus-GNSS pseudorange and rate differences of a run (the seed's figures 30-31).

Run after a flight with ``[imu]`` and ``[gnss]`` (the seed's 30 min of free inertial flight)::

    .venv/bin/oins fly seed-male --out out/sm30 --duration 1800
    .venv/bin/python benchmarks/plot_ins_minus_gnss.py out/sm30

Writes ``ins_minus_gnss.png`` into the run folder and prints the largest differences.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from oins import io  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir", type=Path)
    a = ap.parse_args()
    cols, d = io.read_csv(a.run_dir / "ins_minus_gnss.csv")
    t, sysid, prn, dpr, drate = (d[:, cols.index(c)] for c in ("t_s", "system", "prn", "dpr_m", "drate_mps"))
    fig, ax = plt.subplots(2, 1, figsize=(10, 7), sharex=True)
    for s, name in ((1, "G"), (2, "R")):
        for p in np.unique(prn[sysid == s]):
            k = (sysid == s) & (prn == p)
            ax[0].plot(t[k] / 60, dpr[k], lw=0.8, label=f"{name}{int(p):02d}")
            ax[1].plot(t[k] / 60, drate[k], lw=0.8)
    ax[0].set_ylabel("INS - GNSS pseudorange, m")
    ax[1].set_ylabel("INS - GNSS pseudorange rate, m/s")
    ax[1].set_xlabel("time, min")
    ax[0].legend(ncol=10, fontsize=6)
    for x in ax:
        x.grid(alpha=0.3)
    fig.tight_layout()
    out = a.run_dir / "ins_minus_gnss.png"
    fig.savefig(out, dpi=110)
    print(f"wrote {out}: max |dpr| {np.abs(dpr).max():.1f} m, max |drate| {np.abs(drate).max():.3f} m/s, "
          f"{len(np.unique(sysid * 100 + prn))} satellites")


if __name__ == "__main__":
    main()
