"""`oins fly --trajectory`: a recorded flight (noisy, irregular, gaps) smoothed into the truth."""

import json
import subprocess
import sys

import numpy as np
import pytest

from oins import earth, io
from oins.cli import main
from oins.fusion.scoring import errors_against_truth
from oins.fusion.strapdown import NavSolution
from oins.rotations import quat_from_dcm
from oins.scenarios.recorded import FlightSamples, RecordedTrajectory, noise_sigma, read_flight_csv

#: Noise put on the samples: position (each axis), attitude (each angle).
SIGMA_POS_M = 0.5
SIGMA_ATT_DEG = 0.05
#: Stated tolerances of the reconstruction at 5 Hz with that noise, over the whole demo route
#: (one 90 deg turn; roll rate steps of 5 deg/s). Measured over 20 seeds (median / worst):
#: position RMS 0.22 / 0.29 m, velocity RMS 0.11 / 0.17 m/s, attitude RMS 0.036 / 0.042 deg,
#: specific force RMS 0.070 / 0.23 m/s^2, angular rate RMS 0.11 / 0.11 deg/s.
TOL = {"pos_rms_m": 0.35, "vel_rms_mps": 0.25, "att_rms_deg": 0.06, "f_rms_mps2": 0.3, "w_rms_degps": 0.15}


def _noisy_samples(truth, every, rng):
    s = truth.slice(None, None, every)
    n = len(s.t_s)
    m_m, n_m = earth.radii_of_curvature(s.lat_rad, truth.ellipsoid)
    de, dn, du = rng.standard_normal((3, n)) * SIGMA_POS_M
    da = np.radians(rng.standard_normal((3, n)) * SIGMA_ATT_DEG)
    return FlightSamples(s.t_s.copy(), s.lat_rad + dn / (m_m + s.h_m), s.lon_rad + de / ((n_m + s.h_m) * np.cos(s.lat_rad)),
                         s.h_m + du, s.roll_rad + da[0], s.pitch_rad + da[1], s.heading_rad + da[2], "test")


def _errors(tr, ref):
    sol = NavSolution(tr.t_s, tr.lat_rad, tr.lon_rad, tr.h_m, tr.v_n_mps, quat_from_dcm(tr.C_nb))
    e = errors_against_truth(sol, ref)

    def rms(x):
        return float(np.sqrt(np.mean(np.sum(np.atleast_2d(x.T).T ** 2, axis=-1))))

    pos = np.column_stack([e["east_m"], e["north_m"], e["up_m"]])
    return {"pos_rms_m": rms(pos), "vel_rms_mps": rms(e["v_n_mps"]),
            "att_rms_deg": float(np.degrees(rms(e["attitude_rad"]))),
            "f_rms_mps2": rms(tr.f_ib_b_mps2 - ref.f_ib_b_mps2),
            "w_rms_degps": float(np.degrees(rms(tr.omega_ib_b_radps - ref.omega_ib_b_radps)))}


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_smoothing_recovers_the_demo_route(demo_scenario, demo_truth, seed):
    """5 Hz samples with noise give back the truth and its ideal IMU (specific force, rate)."""
    spec = demo_scenario.route.spec()
    rec = RecordedTrajectory(_noisy_samples(demo_truth, 20, np.random.default_rng(seed)), demo_truth.ellipsoid)
    tr = rec.sample(spec)
    assert tr.t_s[1] == pytest.approx(spec.time_step_s) and tr.t_s[-1] == pytest.approx(demo_truth.t_s[-1])
    err = _errors(tr, demo_truth.slice(0, len(tr)))
    for k, tol in TOL.items():
        assert err[k] < tol, (k, err[k])
    # the noise estimate the smoother used is the noise that was put in (within 10 %)
    assert np.allclose(rec.noise_sigma["position_m"], SIGMA_POS_M, rtol=0.1)
    assert np.allclose(rec.noise_sigma["attitude_deg"], SIGMA_ATT_DEG, rtol=0.1)


def test_noise_free_samples_give_the_truth_back(demo_scenario, demo_truth):
    s = demo_truth.slice(None, None, 10)
    rec = RecordedTrajectory(FlightSamples(s.t_s, s.lat_rad, s.lon_rad, s.h_m, s.roll_rad, s.pitch_rad, s.heading_rad,
                                           "exact"), demo_truth.ellipsoid)
    tr = rec.sample(demo_scenario.route.spec(), oversample=2)
    assert len(tr.t_s) == 2 * (len(demo_truth.t_s) - 1) + 1
    err = _errors(tr.slice(None, None, 2), demo_truth)
    assert err["pos_rms_m"] < 1e-3 and err["vel_rms_mps"] < 1e-3 and err["f_rms_mps2"] < 0.01


def test_noise_sigma_on_an_irregular_grid():
    rng = np.random.default_rng(5)
    t = np.cumsum(rng.uniform(0.05, 0.3, 4000))
    y = 50.0 * np.sin(t / 30.0) + rng.standard_normal(len(t)) * 0.2
    assert noise_sigma(t, y) == pytest.approx(0.2, rel=0.05)


def _flight_test_csv(path, truth, rng, every=10):
    """Flight-test style: 10 Hz with timing jitter, noise, two gaps and an empty cell, another column
    order, height in feet, heading in radians, GPS-like absolute time."""
    s = _noisy_samples(truth, every, rng)
    keep = np.ones(len(s.t_s), bool)
    keep[(s.t_s > 4.0) & (s.t_s < 5.5)] = False
    keep[(s.t_s > 12.0) & (s.t_s < 12.8)] = False
    jitter = rng.uniform(-0.004, 0.004, len(s.t_s))
    lines = ["# exported by a flight-test tool", "HEADING [rad],Latitude [deg],GPS_TIME,Longitude [deg],"
             "ALT_ELL [ft],Pitch [deg],Roll [deg]"]
    for i in np.nonzero(keep)[0]:
        lines.append(f"{s.heading_rad[i]:.8f},{np.degrees(s.lat_rad[i]):.9f},{318000.0 + s.t_s[i] + jitter[i]:.4f},"
                     f"{np.degrees(s.lon_rad[i]):.9f},{s.h_m[i] / 0.3048:.3f},{np.degrees(s.pitch_rad[i]):.5f},"
                     f"{np.degrees(s.roll_rad[i]):.5f}")
    cells = lines[10].split(",")
    cells[5] = ""  # an empty pitch cell: a one-row gap
    lines[10] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")
    return s, keep


def test_flight_test_csv_is_read(tmp_path, demo_truth):
    s, keep = _flight_test_csv(tmp_path / "ft.csv", demo_truth.slice(0, 3001), np.random.default_rng(3))
    cols = "t=GPS_TIME:s,h=ALT_ELL [ft]"
    f = read_flight_csv(tmp_path / "ft.csv", cols)
    assert len(f.t_s) == keep.sum() - 1 and f.dropped == 1
    assert f.t_s[0] == 0.0 and f.t_s[-1] == pytest.approx(30.0, abs=0.01)
    i = np.nonzero(keep)[0]
    i = np.delete(i, 8)  # the row with the empty cell
    assert np.allclose(f.h_m, s.h_m[i], atol=1e-3)
    assert np.allclose(f.heading_rad, s.heading_rad[i], atol=1e-7)
    assert np.allclose(np.degrees(f.lat_rad), np.degrees(s.lat_rad[i]), atol=1e-9)


BAD = {
    "missing": ("time,lat,lon,h\n0,45,45,4000\n", "no column for roll, pitch, heading"),
    "text": ("t,lat,lon,h,roll,pitch,heading\n" + "0,45,45,4000,0,0,0\n" * 3 + "1,45,x,4000,0,0,0\n", "line 5"),
    "backwards": ("t,lat,lon,h,roll,pitch,heading\n" + "".join(f"{t},45,45,4000,0,0,0\n" for t in
                                                              [0, 1, 2, 3, 2.5, 5, 6, 7, 8, 9]), "time does not increase"),
    "radians_as_degrees": ("t,lat_rad,lon,h,roll,pitch,heading\n" + "".join(f"{t},45,45,4000,0,0,0\n"
                                                                           for t in range(10)), "latitude"),
    "unit": ("t,lat,lon,h [furlong],roll,pitch,heading\n0,45,45,4000,0,0,0\n", "unknown length unit"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_trajectory_files_exit_2(tmp_path, case):
    text, expect = BAD[case]
    p = tmp_path / f"{case}.csv"
    p.write_text(text)
    r = subprocess.run([sys.executable, "-m", "oins.cli", "fly", "demo", "--trajectory", str(p), "--out",
                        str(tmp_path / "o")], capture_output=True, text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and str(p) in lines[0] and expect in lines[0], lines
    assert not (tmp_path / "o").exists()


def test_fly_a_recorded_demo_end_to_end(tmp_path, demo_scenario):
    """The demo's truth.csv exported at 5 Hz with noise (and a gap, columns shuffled) flown with
    --trajectory: sensors, rendering, front end and filter run, and the new truth.csv is the
    original within the tolerances above."""
    orig = tmp_path / "orig"
    assert main(["trajectory", "demo", "--out", str(tmp_path / "truth.csv"), "--rate", "10", "--duration", "16"]) == 0
    cols, t = io.read_csv(tmp_path / "truth.csv")
    rng = np.random.default_rng(8)
    t5 = t[::2]
    t5 = t5[(t5[:, 0] < 6.0) | (t5[:, 0] > 7.5)]  # a gap
    n = len(t5)
    c = {k: t5[:, cols.index(k)] for k in ("t_s", "lat_deg", "lon_deg", "h_m", "roll_deg", "pitch_deg", "heading_deg")}
    lat = np.radians(c["lat_deg"])
    m_m, n_m = earth.radii_of_curvature(lat)
    c["lat_deg"] = c["lat_deg"] + np.degrees(rng.standard_normal(n) * SIGMA_POS_M / (m_m + c["h_m"]))
    c["lon_deg"] = c["lon_deg"] + np.degrees(rng.standard_normal(n) * SIGMA_POS_M / ((n_m + c["h_m"]) * np.cos(lat)))
    c["h_m"] = c["h_m"] + rng.standard_normal(n) * SIGMA_POS_M
    for k in ("roll_deg", "pitch_deg", "heading_deg"):
        c[k] = c[k] + rng.standard_normal(n) * SIGMA_ATT_DEG
    order = ["heading_deg", "h_m", "t_s", "roll_deg", "lon_deg", "pitch_deg", "lat_deg"]
    io.write_csv(tmp_path / "flight.csv", order, np.column_stack([c[k] for k in order]), fmt="%.10f")
    assert main(["fly", "demo", "--trajectory", str(tmp_path / "flight.csv"), "--out", str(orig),
                 "--duration", "12"]) == 0
    m = json.loads((orig / "metrics.json").read_text())
    assert m["trajectory"]["samples"] == n and m["duration_s"] == pytest.approx(12.0)
    assert {"vision", "filter", "render", "radar_altimeter"} <= set(m)
    assert m["vision"]["mean_tracks"] > 50
    assert m["filter"]["horizontal_error_m"]["rmse"] < 10.0
    cols2, new = io.read_csv(orig / "truth.csv")
    k = len(new)
    ref = t[:k]
    assert cols2 == cols and np.allclose(new[:, 0], ref[:, 0])
    m_m, n_m = earth.radii_of_curvature(np.radians(ref[:, 1]))
    dn = np.radians(new[:, 1] - ref[:, 1]) * (m_m + ref[:, 3])
    de = np.radians(new[:, 2] - ref[:, 2]) * (n_m + ref[:, 3]) * np.cos(np.radians(ref[:, 1]))
    du = new[:, 3] - ref[:, 3]
    assert np.sqrt(np.mean(dn**2 + de**2 + du**2)) < TOL["pos_rms_m"]
    dv = new[:, 4:7] - ref[:, 4:7]
    assert np.sqrt(np.mean(np.sum(dv**2, axis=1))) < TOL["vel_rms_mps"]
    datt = (new[:, 7:10] - ref[:, 7:10] + 180.0) % 360.0 - 180.0
    assert np.sqrt(np.mean(np.sum(datt**2, axis=1))) < TOL["att_rms_deg"] * 2  # three angles, not the rotation
