"""Time of ``oins replay`` against the run it replays (the done-when asks for < 1/5).

    PYOPENGL_PLATFORM=osmesa .venv/bin/python benchmarks/replay.py [SCENARIO] [--duration S]
        [--out DIR] [--no-frame-cache] [--set filter.KEY=VALUE ...]

Flies the scenario once (``oins.scenarios.runner.fly``, the frame cache as ``oins fly`` uses
it unless ``--no-frame-cache``), then replays the folder with nothing changed and, if given,
with the ``--set`` overrides, all in this process (imports already done), and prints wall and
CPU seconds of each and the ratios. Wall time on a loaded shared machine depends on the
load: the CPU seconds (``time.process_time``, all threads) are the steadier comparison.
Also checks that the unchanged replay gives the run's filter figures exactly.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path


def _timed(f):
    w, c = time.perf_counter(), time.process_time()
    out = f()
    return out, time.perf_counter() - w, time.process_time() - c


def main(argv=None) -> int:
    from oins.render.cache import resolve_cache_dir
    from oins.scenarios.replay import comparison_table, replay
    from oins.scenarios.runner import fly
    from oins.scenarios.schema import load_scenario

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("scenario", nargs="?", default="demo")
    p.add_argument("--duration", type=float, default=30.0)
    p.add_argument("--out", type=Path, default=None)
    p.add_argument("--no-frame-cache", action="store_true")
    p.add_argument("--set", action="append", default=[])
    a = p.parse_args(argv)
    out = a.out or Path(tempfile.mkdtemp(prefix="oins-replay-bench-"))
    cache = resolve_cache_dir(None, disabled=a.no_frame_cache)
    m, w_fly, c_fly = _timed(lambda: fly(load_scenario(a.scenario), out, duration_s=a.duration, frame_cache=cache,
                                         report=False))
    fc = m["timing"].get("frame_cache") or {}
    r, w_rep, c_rep = _timed(lambda: replay(out))
    exact = r["filter"] == m["filter"]
    print(f"{a.scenario}, {m['duration_s']:.0f} s of flight, run folder {out}")
    print(f"frame cache: {fc.get('hits', 0)} hits, {fc.get('misses', 0)} rendered")
    print(f"{'':24s} {'wall s':>8s} {'CPU s':>8s}")
    print(f"{'oins fly':24s} {w_fly:8.2f} {c_fly:8.2f}")
    print(f"{'oins replay (unchanged)':24s} {w_rep:8.2f} {c_rep:8.2f}")
    print(f"{'ratio replay / fly':24s} {w_rep / w_fly:8.3f} {c_rep / c_fly:8.3f}")
    print(f"  of the replay: reading and checks {r['timing']['read_s']:.2f} s, filter {r['timing']['filter_s']:.2f} s "
          f"(wall)")
    print(f"unchanged replay reproduces metrics['filter'] exactly: {exact}")
    if a.set:
        r2, w2, c2 = _timed(lambda: replay(out, a.set, out / "replay-set"))
        print(f"{'replay ' + ' '.join(a.set):24s} {w2:8.2f} {c2:8.2f}")
        print(comparison_table(m, r2))
    return 0 if exact else 1


if __name__ == "__main__":
    sys.exit(main())
