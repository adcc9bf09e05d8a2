"""Error-budget ablation: a copy of a finished run with chosen pseudorange error sources taken out.

Which simulated error makes a filter overconfident? Take it out of the pseudoranges and
replay. The run's ``gnss.parquet`` logs each error component the simulation put into every
pseudorange (``truth_*`` columns, for scoring only); this writes a copy of the run folder
whose ``pr_m`` lacks the chosen ones (and whose ``truth_*`` columns say so), to be replayed
with ``oins replay COPY [--set ...]``. The estimator still assumes every error is there
(its own ``[filter]`` keys), so a source it models well leaves the NEES lower after the
ablation, and a source it mishandles leaves the NEES near 3 only when removed.

Components: ``iono`` (the ionosphere left after the receiver's model: ``truth_iono_m -
iono_corr_m``), ``tropo`` (likewise), ``multipath``, ``noise`` (code noise), ``sis`` (signal in
space), ``fault`` (injected faults).

Run::

    .venv/bin/python benchmarks/error_ablation.py RUN --remove iono[,tropo,...] --out COPY
    oins replay COPY --set filter.camera=false --out COPY/replay

Prints the rms of what was removed, per component, over the tracked pseudoranges.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

#: component -> (truth column, the receiver's model correction subtracted from it, or None)
COMPONENTS = {"iono": ("truth_iono_m", "iono_corr_m"), "tropo": ("truth_tropo_m", "tropo_corr_m"),
              "multipath": ("truth_multipath_m", None), "noise": ("truth_noise_m", None),
              "sis": ("truth_sis_m", None), "fault": ("truth_fault_m", None)}


def ablate(table: pa.Table, remove: list[str]) -> tuple[pa.Table, dict[str, float]]:
    """``table`` (a run's gnss.parquet) with the components ``remove`` taken out of ``pr_m``;
    their ``truth_*`` columns set to what remains (the model correction for iono / tropo, 0
    otherwise). Returns (new table, rms m of each removed component over finite rows); ValueError
    when the log lacks a component's column."""
    col = {c: table.column(c).to_numpy(zero_copy_only=False).astype(float) for c in table.column_names}
    pr = col["pr_m"].copy()
    rms = {}
    for name in remove:
        truth, model = COMPONENTS[name]
        if truth not in col or (model is not None and model not in col):
            raise ValueError(f"gnss.parquet: no column {truth!r}{f' or {model!r}' if model else ''}: "
                             f"the run's log lacks the {name} truth")
        part = col[truth] - (col[model] if model is not None else 0.0)
        ok = np.isfinite(part) & np.isfinite(pr)
        rms[name] = float(np.sqrt(np.mean(part[ok] ** 2))) if ok.any() else 0.0
        pr = pr - np.where(ok, part, 0.0)
        col[truth] = col[truth] - np.where(np.isfinite(part), part, 0.0)
    out = table
    for name in ["pr_m"] + [COMPONENTS[n][0] for n in remove]:
        i = out.column_names.index(name)
        out = out.set_column(i, out.schema.field(i), pa.array(pr if name == "pr_m" else col[name],
                                                             type=out.schema.field(i).type))
    return out, rms


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", type=Path, help="finished run folder (gnss.parquet with truth_* columns)")
    ap.add_argument("--remove", required=True, help=f"comma-separated components: {', '.join(COMPONENTS)}")
    ap.add_argument("--out", type=Path, required=True, help="folder of the copy (must not exist)")
    a = ap.parse_args(argv)
    remove = [s.strip() for s in a.remove.split(",") if s.strip()]
    bad = [s for s in remove if s not in COMPONENTS]
    if bad or not remove:
        ap.error(f"--remove {a.remove}: expected components among {', '.join(COMPONENTS)}")
    src = a.run / "gnss.parquet"
    if not src.is_file() or not (a.run / "metrics.json").is_file():
        ap.error(f"{a.run}: not a finished run folder with gnss.parquet")
    if a.out.exists():
        ap.error(f"--out {a.out}: exists; give a new folder")
    try:
        table, rms = ablate(pq.read_table(src), remove)
    except ValueError as exc:
        ap.error(str(exc))
    a.out.mkdir(parents=True)
    for f in sorted(a.run.iterdir()):
        if f.is_file() and f.name != "gnss.parquet":
            shutil.copy2(f, a.out / f.name)
    pq.write_table(table, a.out / "gnss.parquet")
    print(f"wrote {a.out} (a copy of {a.run}'s files, not its sub-folders) without: "
          + ", ".join(f"{n} (rms {v:.3f} m)" for n, v in rms.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
