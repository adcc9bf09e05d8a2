"""Vision regression testing: record a front end's scores on a scenario, check a rerun against them.

``oins regress record SCENARIO --baseline FILE`` renders a short segment of the scenario
(default 10 s), runs the front end and stores its scores with their tolerances;
``oins regress check SCENARIO --baseline FILE`` reruns with the baseline's settings (plus
any ``--set key=value`` overrides of the ``[vision]`` section, e.g. a candidate front-end
change) and fails (exit 1) when a score is worse than its baseline by more than its
tolerance, printing which.

Scores (see :mod:`oins.vision.frontend`) and their default tolerances:

======================  =========  ==========================
score                   better     regression when
======================  =========  ==========================
mean_tracks             higher     < baseline - 10 %
match_precision         higher     < baseline - 0.01
median_track_err_px     lower      > baseline + 0.05 px
mean_track_length       higher     < baseline - 10 %
======================  =========  ==========================
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

from oins import io
from oins.errors import DataFormatError, InputError

#: name -> (better, absolute tolerance, relative tolerance)
SCORES: dict[str, tuple[str, float, float]] = {
    "mean_tracks": ("higher", 0.0, 0.10),
    "match_precision": ("higher", 0.01, 0.0),
    "median_track_err_px": ("lower", 0.05, 0.0),
    "mean_track_length": ("higher", 0.0, 0.10),
}

FORMAT = "oins-vision-baseline-1"


@dataclass
class ScoreCheck:
    name: str
    baseline: float | None
    current: float | None
    limit: float | None
    better: str
    ok: bool


def limit_of(name: str, baseline: float) -> float:
    """The worst acceptable value of a score given its baseline."""
    better, tol_abs, tol_rel = SCORES[name]
    slack = tol_abs + tol_rel * abs(baseline)
    return baseline - slack if better == "higher" else baseline + slack


def compare(baseline_scores: dict, current_scores: dict) -> list[ScoreCheck]:
    """Check each score of the baseline; a score missing now (None / NaN) where it had a value regresses."""
    out = []
    for name, spec in SCORES.items():
        if name not in baseline_scores:
            continue
        b = baseline_scores[name]
        c = current_scores.get(name)
        better = spec[0]
        if b is None or (isinstance(b, float) and math.isnan(b)):
            out.append(ScoreCheck(name, None, c, None, better, True))
            continue
        lim = limit_of(name, float(b))
        if c is None or (isinstance(c, float) and math.isnan(c)):
            ok = False
        else:
            ok = c >= lim if better == "higher" else c <= lim
        out.append(ScoreCheck(name, float(b), None if c is None else float(c), lim, better, ok))
    return out


def format_report(checks: list[ScoreCheck]) -> str:
    """A readable table of the checks; regressions are marked and named."""

    def f(x):
        return "-" if x is None else f"{x:.4g}"

    lines = [f"{'score':22s} {'baseline':>10s} {'now':>10s} {'limit':>10s}  status"]
    for c in checks:
        op = {"higher": ">=", "lower": "<="}.get(c.better, "within baseline +-")
        lim = c.limit if c.better != "both" or c.limit is None else c.limit - c.baseline
        status = "ok" if c.ok else f"REGRESSED (needs {op} {f(lim)})"
        lines.append(f"{c.name:22s} {f(c.baseline):>10s} {f(c.current):>10s} {f(c.limit):>10s}  {status}")
    bad = [c.name for c in checks if not c.ok]
    lines.append(f"regressed: {', '.join(bad)}" if bad else "all scores hold")
    return "\n".join(lines)


def parse_overrides(items: list[str] | None) -> dict:
    """``["max_per_cell=6", "descriptor=sift"]`` -> dict with JSON-parsed values (strings as-is)."""
    out = {}
    for item in items or []:
        if "=" not in item:
            raise InputError(f"--set: expected KEY=VALUE, got {item!r}")
        k, v = item.split("=", 1)
        try:
            out[k.strip()] = json.loads(v)
        except json.JSONDecodeError:
            out[k.strip()] = v
    return out


def vision_config(scenario, overrides: dict | None = None):
    """The scenario's ``[vision]`` settings (or defaults) with ``overrides`` applied (validated)."""
    import pydantic

    from oins.errors import ScenarioError
    from oins.schema_types import describe_error
    from oins.vision.config import VisionConfig

    base = (getattr(scenario, "vision", None) or VisionConfig()).model_dump()
    base.update(overrides or {})
    try:
        return VisionConfig.model_validate(base)
    except pydantic.ValidationError as exc:
        raise ScenarioError(f"[vision] override: {describe_error(exc, base, prefix='vision.')}") from None


def run_scores(scenario, duration_s: float, overrides: dict | None = None, seed: int | None = None,
               progress=None) -> dict:
    """Render ``duration_s`` of ``scenario`` and score our front end: the front-end metrics dict.
    ``progress``: called with the fraction of frames rendered."""
    from oins.testing import render_segment, score_frontend

    cfg = vision_config(scenario, overrides)
    seg = render_segment(scenario, duration_s=duration_s, seed=seed, frame_rate_hz=cfg.frame_rate_hz,
                         progress=progress)
    return score_frontend(seg, config=cfg)


def record(scenario, baseline_path, duration_s: float = 10.0, overrides: dict | None = None,
           seed: int | None = None, progress=None, extra: dict | None = None) -> dict:
    """Score the front end and write the baseline file (with the sections of ``extra``, e.g. the
    navigation scores of :mod:`oins.scenarios.regress`); returns its content."""
    metrics = run_scores(scenario, duration_s, overrides, seed, progress)
    content = {
        "format": FORMAT,
        "scenario": scenario.name,
        "duration_s": duration_s,
        "seed": scenario.seed if seed is None else seed,
        "overrides": overrides or {},
        "scores": {k: metrics.get(k) for k in SCORES},
        "tolerances": {k: {"better": b, "abs": a, "rel": r} for k, (b, a, r) in SCORES.items()},
        "info": {k: metrics.get(k) for k in ("frames", "matches", "tracks", "truth")},
        **(extra or {}),
    }
    io.write_json(baseline_path, content)
    return content


def load_baseline(path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such baseline file (record one with `oins regress record`)")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise DataFormatError(path, exc.lineno, f"malformed JSON: {exc.msg}") from None
    except UnicodeDecodeError:
        raise DataFormatError(path, None, "not a text file, expected a JSON vision baseline") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT or "scores" not in data:
        fmt = data.get("format") if isinstance(data, dict) else None
        raise DataFormatError(path, None, f"not a vision baseline (format {fmt!r})")
    scores = data["scores"]
    if not isinstance(scores, dict):
        raise DataFormatError(path, None, "key 'scores': expected an object of scores")
    for name in SCORES:
        if name not in scores:
            raise DataFormatError(path, None, f"key 'scores.{name}': missing")
        v = scores[name]
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float))):
            raise DataFormatError(path, None, f"key 'scores.{name}': expected a number or null, got {v!r}")
    dur = data.get("duration_s")
    if isinstance(dur, bool) or not isinstance(dur, (int, float)) or not (math.isfinite(dur) and dur > 0):
        raise DataFormatError(path, None, f"key 'duration_s': expected a number > 0, got {dur!r}")
    seed = data.get("seed")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
        raise DataFormatError(path, None, f"key 'seed': expected an integer >= 0, got {seed!r}")
    if not isinstance(data.get("overrides") or {}, dict):
        raise DataFormatError(path, None, f"key 'overrides': expected an object, got {data['overrides']!r}")
    return data


def check(scenario, baseline_path, overrides: dict | None = None, duration_s: float | None = None,
          seed: int | None = None, progress=None) -> tuple[bool, str, list[ScoreCheck]]:
    """Rerun with the baseline's settings (+ ``overrides``); ``(all ok, report text, checks)``."""
    from oins.scenarios.preflight import check_scenario

    base = load_baseline(baseline_path)
    # scores of another scenario, segment length or seed are not comparable: a false pass or regression
    if base.get("scenario") is not None and base["scenario"] != scenario.name:
        raise InputError(f"{baseline_path}: recorded on scenario '{base['scenario']}', not '{scenario.name}'")
    if duration_s is not None and float(duration_s) != float(base["duration_s"]):
        raise InputError(f"{baseline_path}: recorded over {base['duration_s']:g} s, not --duration {duration_s:g} "
                         "(leave --duration out, or record a new baseline)")
    if seed is not None and base.get("seed") is not None and seed != base["seed"]:
        raise InputError(f"{baseline_path}: recorded with seed {base['seed']}, not --seed {seed} "
                         "(leave --seed out, or record a new baseline)")
    ov = dict(base.get("overrides") or {})
    ov.update(overrides or {})
    dur = float(base["duration_s"] if duration_s is None else duration_s)
    vision_config(scenario, ov)  # the baseline's overrides too, before any work
    check_scenario(scenario, "regress", dur)
    metrics = run_scores(scenario, dur, ov, base.get("seed") if seed is None else seed, progress)
    checks = compare(base["scores"], metrics)
    head = f"scenario '{scenario.name}', {dur:g} s, baseline {baseline_path}"
    if ov:
        head += f", overrides {ov}"
    text = head + "\n" + format_report(checks)
    return all(c.ok for c in checks), text, checks
