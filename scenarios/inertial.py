"""Pipeline stage ``inertial`` (after ``truth``): IMU increments and the free-inertial solution.

Writes ``imu.parquet`` (:data:`oins.sensors.imu.IMU_COLUMNS`, every IMU interval) and
``free_inertial.csv`` (:data:`oins.fusion.strapdown.NAV_COLUMNS` plus the east, north and
up errors against the truth, at the truth-table rate), and adds ``metrics["free_inertial"]``.
Leaves ``ctx.products["imu"]`` (:class:`oins.sensors.imu.ImuData`), ``["imu_errors"]``
and ``["free_inertial"]`` (:class:`oins.fusion.strapdown.NavSolution`) for later stages.
Skipped when the scenario has no ``[imu]`` section.
"""

from __future__ import annotations

import math

import numpy as np

from oins import io
from oins.fusion import error_model as em
from oins.fusion.propagation import propagate_covariance
from oins.fusion.scoring import errors_against_truth
from oins.fusion.strapdown import NAV_COLUMNS, Strapdown, state_from_truth
from oins.sensors import imu as imu_model

#: Extra columns of ``free_inertial.csv``.
ERROR_COLUMNS = ("east_error_m", "north_error_m", "up_error_m")
#: Covariance propagation interval of the stage, s.
COVARIANCE_STEP_S = 1.0


def initial_covariance(errors: imu_model.ImuErrors, grade: imu_model.ImuGrade, attitude_sigma_rad) -> np.ndarray:
    """P0 (21, 21): grade sigmas for the sensor states, given attitude sigmas, zero elsewhere.

    The bias states hold the turn-on bias and the bias instability together (the IMU's
    Gauss-Markov bias starts stationary, so it is there from t = 0 with its steady sigma).
    """
    s = np.zeros(em.N_STATES)
    s[em.IPHI] = attitude_sigma_rad
    s[em.IBG] = np.hypot(grade.gyro_bias_radps, errors.gyro_gm_sigma_radps)
    s[em.IKG] = grade.gyro_scale
    s[em.IBA] = np.hypot(grade.accel_bias_mps2, errors.accel_gm_sigma_mps2)
    s[em.IKA] = grade.accel_scale
    return np.diag(s**2)


def stage_inertial(ctx) -> None:
    cfg = ctx.scenario.imu
    if cfg is None:
        return
    spec = ctx.scenario.route.spec()
    m = cfg.oversample  # 1 or even (validated)
    truth = ctx.truth
    fine = ctx.products["truth_fine"]  # flown once by the truth stage at step / oversample
    dec = cfg.decimation(spec.time_step_s)
    rng = ctx.rng("imu")
    errors = cfg.errors(rng)
    data = imu_model.simulate(fine, errors, rng, oversample=m, decimation=dec)
    io.write_table(ctx.out_dir / "imu", imu_model.IMU_COLUMNS, data.table(), fmt="%.12g")
    ctx.products["imu"] = data
    ctx.products["imu_errors"] = errors

    n_edges = len(data) + 1
    idx = np.arange(n_edges) * dec
    sd = Strapdown(spec.ellipsoid, cfg.vertical)
    state0 = state_from_truth(truth, 0, cfg.initial_attitude_error_rad(ctx.rng("imu.alignment")))
    # vertical aiding: the baro altimeter for "baro", the outside source (truth) for "external"
    h_ext = truth.h_m[idx]
    if cfg.vertical == "baro":
        h_ext = ctx.products["baro"].held_at(truth.t_s[idx])
    # one method whatever the duration: a shorter run gives the start of a longer one bit for bit
    sol = sd.run(state0, data.t_s, data.dtheta_rad, data.dv_mps, h_ext_m=h_ext,
                 v_u_ext_mps=truth.v_n_mps[idx, 2], progress=ctx.progress("strapdown"), method="windows")
    ctx.products["free_inertial"] = sol
    err = errors_against_truth(sol, truth, stride=dec)
    every = max(1, int(round(1.0 / (ctx.truth_rate_hz * spec.time_step_s * dec))))
    table = np.column_stack([sol.table(every), err["east_m"][::every], err["north_m"][::every], err["up_m"][::every]])
    io.write_csv(ctx.out_dir / "free_inertial.csv", NAV_COLUMNS + ERROR_COLUMNS, table, fmt="%.12g")

    # predicted 1-sigma growth by the error model (covariance propagation at its own rate)
    cov_every = max(1, int(round(COVARIANCE_STEP_S / float(data.t_s[1] - data.t_s[0]))))
    grade = imu_model.GRADES[cfg.grade]
    att_sigma = cfg.initial_attitude_sigma_rad()[[1, 0, 2]]
    P0 = initial_covariance(errors, grade, att_sigma)
    # one bias state per axis, turn-on bias + bias instability: a random constant of their combined
    # sigma. (As a Gauss-Markov state the turn-on bias decayed with tau and its initial variance
    # lacked the instability: adding bias instability lowered the prediction, 36 % under the
    # Monte Carlo RMS after 600 s of seed-male, tactical.)
    Q = em.noise_psd(errors)
    Q[6:, 6:] = 0.0  # no Gauss-Markov drive: its steady variance is in P0
    _, sig, _ = propagate_covariance(sol, data, P0, Q, spec.ellipsoid, cfg.vertical, cov_every)
    dv = err["v_n_mps"]
    ctx.metrics["free_inertial"] = {
        "grade": cfg.grade,
        "vertical": cfg.vertical,
        "horizontal_error_final_m": float(err["horizontal_m"][-1]),
        "horizontal_error_max_m": float(np.max(err["horizontal_m"])),
        "velocity_error_final_mps": float(np.linalg.norm(dv[-1])),
        "attitude_error_final_deg": float(np.degrees(np.linalg.norm(err["attitude_rad"][-1]))),
        "predicted_horizontal_sigma_final_m": float(math.hypot(sig[-1, em.IE], sig[-1, em.IN])),
    }
