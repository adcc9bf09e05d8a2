"""Scoring of the integrity events against the scenario's injected faults (truth side).

Reads the detectors' :class:`oins.fusion.integrity_events.IntegrityEvent` records and the
scenario's ``[[faults]]`` and feeds nothing back to the estimator. A detection event matches an
injected fault of its kind (:data:`EVENT_OF_FAULT`) when it falls in ``[start_s, end_s +
grace_s]`` (for a satellite fault: of the same satellite); every other detection event of a
scored kind is a false alarm.
"""

from __future__ import annotations

import math

import numpy as np

#: The detection event that answers each injected fault kind.
EVENT_OF_FAULT = {"gnss_wave": "wave_error", "gnss_step": "wave_error", "gnss_spoofing": "spoofing",
                  "gnss_jamming": "jamming"}
#: Detection events the scoring knows (other sources' events are counted, not scored).
SCORED_EVENTS = frozenset(EVENT_OF_FAULT.values())


def _label(fault) -> str:
    sysname = getattr(fault, "system", None)
    if sysname is None:
        return ""
    return f"{'G' if sysname == 'GPS' else 'R'}{int(fault.prn):02d}"


def score(events, faults, t_end_s: float, grace_s: float = 60.0) -> dict:
    """The ``metrics["integrity"]`` dict.

    Parameters
    ----------
    events : IntegrityEvent records (any order); faults : the scenario's faults (those of
    :data:`EVENT_OF_FAULT` are scored); t_end_s : last epoch of the run (faults starting later are
    not scored); grace_s : how long after a fault's end an alarm still belongs to it.

    Returns ``detections`` (one entry per injected fault: kind, satellite, start, end, first
    matching detection time, ``detection_delay_s`` (None when missed)), ``detection_delay_s``
    (list, one per fault), ``false_alarms`` (count) and ``false_alarm_events``, ``exclusions``
    (count of excluding actions and the total excluded time per source), ``events`` (count per
    event name).
    """
    ev = sorted(events, key=lambda e: e.t_s)
    det = [e for e in ev if e.event in SCORED_EVENTS]
    matched = set()
    out_det = []
    for f in faults or ():
        name = EVENT_OF_FAULT.get(getattr(f, "kind", ""))
        if name is None or f.start_s > t_end_s:
            continue
        end = t_end_s if f.end_s is None else min(f.end_s, t_end_s)
        sat = _label(f) if f.kind in ("gnss_wave", "gnss_step") else ""
        hits = [i for i, e in enumerate(det) if e.event == name and f.start_s <= e.t_s <= end + grace_s
                and (not sat or e.satellite == sat)]
        matched.update(hits)
        t_det = det[hits[0]].t_s if hits else None
        out_det.append({"kind": f.kind, "satellite": sat, "start_s": float(f.start_s), "end_s": float(end),
                        "detected_s": t_det, "detection_delay_s": None if t_det is None else float(t_det - f.start_s)})
    false = [det[i] for i in range(len(det)) if i not in matched]
    # exclusions: from an "exclude_*" action to the next "readmit" of the same source (or the end)
    excl, open_at = {}, {}
    n_excl = 0
    for e in ev:
        if e.action.startswith("exclude"):
            n_excl += 1
            open_at.setdefault(e.source, e.t_s)
        elif e.action == "readmit" and e.source in open_at:
            excl[e.source] = excl.get(e.source, 0.0) + e.t_s - open_at.pop(e.source)
    for src, t0 in open_at.items():
        excl[src] = excl.get(src, 0.0) + max(t_end_s - t0, 0.0)
    counts = {}
    for e in ev:
        counts[e.event] = counts.get(e.event, 0) + 1
    return {
        "detections": out_det,
        "detection_delay_s": [d["detection_delay_s"] for d in out_det],
        "false_alarms": len(false),
        "false_alarm_events": [{"t_s": e.t_s, "event": e.event, "satellite": e.satellite} for e in false],
        "exclusions": {"count": n_excl, "excluded_s": excl},
        "events": counts,
    }


def wave_estimates(faults, meas, wave) -> list[dict]:
    """Per injected ``gnss_wave`` fault: the wave states' rate estimate at the last epoch of the
    fault that its satellite held a slot, against the true rate ``c1 + 2 c2 tau``:
    ``rate_estimate_mps``, ``rate_sigma_mps``, ``rate_true_mps``, ``rate_error_sigmas`` (None
    fields when the satellite never had states during the fault); ``states_removed_s``: first
    epoch after the fault's end without its states (None if still held at the end of the run).

    ``meas``: GnssMeasurements (system, prn, t_s); ``wave``: :attr:`FilterResult.wave`.
    """
    out = []
    if wave is None:
        return out
    sat, est, sig = wave
    t = np.asarray(meas.t_s[:len(sat)], float)
    for f in faults or ():
        if getattr(f, "kind", "") != "gnss_wave":
            continue
        sid = 1 if f.system == "GPS" else 2
        cols = np.flatnonzero((meas.system == sid) & (meas.prn == f.prn))
        rec = {"satellite": _label(f), "start_s": float(f.start_s), "rate_estimate_mps": None, "rate_sigma_mps": None,
               "rate_true_mps": None, "rate_error_sigmas": None, "states_removed_s": None}
        if cols.size and sat.shape[1]:
            c = int(cols[0])
            end = t[-1] if f.end_s is None else f.end_s
            held = (sat == c)
            k_in = np.flatnonzero(held.any(axis=1) & (t >= f.start_s) & (t < end))
            if k_in.size:
                k = int(k_in[-1])
                w = int(np.flatnonzero(held[k])[0])
                tau = t[k] - f.start_s
                true = f.c1_mps + 2.0 * f.c2_mps2 * tau
                rec.update(rate_estimate_mps=float(est[k, w, 1]), rate_sigma_mps=float(sig[k, w, 1]),
                           rate_true_mps=float(true), rate_error_sigmas=float((est[k, w, 1] - true) / sig[k, w, 1]))
            after = np.flatnonzero((t >= end) & ~held.any(axis=1))
            if f.end_s is not None and after.size:
                rec["states_removed_s"] = float(t[after[0]])
        out.append(rec)
    return out


def protection_bounding(err_h_m, err_v_m, protection_m) -> dict:
    """Share of epochs whose horizontal / vertical error exceeds the protection level (epochs with
    a finite level), and the levels' medians."""
    pl = np.asarray(protection_m, float)
    ok = np.isfinite(pl).all(axis=1)
    eh, ev = np.abs(np.asarray(err_h_m, float))[ok], np.abs(np.asarray(err_v_m, float))[ok]
    n = int(ok.sum())
    if n == 0:
        return {"epochs": 0}
    return {"epochs": n, "hpl_exceeded_share": float(np.mean(eh > pl[ok, 0])),
            "vpl_exceeded_share": float(np.mean(ev > pl[ok, 1])),
            "hpl_median_m": float(np.median(pl[ok, 0])), "vpl_median_m": float(np.median(pl[ok, 1])),
            "hpl_max_m": float(np.max(pl[ok, 0])) if n else math.nan}


__all__ = ["score", "protection_bounding", "wave_estimates", "EVENT_OF_FAULT", "SCORED_EVENTS"]
