"""The navigation half of ``oins regress``: the filter's errors with camera rows, over seeds.

``oins regress record`` flies the scenario (the whole pipeline of ``oins fly``: rendered
frames, the front end in the loop, the filter with its camera rows) for a few seconds on
each of a few seeds (:data:`DEFAULT_SEEDS`; frames come from the frame cache after the
first seed: the seeds fly over the same ground) and stores, per score, the values per seed,
their mean and their sample standard deviation. ``oins regress check`` flies the same seeds
again (with the candidate's overrides) and compares the mean of each score over the seeds
with a tolerance derived from that seed-to-seed spread:

    regression when  mean_now > mean_base + K_SIGMA * std_base * sqrt(2 / n)

(``n`` seeds; ``std * sqrt(2 / n)`` is the standard deviation of a difference of two means
of ``n`` independent seeds, so a change that only redraws the noise fails with a probability
of about 0.1 % per score at ``K_SIGMA`` = 3 for normal scores). The NEES is checked on both
sides (too high: overconfident; too low: pessimistic). With nothing changed the same seeds
give the same values bit for bit, so a check of unchanged code always holds.

The front end's own scores stay in :mod:`oins.vision.regress` (one rendered segment, fixed
tolerances from its documentation); this module is the roof's part (it flies runs).
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from oins.errors import DataFormatError, InputError

#: The navigation scores: name -> (metric path, better: "lower" | "both").
NAV_SCORES: dict[str, tuple[str, str]] = {
    "horizontal_rms_m": ("filter.horizontal_error_m.rmse", "lower"),
    "horizontal_95_m": ("filter.horizontal_error_m.p95", "lower"),
    "vertical_95_m": ("filter.vertical_error_m.p95", "lower"),
    "velocity_rms_mps": ("filter.velocity_error_mps.rmse", "lower"),
    "attitude_rms_deg": ("filter.attitude_error_deg.rmse", "lower"),
    "nees_mean": ("filter.nees.all.mean", "both"),
}
#: Tolerance factor on the standard deviation of a difference of two seed means.
K_SIGMA = 3.0
#: Seeds flown by default (record and check fly the same ones).
DEFAULT_SEEDS = (0, 1, 2)


def _value(metrics: dict, path: str) -> float | None:
    node = metrics
    for k in path.split("."):
        node = node.get(k) if isinstance(node, dict) else None
    return float(node) if isinstance(node, (int, float)) and not isinstance(node, bool) else None


def fly_scores(scenario, seeds: Sequence[int], duration_s: float, frame_cache=None,
               progress: Callable[[float], None] | None = None) -> dict:
    """Fly ``scenario`` for ``duration_s`` on each seed; ``{"values": {score: [per seed]}, "camera_rows": [...]}``.

    Raises InputError when the scenario has no filter with camera rows to score.
    """
    from oins.scenarios.runner import fly

    if scenario.filter is None or scenario.camera is None or not scenario.filter.camera:
        raise InputError(f"scenario '{scenario.name}': the navigation regression needs [camera] and [filter] "
                         f"with camera = true (or --nav-seeds 0 for the front end only)")
    values: dict[str, list] = {k: [] for k in NAV_SCORES}
    cam_rows = []
    with tempfile.TemporaryDirectory(prefix="oins-regress-") as tmp:
        for i, seed in enumerate(seeds):
            sub = None
            if progress is not None:
                def sub(frac, i=i):  # noqa: E306
                    progress((i + frac) / len(seeds))
            m = fly(scenario, Path(tmp) / f"seed_{seed}", seed=int(seed), duration_s=duration_s,
                    frame_cache=frame_cache, report=False,
                    progress=(lambda desc: sub if desc == "filter" else (lambda f: None)) if sub else None)
            for k, (path, _) in NAV_SCORES.items():
                values[k].append(_value(m, path))
            cam_rows.append(int(((m.get("filter") or {}).get("rows") or {}).get("cam", {}).get("used", 0)))
    if progress is not None:
        progress(1.0)
    return {"values": values, "camera_rows": cam_rows}


def summarize(values: dict) -> dict:
    """Per score: ``values``, ``mean``, ``std`` (sample, ddof 1; 0 for one seed)."""
    out = {}
    for k, v in values.items():
        x = np.array([np.nan if a is None else a for a in v], float)
        out[k] = {"values": [None if not np.isfinite(a) else float(a) for a in x],
                  "mean": float(np.mean(x)) if np.isfinite(x).all() else None,
                  "std": float(np.std(x, ddof=1)) if len(x) > 1 and np.isfinite(x).all() else 0.0}
    return out


def record(scenario, seeds: Sequence[int], duration_s: float, frame_cache=None, progress=None) -> dict:
    """The ``navigation`` part of a baseline."""
    r = fly_scores(scenario, seeds, duration_s, frame_cache, progress)
    return {"seeds": [int(s) for s in seeds], "duration_s": float(duration_s), "k_sigma": K_SIGMA,
            "scores": summarize(r["values"]), "camera_rows_used": r["camera_rows"],
            "tolerance": "mean_now vs mean_base +- k_sigma * std_base * sqrt(2 / n seeds)"}


def check_baseline_section(nav: dict, path) -> None:
    """Refuse a malformed ``navigation`` section of a baseline file (one line naming the key)."""
    if not isinstance(nav, dict):
        raise DataFormatError(path, None, "key 'navigation': expected an object")
    seeds = nav.get("seeds")
    if not isinstance(seeds, list) or not seeds or not all(isinstance(s, int) and not isinstance(s, bool)
                                                           and s >= 0 for s in seeds):
        raise DataFormatError(path, None, f"key 'navigation.seeds': expected a list of seeds >= 0, got {seeds!r}")
    d = nav.get("duration_s")
    if isinstance(d, bool) or not isinstance(d, (int, float)) or not (math.isfinite(d) and d > 0):
        raise DataFormatError(path, None, f"key 'navigation.duration_s': expected a number > 0, got {d!r}")
    scores = nav.get("scores")
    if not isinstance(scores, dict):
        raise DataFormatError(path, None, "key 'navigation.scores': expected an object")
    for k in NAV_SCORES:
        s = scores.get(k)
        ok = isinstance(s, dict) and all(
            s.get(f) is None or (isinstance(s.get(f), (int, float)) and not isinstance(s.get(f), bool)
                                 and math.isfinite(s[f])) for f in ("mean", "std"))
        if not ok or (s.get("std") or 0) < 0:
            raise DataFormatError(path, None, f"key 'navigation.scores.{k}': expected mean and std numbers")


def compare(nav: dict, current_values: dict):
    """Check the current per-seed values against the baseline's ``navigation`` section:
    a list of :class:`oins.vision.regress.ScoreCheck` (name prefixed ``nav.``)."""
    from oins.vision.regress import ScoreCheck

    n = len(nav["seeds"])
    k = float(nav.get("k_sigma", K_SIGMA))
    out = []
    for name, (_, better) in NAV_SCORES.items():
        b = nav["scores"][name]
        x = np.array([np.nan if a is None else a for a in current_values[name]], float)
        now = float(np.mean(x)) if np.isfinite(x).all() else None
        if b.get("mean") is None:
            out.append(ScoreCheck(f"nav.{name}", None, now, None, "lower", True))
            continue
        slack = k * float(b["std"]) * math.sqrt(2.0 / n)
        lim = b["mean"] + slack
        if better == "both":
            ok = now is not None and abs(now - b["mean"]) <= slack
            out.append(ScoreCheck(f"nav.{name}", b["mean"], now, lim, "both", ok))
        else:
            ok = now is not None and now <= lim
            out.append(ScoreCheck(f"nav.{name}", b["mean"], now, lim, "lower", ok))
    return out


__all__ = ["NAV_SCORES", "K_SIGMA", "DEFAULT_SEEDS", "fly_scores", "record", "compare", "summarize",
           "check_baseline_section"]
