"""The ``gnss`` stage of ``oins fly``: receiver simulation, SPP + RAIM, files and metrics.

Writes into the run folder:

- ``gnss.parquet`` (:func:`oins.io.write_table`): one row per epoch and satellite above the elevation mask, columns
  :data:`GNSS_COLUMNS` (``system`` 1 = GPS, 2 = GLONASS; ``flags`` bits of
  :mod:`oins.sensors.gnss.receiver`: 1 tracked, 2 airframe-masked, 4 C/N0 below the
  tracking threshold, 8 wave/step fault active, 16 spoofed; ``pr_m``/``pr_rate_mps`` are
  NaN when not tracked; ``truth_*`` are the error components the simulation put in;
  ``el_rad`` is the elevation exactly as the filter reads it, for ``oins replay``).
- ``gnss_truth.csv``: per epoch, the true antenna ECEF position/velocity, receiver clock,
  jammer J/S and spoofing offset (:data:`TRUTH_COLUMNS`).
- ``spp.csv``: per epoch, the SPP + RAIM fix and its error (:data:`SPP_COLUMNS`).
- ``ins_minus_gnss.csv``: when the ``inertial`` stage ran (``[imu]``), the free-inertial
  predicted minus measured pseudoranges and rates of every tracked satellite, receiver
  clock removed (:func:`oins.sensors.gnss.receiver.ins_minus_gnss`; the seed's figures
  30-31).
"""

from __future__ import annotations

import logging

import numpy as np

from oins import earth, io
from oins.fusion import scoring, spp
from oins.sensors.gnss import timescale
from oins.sensors.gnss.almanac import GLONASS, GPS, epoch_gps_s, load_almanacs
from oins.sensors.gnss.faults import gnss_faults
from oins.sensors.gnss.receiver import FLAG_AIRFRAME_MASKED, ReceiverTruth, ins_minus_gnss, simulate

log = logging.getLogger(__name__)
#: An almanac further than this from the scenario start gives a warning (its orbits drift by kilometres).
MAX_ALMANAC_AGE_DAYS = 30.0

GNSS_COLUMNS = (
    "t_s", "gps_week", "gps_tow_s", "system", "prn", "channel", "pr_m", "pr_rate_mps", "cn0_dbhz", "el_deg",
    "az_deg", "sat_x_m", "sat_y_m", "sat_z_m", "sat_vx_mps", "sat_vy_mps", "sat_vz_mps", "sat_clock_m",
    "sat_clock_rate_mps",
    "iono_corr_m", "tropo_corr_m", "sigma_pr_m", "sigma_rate_mps", "flags",
    "truth_iono_m", "truth_tropo_m", "truth_multipath_m", "truth_noise_m", "truth_fault_m", "truth_sis_m",
    "el_rad",
)
_GNSS_FMT = ["%.2f", "%d", "%.3f", "%d", "%d", "%d", "%.4f", "%.4f", "%.2f", "%.4f", "%.4f", "%.3f", "%.3f", "%.3f",
             "%.4f", "%.4f", "%.4f", "%.4f", "%.6f", "%.4f", "%.4f", "%.4f", "%.5f", "%d", "%.4f", "%.4f", "%.4f", "%.4f",
             "%.4f", "%.4f", "%.9f"]
TRUTH_COLUMNS = (
    "t_s", "rx_x_m", "rx_y_m", "rx_z_m", "rx_vx_mps", "rx_vy_mps", "rx_vz_mps", "clock_bias_m", "clock_drift_mps",
    "glonass_isb_m", "js_db", "spoof_e_m", "spoof_n_m", "spoof_u_m", "n_tracked_gps", "n_tracked_glonass",
)
#: Columns of ``ins_minus_gnss.csv`` (written when the free-inertial solution exists; seed figures 30-31).
INS_MINUS_GNSS_COLUMNS = ("t_s", "system", "prn", "dpr_m", "drate_mps")
SPP_COLUMNS = (
    "t_s", "valid", "x_m", "y_m", "z_m", "lat_deg", "lon_deg", "h_m", "err_e_m", "err_n_m", "err_u_m", "n_used",
    "pdop", "hdop", "vdop", "raim_alarm", "n_excluded", "test_statistic", "threshold",
)


def gnss_table(meas) -> np.ndarray:
    """Rows of :data:`GNSS_COLUMNS` for every (epoch, satellite) above the elevation mask."""
    k, j = np.nonzero(meas.visible)
    week, tow = timescale.gps_seconds_to_week_tow(meas.t_gps_s[k])
    e = meas.errors
    cols = [
        meas.t_s[k], week, tow, meas.system[j], meas.prn[j], meas.channel[j], meas.pr_m[k, j], meas.rate_mps[k, j],
        meas.cn0_dbhz[k, j], np.degrees(meas.el_rad[k, j]), np.degrees(meas.az_rad[k, j]),
        *meas.sat_pos_m[k, j].T, *meas.sat_vel_mps[k, j].T, meas.sat_clock_m[k, j], meas.sat_clock_rate_mps[k, j],
        meas.iono_corr_m[k, j],
        meas.tropo_corr_m[k, j], meas.sigma_pr_m[k, j], meas.sigma_rate_mps[k, j], meas.flags[k, j],
        e["iono"][k, j], e["tropo"][k, j], e["multipath"][k, j], e["code_noise"][k, j], e["fault"][k, j],
        e["sis"][k, j],  # signal-in-space (satellite clock/ephemeris) error: pr = ... + truth_sis_m
        meas.el_rad[k, j],  # the receiver's elevation as the filter reads it (el_deg is rounded through degrees)
    ]
    return np.column_stack(cols)


def measurements_from_log(columns, data, scenario, duration_s: float, source: str = "gnss.parquet"):
    """The receiver's outputs read back from a ``gnss`` log (:func:`gnss_table`'s rows) as
    :class:`~oins.sensors.gnss.receiver.GnssMeasurements`, for a replay of the estimator.

    Parameters
    ----------
    columns, data : the log's column names and (rows, columns) values (:func:`oins.io.read_table`)
    scenario : the run's scenario (``[gnss]``: rate, systems and almanacs give the epochs and
        the satellite columns, in the order the receiver used)
    duration_s : the run's duration, s (the epochs are ``0, 1/rate_hz, ...`` up to it)

    Only what the receiver reports is filled (epoch x satellite cells without a row are NaN,
    not visible); the truth columns are not read. ``az_rad`` comes back through degrees and
    ``sigma_code_m`` is NaN: the filter reads neither.

    Raises
    ------
    DataFormatError : a missing column, a row off the epoch grid or of an unknown satellite.
    """
    from oins.errors import DataFormatError
    from oins.sensors.gnss.config import Gnss
    from oins.sensors.gnss.error_budget import PseudorangeErrorBudget
    from oins.sensors.gnss.receiver import FLAG_TRACKED, GnssMeasurements, satellite_ids, satellites

    missing = [c for c in GNSS_COLUMNS if c not in columns and not c.startswith("truth_")]
    if missing:
        raise DataFormatError(source, None, f"missing columns {missing} (a log of an older oins? fly the run again)")
    col = {c: data[:, columns.index(c)] for c in GNSS_COLUMNS if c in columns}
    cfg = scenario.gnss or Gnss()
    route = scenario.route
    t = np.arange(0.0, float(duration_s) + 1e-9, 1.0 / cfg.rate_hz)
    almanacs = load_almanacs(cfg.almanac_paths(), reference=route.start_time_utc)
    system, prn, channel = satellite_ids(satellites(cfg, almanacs))
    k = np.searchsorted(t, col["t_s"])
    k_ok = (k < len(t)) & (t[np.minimum(k, len(t) - 1)] == col["t_s"])
    sat = {(int(a), int(b)): j for j, (a, b) in enumerate(zip(system, prn))}
    j = np.array([sat.get((int(a), int(b)), -1) for a, b in zip(col["system"], col["prn"])], int)
    bad = np.flatnonzero(~k_ok | (j < 0))
    if bad.size:
        r = int(bad[0])
        raise DataFormatError(source, None, f"row {r} (t_s {col['t_s'][r]!r}, system {col['system'][r]:g}, "
                                            f"prn {col['prn'][r]:g}) is off the {cfg.rate_hz:g} Hz epochs up to "
                                            f"{duration_s:g} s or names no satellite of the run's almanacs")
    N, S = len(t), len(system)

    def grid(values, fill=np.nan):
        out = np.full((N, S), fill, dtype=np.asarray(values).dtype)
        out[k, j] = values
        return out

    def grid3(names):
        out = np.full((N, S, 3), np.nan)
        out[k, j] = np.column_stack([col[n] for n in names])
        return out

    visible = grid(np.ones(len(k), bool), False)
    flags = grid(col["flags"].astype(int), 0)
    return GnssMeasurements(
        t_s=t, t_gps_s=timescale.utc_to_gps_seconds(route.start_time_utc) + t, system=system, prn=prn, channel=channel, visible=visible,
        tracked=(flags & FLAG_TRACKED) != 0, flags=flags, pr_m=grid(col["pr_m"]), rate_mps=grid(col["pr_rate_mps"]),
        cn0_dbhz=grid(col["cn0_dbhz"]), el_rad=grid(col["el_rad"]), az_rad=grid(np.radians(col["az_deg"])),
        sat_pos_m=grid3(("sat_x_m", "sat_y_m", "sat_z_m")), sat_vel_mps=grid3(("sat_vx_mps", "sat_vy_mps", "sat_vz_mps")),
        sat_clock_m=grid(col["sat_clock_m"]), sat_clock_rate_mps=grid(col["sat_clock_rate_mps"]),
        iono_corr_m=grid(col["iono_corr_m"]), tropo_corr_m=grid(col["tropo_corr_m"]),
        sigma_pr_m=grid(col["sigma_pr_m"]), sigma_rate_mps=grid(col["sigma_rate_mps"]),
        sigma_code_m=np.full((N, S), np.nan), budget=PseudorangeErrorBudget.from_config(cfg),
        isb_m=0.0, datum=earth.get_ellipsoid(route.ellipsoid).name,
    )


def summarize(meas, track, ellipsoid, faults=()) -> dict:
    """The ``metrics["gnss"]`` figures of a run."""
    err = scoring.enu_errors(track.pos_m, meas.rx_pos_m, ellipsoid)
    ok = track.valid
    h = np.hypot(err[ok, 0], err[ok, 1])
    v = np.abs(err[ok, 2])
    in_view = meas.visible & ((meas.flags & FLAG_AIRFRAME_MASKED) == 0)
    out = {
        "epochs": int(len(meas.t_s)),
        "mean_in_view_gps": float(np.mean(np.sum(in_view[:, meas.system == 1], axis=1))),
        "mean_in_view_glonass": float(np.mean(np.sum(in_view[:, meas.system == 2], axis=1))),
        "mean_tracked_gps": float(np.mean(meas.count_tracked(GPS))),
        "mean_tracked_glonass": float(np.mean(meas.count_tracked(GLONASS))),
        "mean_pdop": float(np.nanmean(track.pdop)) if ok.any() else None,
        "spp_valid_fraction": float(np.mean(ok)),
        "spp_horizontal_error_95_m": float(np.percentile(h, 95)) if ok.any() else None,
        "spp_vertical_error_95_m": float(np.percentile(v, 95)) if ok.any() else None,
        "raim_alarm_fraction": float(np.mean(track.fault_detected)),
        "faults": [f.kind for f in gnss_faults(faults)],
    }
    if meas.spoofed is not None and meas.spoofed.any():
        s = meas.spoofed & ok
        d = err[s] - meas.spoof_offset_enu_m[s]
        out["spoofed_epochs"] = int(meas.spoofed.sum())
        out["spp_minus_false_trajectory_horizontal_95_m"] = float(np.percentile(np.hypot(d[:, 0], d[:, 1]), 95)) if s.any() else None
    return out


def rng_streams(seed: int):
    """``stream name -> Generator`` with the same streams as :meth:`RunContext.rng`."""
    import zlib

    return lambda stream: np.random.default_rng([seed, zlib.crc32(stream.encode())])


def simulate_scenario(scenario, truth, rng_factory, epoch_step_s: float | None = None, cfg=None, progress=None):
    """Receiver measurements and SPP track of ``scenario`` along ``truth`` (a Trajectory).

    ``epoch_step_s`` defaults to ``1 / cfg.rate_hz``; ``cfg`` defaults to the scenario's
    ``[gnss]`` (or the default section when it has none). Returns (measurements, track).
    ``progress``: called with the fraction done (receiver 0.4, then the SPP epochs).
    """
    from oins.sensors.gnss.config import Gnss

    cfg = cfg or scenario.gnss or Gnss()
    route = scenario.route
    duration = float(truth.t_s[-1])
    step = epoch_step_s or 1.0 / cfg.rate_hz
    epochs = np.arange(0.0, duration + 1e-9, step)
    rt = ReceiverTruth.from_trajectory(truth, epochs)
    almanacs = load_almanacs(cfg.almanac_paths(), reference=route.start_time_utc)
    t0 = timescale.utc_to_gps_seconds(route.start_time_utc)
    for name, alm in almanacs.items():
        age_d = abs(t0 - epoch_gps_s(alm)) / timescale.SECONDS_PER_DAY
        if name in cfg.systems and age_d > MAX_ALMANAC_AGE_DAYS:
            log.warning("%s almanac %s is %.0f days from the scenario start: satellite positions are only indicative",
                        name, alm.source, age_d)
    meas = simulate(cfg, almanacs, rt, t0, rng_factory, scenario.faults, duration)
    if progress is not None:
        progress(0.4)
    track = spp.spp_track(meas, cfg.raim_pfa, cfg.raim, truth.ellipsoid,
                          progress=None if progress is None else (lambda f: progress(0.4 + 0.6 * f)))
    if progress is not None:
        progress(1.0)
    return meas, track


def stage_gnss(ctx) -> None:
    """Simulate the receiver along the truth, fix SPP + RAIM, write the files, add ``metrics["gnss"]``."""
    cfg = ctx.scenario.gnss
    if cfg is None or ctx.truth is None:
        return
    truth = ctx.truth
    meas, track = simulate_scenario(ctx.scenario, truth, ctx.rng, progress=ctx.progress("gnss"))
    ctx.products["gnss"] = meas
    ctx.products["spp"] = track

    io.write_table(ctx.out_dir / "gnss", GNSS_COLUMNS, gnss_table(meas), fmt=_GNSS_FMT)
    io.write_csv(ctx.out_dir / "gnss_truth.csv", TRUTH_COLUMNS, np.column_stack([
        meas.t_s, meas.rx_pos_m, meas.rx_vel_mps, meas.clock_bias_m, meas.clock_drift_mps,
        np.full(len(meas.t_s), meas.isb_m), np.where(np.isfinite(meas.js_db), meas.js_db, np.nan),
        meas.spoof_offset_enu_m, meas.count_tracked(GPS), meas.count_tracked(GLONASS),
    ]), fmt="%.6f")
    err = scoring.enu_errors(track.pos_m, meas.rx_pos_m, truth.ellipsoid)
    lat, lon, hgt = earth.ecef_to_geodetic(track.pos_m[:, 0], track.pos_m[:, 1], track.pos_m[:, 2], truth.ellipsoid)
    io.write_csv(ctx.out_dir / "spp.csv", SPP_COLUMNS, np.column_stack([
        track.t_s, track.valid, track.pos_m, np.degrees(lat), np.degrees(lon), hgt, err, track.n_used, track.pdop,
        track.hdop, track.vdop, track.fault_detected, [len(x) for x in track.excluded], track.test_statistic,
        track.threshold,
    ]), fmt="%.9g")
    ctx.metrics["gnss"] = summarize(meas, track, truth.ellipsoid, ctx.scenario.faults)
    nav = ctx.products.get("free_inertial")
    if nav is not None:
        dpr, drate = ins_minus_gnss(meas, nav.t_s, nav.lat_rad, nav.lon_rad, nav.h_m, nav.v_n_mps, truth.ellipsoid)
        k, j = np.nonzero(meas.tracked)
        io.write_csv(ctx.out_dir / "ins_minus_gnss.csv", INS_MINUS_GNSS_COLUMNS, np.column_stack([
            meas.t_s[k], meas.system[j], meas.prn[j], dpr[k, j], drate[k, j]]), fmt=["%.2f", "%d", "%d", "%.4f", "%.5f"])
        ctx.products["ins_minus_gnss"] = (dpr, drate)
        ctx.metrics["gnss"]["ins_minus_gnss_max_abs_pr_m"] = float(np.nanmax(np.abs(dpr))) if k.size else None
        ctx.metrics["gnss"]["ins_minus_gnss_max_abs_rate_mps"] = float(np.nanmax(np.abs(drate))) if k.size else None


__all__ = ["stage_gnss", "simulate_scenario", "measurements_from_log", "rng_streams", "gnss_table", "summarize", "GNSS_COLUMNS", "TRUTH_COLUMNS", "SPP_COLUMNS"]
