"""Tightly coupled filter (oins.fusion.filter): measurement Jacobians, segment-wise strapdown,
noiseless run, accuracy against SPP and free inertial, NEES, gating of a pseudorange step,
coasting through total GNSS jamming."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from oins.testing import fly_filter_stages
from oins import earth
from oins.errors import ValidationError
from oins.fusion import error_model as em
from oins.fusion.filter import check_covariance
from oins.fusion.filter_config import FilterConfig
from oins.fusion.measurements import (N_X, BaroHeightModel, Nominal, PseudorangeModel, RangeRateModel,
                                      numerical_jacobian)
from oins.fusion.scoring import errors_against_truth
from oins.fusion.strapdown import NavState, Strapdown, segment_carry, state_from_truth
from oins.rotations import C_nb_from_euler, quat_from_dcm


def _matched(gnss):
    """``gnss`` with the receiver's error budget (its sigma_pr_m, the SPP / RAIM weights) equal to
    the simulated errors: the filter is compared with SPP at its best (the datasheet defaults
    are pessimistic, see benchmarks/gnss_errors.py). The filter has its own assumptions ([filter])."""
    from oins.sensors.gnss.error_budget import simulation_matched_keys

    return gnss.model_copy(update=simulation_matched_keys(gnss))


def _demo(demo_scenario, **filter_kw):
    """The demo as a GNSS + baro flight, exactly aligned (the bounds below were set so; the
    consistency tests fly the built-in's alignment drawn from the filter's prior)."""
    imu = demo_scenario.imu.model_copy(update={"initial_attitude_sigma_deg": None})
    return demo_scenario.model_copy(update={"filter": FilterConfig(**filter_kw), "terrain": None, "camera": None,
                                            "radar_altimeter": None, "vision": None, "imu": imu,
                                            "gnss": _matched(demo_scenario.gnss)})


# --- measurement models ------------------------------------------------------------------

@pytest.fixture(scope="module")
def nominal():
    C = C_nb_from_euler(0.1, 0.05, 0.7)
    nav = NavState(math.radians(45.2), math.radians(45.3), 4000.0, np.array([20.0, 25.0, 3.0]), quat_from_dcm(C))
    return Nominal(nav, earth.WGS84, 1000.0, 5.0, 15.0, -130.0, 0.05, -0.02, sat_bias_m=np.linspace(-2.0, 3.0, 10))


def _sky(nominal, n=7, seed=1):
    r, _, _ = nominal.ecef()
    rng = np.random.default_rng(seed)
    up = r / np.linalg.norm(r)
    d = rng.normal(size=(n, 3))
    d += 1.5 * up  # above the horizon
    d /= np.linalg.norm(d, axis=1)[:, None]
    sat = r + 2.2e7 * d
    return sat, rng.normal(size=(n, 3)) * 3000.0, rng


def test_measurement_jacobians_match_finite_differences(nominal):
    sat, vel, rng = _sky(nominal)
    n = len(sat)
    glo = np.arange(n) % 2 == 1
    models = [
        PseudorangeModel(sat, rng.normal(size=n) * 10 + 2.2e7, glo, np.eye(n), rng.uniform(2, 20, n),
                         rng.uniform(2, 10, n), sat_cols=np.array([0, 2, 3, 5, 6, 8, 9])),
        RangeRateModel(sat, vel, rng.normal(size=n), np.eye(n)),
        BaroHeightModel(3870.0, 1.0),
    ]
    for m in models:
        res, H, R = m(nominal)
        assert H.shape == (len(m.z), N_X + 10) and R.shape == (len(m.z), len(m.z))
        np.testing.assert_allclose(res, m.predict(nominal) - m.z, rtol=0, atol=1e-9)
        Hn = numerical_jacobian(m, nominal)
        # position columns of the rate rows are ~1e-4 (line-of-sight turn): absolute tolerance well below them
        np.testing.assert_allclose(H, Hn, rtol=1e-6, atol=1e-8, err_msg=type(m).__name__)
    # the rate rows do depend on position (line of sight turns), the pseudorange rows on the clock/atmosphere
    assert np.abs(models[1](nominal)[1][:, em.IE]).max() > 1e-6
    assert np.all(models[0](nominal)[1][:, 25] > 0)
    assert models[0](nominal)[1][:, N_X:].sum() == n  # one per-satellite state per row


def test_covariance_check_rejects_non_psd():
    P = np.eye(3)
    P[0, 1] = P[1, 0] = 2.0
    with pytest.raises(ValidationError):
        check_covariance(P)
    np.testing.assert_array_equal(check_covariance(np.diag([1.0, 0.0, 2.0])), np.diag([1.0, 0.0, 2.0]))


# --- strapdown segment by segment --------------------------------------------------------

def test_strapdown_in_segments_reproduces_one_piece(demo_scenario):
    from oins.scenarios.trajectory import generate
    from oins.sensors.imu import draw_errors, simulate

    truth = generate(demo_scenario.route.spec(), duration_s=20.0)
    imu = simulate(truth, draw_errors("tactical", np.random.default_rng(3)), np.random.default_rng(4))
    sd = Strapdown(truth.ellipsoid, "free")
    s0 = state_from_truth(truth, 0)
    whole = sd.run(s0, imu.t_s, imu.dtheta_rad, imu.dv_mps)
    carry, state, parts = (None, None), s0, []
    for a, b in ((0, 300), (300, 301), (301, 1250), (1250, len(imu))):
        sol = sd.run(state, imu.t_s[a:b + 1], imu.dtheta_rad[a:b], imu.dv_mps[a:b], prev_increments=carry[0],
                     prev_state=carry[1])
        carry = segment_carry(sol, imu.dtheta_rad[a:b], imu.dv_mps[a:b])
        state = sol.state(len(sol) - 1)
        parts.append(sol)
    # to round-off: records longer than the strapdown's _LOOP_MAX go by windows of fixed-point
    # sweeps, so the parts and the whole do not add in the same order (1e-16 rad is 0.6 nm)
    for name in ("lat_rad", "lon_rad"):
        assert abs(getattr(parts[-1], name)[-1] - getattr(whole, name)[-1]) < 1e-15
    assert abs(parts[-1].h_m[-1] - whole.h_m[-1]) < 1e-9
    np.testing.assert_allclose(parts[-1].q_nb_wxyz[-1], whole.q_nb_wxyz[-1], rtol=0, atol=1e-14)
    np.testing.assert_allclose(parts[1].v_n_mps[-1], whole.v_n_mps[301], rtol=0, atol=1e-12)


# --- whole runs ----------------------------------------------------------------------------

def test_noiseless_run_keeps_the_error_near_zero(demo_scenario, tmp_path):
    g = demo_scenario.gnss.model_copy(update=dict(
        iono_residual=0.0, tropo_residual=0.0, multipath_zenith_m=0.0, multipath_low_m=0.0, sis_sigma_m=0.0,
        dll_bandwidth_hz=0.01, fll_bandwidth_hz=0.01, oscillator="OCXO"))
    # the filter is told so (its own assumptions: a user configuring a noiseless receiver)
    sc = _demo(demo_scenario, baro=False, seed_initial_errors=False, iono_residual=0.0, tropo_residual=0.0,
               multipath_zenith_m=0.0, multipath_low_m=0.0, sis_sigma_m=0.0, dll_bandwidth_hz=0.01, oscillator="OCXO")
    sc = sc.model_copy(update={"gnss": g, "imu": sc.imu.model_copy(update={"grade": "ideal"}), "baro": None})
    ctx = fly_filter_stages(sc, tmp_path, duration_s=90.0)
    m = ctx.metrics["filter"]
    assert m["horizontal_error_m"]["max"] < 0.3
    assert m["vertical_error_m"]["p95"] < 0.3
    assert m["velocity_error_mps"]["rmse"] < 5e-3
    assert sum(r["rejected"] for r in m["rows"].values()) == 0
    from oins.fusion.filter_stage import NAV_FILTER_COLUMNS
    from oins.io import read_csv

    cols, nav = read_csv(tmp_path / "nav.csv")
    assert tuple(cols) == NAV_FILTER_COLUMNS and len(nav) == 91
    e = nav[:, cols.index("err_e_m")]
    assert np.max(np.abs(e)) < 0.3 and np.all(nav[:, cols.index("sigma_e_m")] > 0)


@pytest.fixture(scope="module")
def nominal_runs(demo_scenario, tmp_path_factory):
    """Tactical IMU + nominal GNSS + baro on the whole demo, seeds 7 (the scenario's), 1, 2, 3."""
    sc = _demo(demo_scenario)
    return {s: fly_filter_stages(sc, tmp_path_factory.mktemp(f"seed{s}"), seed=s) for s in (7, 1, 2, 3)}


def test_filter_beats_spp_and_free_inertial(nominal_runs):
    for seed, ctx in nominal_runs.items():
        f, g, fi = ctx.metrics["filter"], ctx.metrics["gnss"], ctx.metrics["free_inertial"]
        assert f["horizontal_error_m"]["p95"] <= g["spp_horizontal_error_95_m"], seed
        assert f["horizontal_error_m"]["max"] < fi["horizontal_error_max_m"] / 30.0, seed
        assert f["velocity_error_mps"]["rmse"] < 0.05, seed
        assert f["attitude_error_deg"]["rmse"] < 0.1, seed
        assert sum(r["rejected"] for r in f["rows"].values()) <= 3, seed  # nominal data: the gate (pfa 1e-3 per test) hardly fires


def test_time_averaged_nees_inside_chi_square_bounds(nominal_runs):
    # one time-averaged NEES per seed; their mean treated (conservatively, the samples of a run
    # being correlated) as the mean of one 9-dof chi-square draw per seed
    nees = np.array([ctx.metrics["filter"]["nees"]["all"]["mean"] for ctx in nominal_runs.values()])
    M = len(nees)
    lo, hi = stats.chi2.ppf([0.005, 0.995], 9 * M) / M
    assert lo < nees.mean() < hi, (nees, lo, hi)


def test_pseudorange_step_is_rejected_by_the_gate(demo_scenario, nominal_runs, tmp_path):
    from oins.sensors.gnss.config import GnssStepFault

    base = nominal_runs[7]
    meas = base.products["gnss"]
    # a GPS satellite tracked over the whole fault window
    win = (meas.t_s >= 100) & (meas.t_s <= 180)
    cand = [j for j in range(len(meas.prn)) if meas.system[j] == 1 and meas.tracked[win, j].all()]
    j = max(cand, key=lambda c: meas.el_rad[win, c].min())
    fault = GnssStepFault(kind="gnss_step", system="GPS", prn=int(meas.prn[j]), start_s=100.0, end_s=180.0,
                          step_m=30.0)
    sc = _demo(demo_scenario).model_copy(update={"faults": [fault]})
    ctx = fly_filter_stages(sc, tmp_path, duration_s=180.0)
    res = ctx.products["filter"]
    on = [r for r in res.rejections if r.kind == "pr" and r.sat == j and 100 <= r.t_s <= 180]
    n_epochs = int(np.sum((meas.t_s >= 100) & (meas.t_s <= 180)))
    assert len(on) >= 0.95 * n_epochs
    assert not [r for r in res.rejections if r.kind == "pr" and r.sat == j and r.t_s < 100]
    from oins.io import read_csv

    cols, rej = read_csv(tmp_path / "filter_rejections.csv")
    assert np.sum((rej[:, cols.index("prn")] == meas.prn[j]) & (rej[:, cols.index("kind")] == 1)) == len(on)
    # the step does not leak into the solution
    err = errors_against_truth(res.solution, ctx.truth, stride=100)
    k = (res.solution.t_s >= 100) & (res.solution.t_s <= 180)
    base_err = errors_against_truth(base.products["filter"].solution, base.truth, stride=100)
    assert np.max(err["horizontal_m"][k]) < np.max(base_err["horizontal_m"][:181]) + 1.0


#: Seeds of the jamming-coast statistics (the demo's own and nine others), and the run length:
#: the jammer of the built-in gnss-jamming scenario switched on after the demo's turn (about
#: 140-160 s), total loss from about 182 s. The turn separates the accelerometer biases from
#: the tilts and the heading error, so the INS the filter coasts on is calibrated. (Jammed from
#: 60 s, before the turn, the outage starts with the turn and the filter's error grows about
#: 0.35 times the free one.)
COAST_SEEDS = (7, 1, 2, 3, 4, 5, 6, 8, 9, 10)
COAST_DURATION_S = 260.0
#: bound on the median over COAST_SEEDS of (filter's horizontal error at the end of the coast) /
#: (free-inertial drift over the coast), see test_coast_beats_free_inertial_in_the_median
COAST_MEDIAN_RATIO = 0.25


@pytest.fixture(scope="module")
def coast_runs(demo_scenario, tmp_path_factory):
    """Per seed of COAST_SEEDS: :func:`oins.testing.outage_figures` (the filter's horizontal
    error and covariance at the end of the outage, its 1-sigma at both ends, the free-inertial
    drift over it)."""
    from oins.sensors.gnss.config import GnssJammingFault
    from oins.testing import outage_figures

    jam = GnssJammingFault(kind="gnss_jamming", start_s=170.0, end_s=300.0, ramp_end_s=190.0, js_start_db=10.0,
                           js_end_db=50.0)
    sc = _demo(demo_scenario).model_copy(update={"faults": [jam]})
    first = None
    runs = []
    for seed in COAST_SEEDS:
        ctx = fly_filter_stages(sc, tmp_path_factory.mktemp(f"coast{seed}"), seed=seed, duration_s=COAST_DURATION_S,
                   truth_of=first)
        first = first or ctx
        runs.append(outage_figures(ctx))
    return runs


def test_coast_error_is_consistent_with_the_filter_sigma(coast_runs):
    """At the end of the coast the horizontal errors, normalized by the filter's own covariance,
    are chi-square(2) each if the filter is consistent; the seeds are independent, so their sum
    is chi-square(2 N). Two-sided bounds at 5e-4 each: the test fails with probability 1e-3 when
    the filter is right (optimistic: sum too large; pessimistic: too small)."""
    nees = np.array([r["err_en_m"] @ np.linalg.solve(r["P_en_m2"], r["err_en_m"]) for r in coast_runs])
    n = len(nees)
    lo, hi = stats.chi2.ppf([5e-4, 1 - 5e-4], 2 * n)
    r0 = coast_runs[0]
    print(f"coast: outage {r0['t_end_s'] - r0['t_start_s']:.0f} s, horizontal error at its end "
          f"{np.round([np.hypot(*r['err_en_m']) for r in coast_runs], 1)} m, 1-sigma {r0['sigma_start_m']:.2f} -> "
          f"{r0['sigma_end_m']:.2f} m, NEES {np.round(nees, 2)}, sum {nees.sum():.1f} in [{lo:.1f}, {hi:.1f}]")
    for r in coast_runs:
        assert r["total"] and r["t_end_s"] - r["t_start_s"] >= 30.0  # a total outage of at least 30 s
        assert r["sigma_end_m"] > 2.0 * r["sigma_start_m"]  # the 1-sigma follows the coasting
    assert lo < nees.sum() < hi


def test_coast_beats_free_inertial_in_the_median(coast_runs):
    """Median over the seeds of (filter's horizontal error at the end of the coast) / (horizontal
    drift of the free-inertial solution over the same interval) below COAST_MEDIAN_RATIO.

    The bound comes from 40 pilot seeds (201-240, ``benchmarks/filter_coast.py``): ratio median
    0.039, 90 % 0.082, max 0.216, none above 0.25. The median of N = 10 seeds exceeds the bound
    only if at least 5 of them do; for a per-seed probability p of exceeding it that has
    probability binom.sf(4, 10, p), 1.1e-4 at p = 0.056, the 90 % upper confidence bound on p
    from 0 of 40.
    """
    drift = np.array([r["free_drift_m"] for r in coast_runs])
    ratio = np.array([np.hypot(*r["err_en_m"]) for r in coast_runs]) / drift
    print(f"coast: free-inertial drift {np.round(drift, 0)} m, ratio {np.round(ratio, 3)}, median {np.median(ratio):.3f}")
    assert np.median(ratio) < COAST_MEDIAN_RATIO


def test_filter_section_is_validated(demo_scenario):
    from oins.errors import ScenarioError
    from oins.scenarios.schema import parse_scenario

    assert demo_scenario.filter is not None  # the demo flies the filter
    data = demo_scenario.model_dump(mode="json", exclude_none=True)
    data["filter"] = {"gate_probabilty": 0.01}
    with pytest.raises(ScenarioError, match="gate_probabilty"):
        parse_scenario(data, "x.toml")
    data.pop("filter")
    assert parse_scenario(data, "x.toml").filter is None


def test_filter_without_imu_is_skipped(demo_scenario, tmp_path, caplog):
    # (a scenario derived from the demo without [imu] keeps [filter]: the stage warns and does nothing)
    sc = _demo(demo_scenario).model_copy(update={"imu": None})
    ctx = fly_filter_stages(sc, tmp_path, duration_s=3.0)
    assert "filter" not in ctx.metrics and not (tmp_path / "nav.csv").exists()
    assert "skipped" in caplog.text
