"""Where a flight's memory peaks: ``oins fly`` (``oins.scenarios.runner.fly``) with a thread that
samples the process's resident memory every second together with the stage and the main
thread's innermost frames, then prints the peak and the largest sample of each stage.

Usage::

    PYOPENGL_PLATFORM=osmesa /usr/bin/time -v .venv/bin/python benchmarks/run_memory.py seed-male OUT \\
        [--seed 1] [--duration S] [--frame-cache DIR]

Writes ``OUT.rss`` (seconds, resident MB, glibc's arenas in use and free MB from ``mallinfo2``
(-1 without glibc), stage, frames) beside the run folder ``OUT``: a resident size far above
the arenas' use is freed memory the process still holds (see :mod:`oins.heap`).
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
import traceback


def _arenas_mb() -> tuple[float, float]:
    """(in use, free) MB of glibc's malloc arenas (``mallinfo2``), or (-1, -1) without glibc."""
    import ctypes

    class Mallinfo2(ctypes.Structure):
        _fields_ = [(n, ctypes.c_size_t) for n in ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks",
                                                   "fsmblks", "uordblks", "fordblks", "keepcost")]

    try:
        fn = ctypes.CDLL(None).mallinfo2
    except (OSError, AttributeError):
        return -1.0, -1.0
    fn.restype = Mallinfo2
    m = fn()
    return m.uordblks / 2**20, m.fordblks / 2**20


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096 / 2**20


def main() -> None:
    from oins.scenarios import runner
    from oins.scenarios.schema import load_scenario

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario")
    p.add_argument("out")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--duration", type=float)
    p.add_argument("--frame-cache")
    a = p.parse_args()
    main_id = threading.get_ident()
    stage = ["-"]
    per_stage: dict[str, tuple[float, str]] = {}
    t0 = time.perf_counter()

    def sample(log):
        while True:
            fr = sys._current_frames().get(main_id)
            where = " < ".join(f"{f.name}:{f.lineno}" for f in traceback.extract_stack(fr)[-4:][::-1]) if fr else ""
            r = _rss_mb()
            if r > per_stage.get(stage[0], (0.0, ""))[0]:
                per_stage[stage[0]] = (r, where)
            used, free = _arenas_mb()
            log.write(f"{time.perf_counter() - t0:8.1f} {r:8.0f} {used:7.0f} {free:7.0f} {stage[0]:16s} {where}\n")
            log.flush()
            time.sleep(1.0)

    def marked(name, fn):
        def run(ctx):
            stage[0] = name
            fn(ctx)
        return run

    runner.STAGES[:] = [(name, marked(name, fn)) for name, fn in runner.STAGES]
    sc = load_scenario(a.scenario)
    with open(a.out.rstrip("/") + ".rss", "w") as log:
        threading.Thread(target=sample, args=(log,), daemon=True).start()
        m = runner.fly(sc, a.out, seed=a.seed, duration_s=a.duration, frame_cache=a.frame_cache)
    t = m["timing"]
    print(f"{a.scenario} seed {a.seed}: {t['realtime_factor']:.2f}x real time, peak_memory_mb {t['peak_memory_mb']:.0f}")
    for name, (mb, where) in per_stage.items():
        print(f"  {name:16s} largest sample {mb:7.0f} MB at {where}")


if __name__ == "__main__":
    main()
