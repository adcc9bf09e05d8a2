"""IMU misalignment states (block ``misalign`` of the filter, ``[filter] imu_misalignment_states``):
the block's place in the state, the correction of the increments against the simulator's sensor
model, and the states' consistency over seeds (their F columns: tests/fusion/test_error_model.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from oins import earth
from oins.fusion.filter import ErrorStateFilter
from oins.fusion.filter_config import FilterConfig
from oins.fusion.measurements import N_X, Nominal
from oins.fusion.strapdown import NavState
from oins.rotations import C_nb_from_euler, quat_from_dcm
from oins.sensors import imu
from oins.testing import fly_filter_stages


def _nominal(**kw):
    C = C_nb_from_euler(0.1, 0.05, 0.7)
    nav = NavState(math.radians(45.2), math.radians(45.3), 4000.0, np.array([20.0, 25.0, 3.0]), quat_from_dcm(C))
    return Nominal(nav, earth.WGS84, **kw)


def test_block_sits_after_the_radar_altimeter_and_before_the_constants():
    nom = _nominal(sat_bias_m=np.zeros(5), radalt_bias_m=0.0, imu_misalignment=True, map_bias_m=np.zeros(4),
                   landmark_e_m=np.zeros((2, 3)))
    b = nom.block("misalign")
    assert (b.start, b.stop) == (N_X + 5 + 1, N_X + 5 + 1 + 6)
    assert nom.block("map").start == b.stop
    assert nom.n_states == N_X + 5 + 1 + 6 + 4 + 6
    assert _nominal(sat_bias_m=np.zeros(5)).n_misalign == 0
    filt = ErrorStateFilter(nom, np.eye(nom.n_states), np.eye(12) * 1e-12, (0.1, 0.01), 0.0, 0.0)
    # in use from the start and propagated with the INS errors (not a constant block)
    assert filt.active[b].all() and set(range(b.start, b.stop)) <= set(filt._dynamic().tolist())


def test_corrected_increments_undo_the_simulated_misalignment():
    rng = np.random.default_rng(3)
    m_g, m_a = rng.normal(scale=2e-3, size=3), rng.normal(scale=2e-3, size=3)
    t = np.arange(11) * 0.01
    w = rng.normal(scale=0.3, size=(10, 3)) * 0.01
    f = (rng.normal(scale=1.0, size=(10, 3)) + [0.0, 0.0, 9.8]) * 0.01
    meas = imu.apply_errors(t, w, f, imu.ImuErrors(gyro_misalignment_rad=m_g, accel_misalignment_rad=m_a))
    nom = _nominal(imu_misalignment=True)
    filt = ErrorStateFilter(nom, np.eye(nom.n_states), np.eye(12) * 1e-12, (0.1, 0.01), 0.0, 0.0)
    dx = np.zeros(nom.n_states)
    dx[nom.block("misalign")] = np.concatenate([m_g, m_a])
    filt.feedback(dx)  # the filter now estimates the true misalignment
    dth, dv = filt.correct_increments(np.diff(t), meas.dtheta_rad, meas.dv_mps)
    # the exact inverse of the sensor model
    np.testing.assert_allclose(dth, w, rtol=0, atol=1e-12 * np.abs(w).max())
    np.testing.assert_allclose(dv, f, rtol=0, atol=1e-12 * np.abs(f).max())
    assert np.abs(meas.dv_mps - f).max() > 1e-3 * np.abs(f).max()  # the misalignment was there


#: seeds of the consistency test; a MEMS IMU (1 mrad per axis, its datasheet) on the demo,
#: GNSS and baro only: the turn makes the gyro's misalignment about x and y observable
SEEDS = (1, 2, 3, 4, 5, 6)


@pytest.fixture(scope="module")
def mems_runs(demo_scenario, tmp_path_factory):
    sc = demo_scenario.model_copy(update={"filter": FilterConfig(imu_misalignment_states=True), "terrain": None,
                                          "camera": None, "radar_altimeter": None, "vision": None,
                                          "imu": demo_scenario.imu.model_copy(update={"grade": "mems"})})
    first, out = None, []
    for s in SEEDS:
        ctx = fly_filter_stages(sc, tmp_path_factory.mktemp(f"mis{s}"), seed=s, truth_of=first)
        first = first or ctx
        out.append(ctx)
    return out


def test_misalignment_estimates_are_consistent_over_seeds(mems_runs):
    """The final misalignment estimates against the simulated ones, normalized by the filter's
    sigma: chi-square(6) per run if the states are consistent, the seeds independent, so the sum
    is chi-square(6 N); two-sided bounds at 5e-4 each (fails with probability 1e-3 when right)."""
    z2 = np.array([ctx.metrics["filter"]["imu_misalignment"]["z_final"] for ctx in mems_runs]) ** 2
    lo, hi = stats.chi2.ppf([5e-4, 1 - 5e-4], z2.size)
    print(f"misalignment z^2 per state (mean over seeds) {np.round(z2.mean(axis=0), 2)}, sum {z2.sum():.1f} "
          f"in [{lo:.1f}, {hi:.1f}]")
    assert lo < z2.sum() < hi
    # the states are not just their prior: the gyro's x and y misalignments are learnt in the turn
    sig = np.array([ctx.metrics["filter"]["imu_misalignment"]["gyro_sigma_mrad"] for ctx in mems_runs])
    assert np.all(sig[:, :2] < 0.9 * 1.0), sig


def test_attitude_nees_with_misalignment_states_inside_bounds(mems_runs):
    """The attitude's time-averaged NEES, one per seed, averaged over seeds, treated (conservatively)
    as the mean of one 3-dof chi-square draw per seed: inside the 0.5-99.5 % bounds."""
    nees = np.array([ctx.metrics["filter"]["nees"]["attitude"]["mean"] for ctx in mems_runs])
    lo, hi = stats.chi2.ppf([0.005, 0.995], 3 * len(nees)) / len(nees)
    print(f"attitude NEES per seed {np.round(nees, 2)}, mean {nees.mean():.2f} in [{lo:.2f}, {hi:.2f}]")
    assert lo < nees.mean() < hi


def test_without_the_states_the_misalignment_is_folded_into_the_scale_factors():
    from oins.fusion import error_model as em
    from oins.fusion.filter_stage import initial_covariance, misalignment_covariance

    g = imu.GRADES["mems"]
    on, off = FilterConfig(), FilterConfig(imu_misalignment_states=False)
    P_on, P_off = initial_covariance(on, g, 1e-3, 5e-3), initial_covariance(off, g, 1e-3, 5e-3)
    np.testing.assert_allclose(np.sqrt(np.diag(P_on)[em.IKG]), g.gyro_scale)
    np.testing.assert_allclose(np.sqrt(np.diag(P_off)[em.IKG]), np.hypot(g.gyro_scale, g.gyro_misalignment_rad))
    np.testing.assert_allclose(np.sqrt(np.diag(P_off)[em.IKA]), np.hypot(g.accel_scale, g.accel_misalignment_rad))
    np.testing.assert_allclose(np.sqrt(np.diag(misalignment_covariance(on, g))),
                               np.concatenate([g.gyro_misalignment_rad, g.accel_misalignment_rad]))
    assert misalignment_covariance(off, g) is None
