"""Pipeline stage ``filter`` (after ``gnss``): the tightly coupled filter of :mod:`oins.fusion.filter`.

Runs when the scenario has a ``[filter]`` section (:class:`oins.fusion.filter_config.FilterConfig`)
and ``[imu]`` and ``[gnss]`` (their products ``"imu"`` and ``"gnss"``; without them it logs a
warning and does nothing); uses ``"baro"`` when present. The GNSS epochs must fall on the
IMU interval edges and the truth's time steps. Writes ``nav.csv`` (:data:`NAV_FILTER_COLUMNS`, one row per GNSS epoch: the
filter solution, its 1-sigma, its errors against the truth, rows used / rejected, NEES) and
``filter_rejections.csv`` (:data:`REJECTION_COLUMNS`), ``integrity.csv``
(:data:`oins.fusion.integrity_events.INTEGRITY_COLUMNS`: the events of the GNSS integrity monitor
and of every aiding source with an ``integrity`` log), and adds ``metrics["filter"]`` and
``metrics["integrity"]`` (:func:`oins.fusion.integrity_scoring.score`, with the protection
levels' bounding shares).
"""

from __future__ import annotations

import logging
import math

import numpy as np

from oins import io

from oins.errors import ScenarioError
from oins.fusion import error_model as em
from oins.fusion.filter import common_model_sigmas, run_filter
from oins.fusion.measurements import ICB, ICD, IBARO, IIONO, IISB, ITROPO, N_X
from oins.fusion.scoring import errors_against_truth, mean_chi2_bounds, nees
from oins.fusion.strapdown import state_from_truth
from oins.sensors import imu as imu_model

NAV_FILTER_COLUMNS = (
    "t_s", "lat_deg", "lon_deg", "h_m", "v_e_mps", "v_n_mps", "v_u_mps", "roll_deg", "pitch_deg", "heading_deg",
    "sigma_e_m", "sigma_n_m", "sigma_u_m", "sigma_ve_mps", "sigma_vn_mps", "sigma_vu_mps",
    "sigma_phi_e_deg", "sigma_phi_n_deg", "sigma_phi_u_deg",
    "err_e_m", "err_n_m", "err_u_m", "err_ve_mps", "err_vn_mps", "err_vu_mps",
    "err_phi_e_deg", "err_phi_n_deg", "err_phi_u_deg",
    "clock_bias_m", "clock_drift_mps", "glonass_isb_m", "baro_bias_m",
    "n_pr", "n_rate", "n_baro", "n_cam", "n_radalt", "n_rejected", "nees",
    "nees_position", "nees_velocity", "nees_attitude", "hpl_m", "vpl_m",
)
REJECTION_COLUMNS = ("t_s", "kind", "system", "prn", "w")
KIND_CODE = {"pr": 1, "rate": 2, "baro": 3, "cam": 4, "radalt": 5}
log = logging.getLogger(__name__)


def initial_covariance(cfg, grade: imu_model.ImuGrade, tilt_sigma_rad: float, heading_sigma_rad: float,
                       iono_common: float = 0.0, tropo_common: float = 0.0) -> np.ndarray:
    """P0 (N_X, N_X) from the ``[filter]`` sigmas, the IMU grade's one-sigma sensor errors and
    the receiver's common iono / tropo relative model errors."""
    s = np.zeros(N_X)
    s[[em.IE, em.IN, em.IH]] = cfg.initial_position_sigma_m
    s[em.IV3] = cfg.initial_velocity_sigma_mps
    s[4:6] = tilt_sigma_rad
    s[6] = heading_sigma_rad
    # turn-on bias and bias instability together; without misalignment states the misalignment
    # is folded into the scale factors
    fold = 0.0 if cfg.imu_misalignment_states else 1.0
    s[em.IBG] = np.hypot(grade.gyro_bias_radps, grade.gyro_gm_sigma_radps)
    s[em.IKG] = np.hypot(grade.gyro_scale, fold * grade.gyro_misalignment_rad)
    s[em.IBA] = np.hypot(grade.accel_bias_mps2, grade.accel_gm_sigma_mps2)
    s[em.IKA] = np.hypot(grade.accel_scale, fold * grade.accel_misalignment_rad)
    s[ICB] = cfg.initial_clock_bias_sigma_m
    s[ICD] = cfg.initial_clock_drift_sigma_mps
    s[IISB] = cfg.initial_isb_sigma_m
    s[IBARO] = cfg.baro_bias_sigma_m
    s[IIONO] = iono_common
    s[ITROPO] = tropo_common
    # a floor keeps P0 positive definite for an ideal IMU
    return np.diag(np.maximum(s, 1e-12) ** 2)


def misalignment_covariance(cfg, grade: imu_model.ImuGrade):
    """(6, 6) prior of the IMU misalignment states (gyro, accelerometer triads, rad^2): the grade's
    datasheet one-sigma values; None when ``cfg.imu_misalignment_states`` is off."""
    if not cfg.imu_misalignment_states:
        return None
    s = np.concatenate([np.broadcast_to(grade.gyro_misalignment_rad, (3,)),
                        np.broadcast_to(grade.accel_misalignment_rad, (3,))])
    return np.diag(np.maximum(s, 1e-12) ** 2)


def imu_process_psd(grade: imu_model.ImuGrade, scale: float = 1.0) -> np.ndarray:
    """(12, 12) noise PSD of the grade (white noise, bias instability as a random walk), times ``scale``."""
    return em.noise_psd(grade) * scale


def initial_state(scenario, truth, rng):
    """The filter's initial navigation state (:class:`~oins.fusion.strapdown.NavState`): the
    truth at t = 0 with the simulated alignment errors (``[imu]`` attitude errors, the drawn
    part from stream ``"imu.alignment"`` as the inertial stage draws it; position
    and velocity errors drawn from the ``[filter]`` initial sigmas, stream ``"filter.init"``,
    when ``seed_initial_errors``). Simulator side: a run records it (``replay.json``) so that
    a replay starts from the same state without the truth."""
    roll_e, pitch_e, head_e = scenario.imu.initial_attitude_error_rad(rng("imu.alignment"))
    if scenario.filter.seed_initial_errors:
        # the simulated initial error: drawn from the configured (unscaled) sigmas
        r = rng("filter.init")
        dp = r.standard_normal(3) * scenario.filter.initial_position_sigma_m
        dv = r.standard_normal(3) * scenario.filter.initial_velocity_sigma_mps
    else:
        dp = dv = np.zeros(3)
    return state_from_truth(truth, 0, (roll_e, pitch_e, head_e), dv, dp)


def run_scenario_filter(scenario, truth, products, rng, progress=None, aiding=(), nav0=None):
    """Set up and run the filter of ``scenario`` on the products of the earlier stages.

    ``nav0``: the initial state (default :func:`initial_state`; a replay passes the recorded one).
    ``truth`` scores the solution (errors, NEES) and, without ``nav0``, gives the initial state.
    Returns ``(result, errors dict of errors_against_truth, nees (N,), stride)``.
    """
    from oins.sensors.gnss import clock as gnss_clock

    k_noise = scenario.filter.noise_assumption_scale
    cfg = scenario.filter.with_noise_scaled()
    if scenario.imu is None or "imu" not in products or "gnss" not in products:
        raise ScenarioError("[filter] needs the [imu] and [gnss] sections (the inertial and gnss stages)")
    data = products["imu"]
    meas = products["gnss"]
    grade = imu_model.GRADES[scenario.imu.grade]
    # the simulated alignment errors set the initial state; the filter's sigmas are its own
    P0 = initial_covariance(cfg, grade, math.radians(cfg.initial_tilt_sigma_deg),
                            math.radians(cfg.initial_heading_sigma_deg), *common_model_sigmas(cfg))
    P0[7:19, 7:19] *= k_noise**2  # the grade's sensor-error sigmas are assumptions too
    P_mis = misalignment_covariance(cfg, grade)
    if P_mis is not None:
        P_mis *= k_noise**2
    if nav0 is None:
        nav0 = initial_state(scenario, truth, rng)
    osc = gnss_clock.OSCILLATORS[cfg.oscillator]  # the receiver's datasheet, not the simulated clock
    baro = products.get("baro") if cfg.baro else None
    res = run_filter(data, meas, nav0, truth.ellipsoid, cfg, P0, imu_process_psd(grade, cfg.process_noise_scale),
                     tuple(k_noise**2 * v for v in gnss_clock.clock_psd(osc)), baro=baro, progress=progress,
                     aiding=aiding, P_misalign=P_mis)
    dt_truth = float(truth.t_s[1] - truth.t_s[0])
    steps = res.solution.t_s / dt_truth
    stride = int(round(steps[1])) if len(steps) > 1 else 1
    if not np.allclose(steps, np.arange(len(steps)) * stride, atol=1e-6):
        raise ScenarioError("filter: the GNSS epochs must fall on the truth's time steps")
    err = errors_against_truth(res.solution, truth, stride=stride)
    e_pos = np.column_stack([err["east_m"], err["north_m"], err["up_m"]])
    nz = nees(e_pos, err["v_n_mps"], err["attitude_rad"], res.P_nees)
    return res, err, nz, stride


def _stats(x) -> dict:
    """rmse, p95, max and final of a series of error magnitudes."""
    x = np.abs(np.asarray(x, float))
    return {"rmse": float(np.sqrt(np.mean(x**2))), "p95": float(np.percentile(x, 95)), "max": float(np.max(x)),
            "final": float(x[-1])}


def block_nees(err, P_nees) -> dict:
    """Per-epoch NEES (N,) of position, velocity and attitude (3 dof each), by block name."""
    e = {"position": np.column_stack([err["east_m"], err["north_m"], err["up_m"]]),
         "velocity": err["v_n_mps"], "attitude": err["attitude_rad"]}
    out = {}
    for j, (name, x) in enumerate(e.items()):
        P = P_nees[:, 3 * j:3 * j + 3, 3 * j:3 * j + 3]
        out[name] = np.einsum("ki,ki->k", x, np.linalg.solve(P, x[:, :, None])[:, :, 0])
    return out


def nees_blocks(err, P_nees) -> dict:
    """Mean NEES of position, velocity, attitude (3 dof each) with the two-sided 95 % chi-square
    bounds of a mean over N independent epochs (``bounds_95``: ``chi2(3N) / N``) and over the
    effective number of independent epochs of the correlated sequence (``effective_samples``,
    ``bounds_95_effective``, :func:`oins.fusion.scoring.mean_chi2_bounds`): successive epochs
    are correlated (for tens of minutes with GNSS's slow errors), so one run's ``bounds_95``
    are far tighter than the spread of its mean."""
    per_epoch = block_nees(err, P_nees)
    return {name: {"mean": float(np.mean(v)), "dof": 3, **mean_chi2_bounds(v, 3)} for name, v in per_epoch.items()}


def outage_segments(res, err, distance_m, min_epochs: int = 2) -> list[dict]:
    """GNSS outages: stretches of epochs without a pseudorange row used (after the first fix).

    ``distance_m`` (N,): distance flown at each epoch (truth). Per segment: ``t_start_s``,
    ``t_end_s`` (last epoch without GNSS), ``distance_m``, ``horizontal_error_final_m`` (at its
    last epoch), ``horizontal_error_max_m``, ``drift_percent_of_distance``.
    """
    no_pr = res.n_used[:, 0] == 0
    first = int(np.argmax(~no_pr)) if (~no_pr).any() else len(no_pr)
    out = []
    k = first
    while k < len(no_pr):
        if not no_pr[k]:
            k += 1
            continue
        j = k
        while j + 1 < len(no_pr) and no_pr[j + 1]:
            j += 1
        if j - k + 1 >= min_epochs:
            # from the last epoch with GNSS to the last one without
            k0 = max(k - 1, 0)
            d = float(distance_m[j] - distance_m[k0])
            h = err["horizontal_m"][k0:j + 1]
            out.append({"t_start_s": float(res.solution.t_s[k0]), "t_end_s": float(res.solution.t_s[j]),
                        "distance_m": d, "horizontal_error_final_m": float(h[-1]),
                        "horizontal_error_max_m": float(np.max(h)),
                        "drift_percent_of_distance": float(100.0 * h[-1] / d) if d > 0 else None})
        k = j + 1
    return out


def summarize(res, err, nz, distance_m=None) -> dict:
    """The ``metrics["filter"]`` figures (see the README's Filter section)."""
    from oins.fusion.filter import ROW_KINDS

    att = np.degrees(np.linalg.norm(err["attitude_rad"], axis=1))
    rejected = {k: 0 for k in ROW_KINDS}
    for r in res.rejections:
        rejected[r.kind] += 1
    used = res.n_used.sum(axis=0)
    n = len(err["horizontal_m"])
    out = {
        "epochs": int(n),
        "horizontal_error_m": _stats(err["horizontal_m"]),
        "vertical_error_m": _stats(err["up_m"]),
        "velocity_error_mps": _stats(np.linalg.norm(err["v_n_mps"], axis=1)),
        "attitude_error_deg": _stats(att),
        "nees": {**nees_blocks(err, res.P_nees), "all": {"mean": float(np.mean(nz)), "dof": 9, **mean_chi2_bounds(nz, 9)}},
        "rows": {k: {"used": int(used[i]), "rejected": rejected[k]} for i, k in enumerate(ROW_KINDS)},
    }
    if distance_m is not None:
        out["segments"] = outage_segments(res, err, distance_m)
    return out


def integrity_events(res, aiding=()) -> list:
    """Every integrity event of a run, time-ordered: the filter's GNSS monitor and each aiding
    source that keeps an ``integrity`` log (e.g. the camera's fading-vision detector)."""
    from oins.fusion.integrity_events import IntegrityLog

    events = list(res.integrity.events) if res.integrity is not None else []
    for a in aiding:
        log_a = getattr(a, "integrity", None)
        if isinstance(log_a, IntegrityLog):
            events.extend(log_a.events)
    return IntegrityLog(events).sorted()


def write_integrity(ctx, res, err, aiding=()) -> None:
    """``integrity.csv`` and ``metrics["integrity"]`` (scored against the scenario's faults)."""
    from oins.fusion.integrity_events import INTEGRITY_COLUMNS
    from oins.fusion.integrity_scoring import protection_bounding, score, wave_estimates

    events = integrity_events(res, aiding)
    with io.atomic_path(ctx.out_dir / "integrity.csv") as tmp, open(tmp, "w", encoding="utf-8", newline="\n") as fh:
        fh.write(",".join(INTEGRITY_COLUMNS) + "\n")
        for e in events:
            fh.write(f"{e.t_s:.2f},{e.event},{e.source},{e.satellite},{e.statistic:.6g},{e.threshold:.6g},{e.action}\n")
    t_end = float(res.solution.t_s[-1]) if len(res.solution.t_s) else 0.0
    m = score(events, ctx.scenario.faults, t_end)
    if res.protection_m is not None:
        m["protection"] = protection_bounding(err["horizontal_m"], err["up_m"], res.protection_m)
    m["wave_estimates"] = wave_estimates(ctx.scenario.faults, ctx.products["gnss"], res.wave)
    ctx.metrics["integrity"] = m


def write_outputs(ctx, res, err, nz, stride: int = 1, aiding=()) -> None:
    """``nav.csv``, ``filter_rejections.csv``, ``integrity.csv``, ``metrics["filter"]`` and
    ``metrics["integrity"]`` of a filter run (``aiding``: its aiding sources, for their integrity logs)."""
    meas = ctx.products["gnss"]
    sol = res.solution
    sg = res.sigma
    pl = res.protection_m if res.protection_m is not None else np.full((len(nz), 2), np.nan)
    table = np.column_stack([
        sol.table(), sg[:, [em.IE, em.IN, em.IH]], sg[:, em.IV3], np.degrees(sg[:, 4:7]),
        err["east_m"], err["north_m"], err["up_m"], err["v_n_mps"], np.degrees(err["attitude_rad"]),
        res.clock, res.n_used, res.n_rejected, nz, *block_nees(err, res.P_nees).values(), pl,
    ])
    io.write_csv(ctx.out_dir / "nav.csv", NAV_FILTER_COLUMNS, table, fmt="%.12g")
    rows = []
    for r in res.rejections:
        gnss_row = r.kind in ("pr", "rate") and r.sat >= 0
        rows.append((r.t_s, KIND_CODE[r.kind], meas.system[r.sat] if gnss_row else 0,
                     meas.prn[r.sat] if gnss_row else (r.sat if r.kind == "cam" else 0), r.w))
    io.write_csv(ctx.out_dir / "filter_rejections.csv", REJECTION_COLUMNS,
                 np.array(rows, float).reshape(-1, len(REJECTION_COLUMNS)), fmt=["%.2f", "%d", "%d", "%d", "%.3f"])
    tr = ctx.truth
    speed = np.linalg.norm(tr.v_n_mps, axis=1)
    dist = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(tr.t_s))])  # flown, m
    ctx.metrics["filter"] = summarize(res, err, nz, dist[::stride][:len(nz)])
    if res.misalign is not None:
        ctx.metrics["filter"]["imu_misalignment"] = misalignment_summary(res.misalign, ctx.products.get("imu_errors"))
    write_integrity(ctx, res, err, aiding)


def misalignment_summary(misalign, imu_errors=None) -> dict:
    """``metrics["filter"]["imu_misalignment"]``: the final estimates and 1-sigma of the IMU
    misalignment states (mrad, x y z per triad) and, scored against the simulated errors when
    the run has them (``imu_errors``: :class:`oins.sensors.imu.ImuErrors`), the truth, the
    normalized errors at the end and their mean square (``z2_mean``, 1 for a consistent filter)."""
    last = np.asarray(misalign[-1], float)
    out = {"gyro_mrad": (last[:3] * 1e3).tolist(), "accel_mrad": (last[3:6] * 1e3).tolist(),
           "gyro_sigma_mrad": (last[6:9] * 1e3).tolist(), "accel_sigma_mrad": (last[9:12] * 1e3).tolist()}
    if imu_errors is not None:
        true = np.concatenate([imu_errors.gyro_misalignment_rad, imu_errors.accel_misalignment_rad])
        z = (last[:6] - true) / last[6:12]
        out.update(gyro_true_mrad=(true[:3] * 1e3).tolist(), accel_true_mrad=(true[3:] * 1e3).tolist(),
                   z_final=z.tolist(), z2_mean=float(np.mean(z**2)))
    return out


def stage_filter(ctx, aiding=()) -> None:
    """The filter alone (GNSS, baro and the given aiding sources); see :mod:`oins.scenarios.navigation`
    for the stage that adds the camera and the radar altimeter."""
    cfg = ctx.scenario.filter
    if cfg is None:
        return
    if ctx.scenario.imu is None or "imu" not in ctx.products or "gnss" not in ctx.products:
        log.warning("[filter] skipped: it needs the [imu] and [gnss] sections")
        return
    res, err, nz, stride = run_scenario_filter(ctx.scenario, ctx.truth, ctx.products, ctx.rng,
                                               ctx.progress("filter"), aiding=aiding)
    ctx.products["filter"] = res
    write_outputs(ctx, res, err, nz, stride, aiding=aiding)
