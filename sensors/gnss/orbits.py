"""Satellite position, velocity and clock from almanacs.

GPS: IS-GPS-200 table 20-IV (Keplerian elements with the almanac subset: no harmonic
corrections), in WGS-84. GLONASS: ICD GLONASS edition 5.1, appendix A.3.1.3 (almanac
algorithm with the secular J2 drift of node and perigee, the iterated osculating
semi-major axis and the short-period J2 corrections between the node epoch and the
epoch), in PZ-90. :func:`satellite_state` converts either to the datum asked for with
:data:`oins.earth.PZ90_11_TO_WGS84`.

All functions are vectorised over the epoch array ``t_gps_s`` (GPS seconds since
1980-01-06, shape (N,)) for one satellite and return positions (N, 3) m, velocities
(N, 3) m/s in the Earth-fixed frame, satellite clock offsets (N,) s (``t_sv - t_sys``)
and their rates (N,) s/s.
"""

from __future__ import annotations

import math

import numpy as np

from oins import earth
from oins.sensors.gnss.almanac import GLONASS, GPS, GlonassAlmanacRecord, GpsAlmanacRecord

#: IS-GPS-200 constants.
GPS_MU_M3PS2 = 3.986005e14
GPS_OMEGA_E_RADPS = 7.2921151467e-5
#: ICD GLONASS 5.1 constants (PZ-90), in km and s as in the ICD.
GLO_MU_KM3PS2 = 398600.4418
GLO_AE_KM = 6378.136
GLO_J2 = 1082.62575e-6
GLO_OMEGA_E_RADPS = 7.292115e-5  # PZ-90.11 value; reproduces the ICD worked example
GLO_T_NOMINAL_S = 43200.0
GLO_I_NOMINAL_DEG = 63.0


def _kepler(m, e, iterations: int = 12):
    """Eccentric anomaly from mean anomaly (Newton), arrays."""
    ecc = np.asarray(e, dtype=float)
    E = np.array(m, dtype=float, copy=True)
    for _ in range(iterations):
        E = E - (E - ecc * np.sin(E) - m) / (1.0 - ecc * np.cos(E))
    return E


def gps_state(rec: GpsAlmanacRecord, t_gps_s):
    """GPS satellite ECEF (WGS-84) position (N,3) m, velocity (N,3) m/s, clock (N,) s, clock rate (N,)."""
    t = np.atleast_1d(np.asarray(t_gps_s, dtype=float))
    a = rec.sqrt_a_m05**2
    n = math.sqrt(GPS_MU_M3PS2 / a**3)
    e = rec.ecc
    tk = t - rec.t_oa_gps_s
    mk = rec.m0_rad + n * tk
    E = _kepler(mk, e)
    cE, sE = np.cos(E), np.sin(E)
    nu = np.arctan2(math.sqrt(1.0 - e * e) * sE, cE - e)
    phi = nu + rec.w_rad
    r = a * (1.0 - e * cE)
    om = rec.omega0_rad + (rec.omega_dot_radps - GPS_OMEGA_E_RADPS) * tk - GPS_OMEGA_E_RADPS * rec.toa_s
    om_dot = rec.omega_dot_radps - GPS_OMEGA_E_RADPS
    ci, si = math.cos(rec.i0_rad), math.sin(rec.i0_rad)
    cp, sp = np.cos(phi), np.sin(phi)
    co, so = np.cos(om), np.sin(om)
    xp, yp = r * cp, r * sp
    E_dot = n / (1.0 - e * cE)
    nu_dot = E_dot * math.sqrt(1.0 - e * e) / (1.0 - e * cE)
    r_dot = a * e * sE * E_dot
    xp_dot = r_dot * cp - r * nu_dot * sp
    yp_dot = r_dot * sp + r * nu_dot * cp
    x = xp * co - yp * ci * so
    y = xp * so + yp * ci * co
    z = yp * si
    vx = xp_dot * co - yp_dot * ci * so - y * om_dot
    vy = xp_dot * so + yp_dot * ci * co + x * om_dot
    vz = yp_dot * si
    clk = rec.af0_s + rec.af1_sps * tk
    return np.stack([x, y, z], -1), np.stack([vx, vy, vz], -1), clk, np.full_like(tk, rec.af1_sps)


def _glo_corrections(B, sin2i, cos2i, sci, ci, h, l, L):
    """Short-period J2 perturbations of ICD GLONASS 5.1 A.3.1.3 step 9 at mean longitude L.

    Returns (delta_a / a, delta_h, delta_l, delta_lambda, delta_i, delta_L).
    """
    c1, s1 = np.cos(L), np.sin(L)
    c2, s2 = np.cos(2 * L), np.sin(2 * L)
    c3, s3 = np.cos(3 * L), np.sin(3 * L)
    c4, s4 = np.cos(4 * L), np.sin(4 * L)
    k = 1.0 - 1.5 * sin2i
    da = 2 * B * k * (l * c1 + h * s1) + B * sin2i * (0.5 * h * s1 - 0.5 * l * c1 + c2 + 3.5 * l * c3 + 3.5 * h * s3)
    dh = (B * k * (s1 + 1.5 * l * s2 - 1.5 * h * c2)
          - 0.25 * B * sin2i * (s1 - 7.0 / 3.0 * s3 + 5 * l * s2 - 8.5 * l * s4 + 8.5 * h * c4 + h * c2)
          - 0.5 * B * cos2i * l * s2)
    dl = (B * k * (c1 + 1.5 * l * c2 + 1.5 * h * s2)
          - 0.25 * B * sin2i * (-c1 - 7.0 / 3.0 * c3 - 5 * h * s2 - 8.5 * l * c4 - 8.5 * h * s4 + l * c2)
          + 0.5 * B * cos2i * h * s2)
    dlam = -B * ci * (3.5 * l * s1 - 2.5 * h * c1 - 0.5 * s2 - 7.0 / 6.0 * l * s3 + 7.0 / 6.0 * h * c3)
    di = 0.5 * B * sci * (-l * c1 + h * s1 + c2 + 7.0 / 3.0 * l * c3 + 7.0 / 3.0 * h * s3)
    dL = (2 * B * k * (1.75 * l * s1 - 1.75 * h * c1)
          + 3 * B * sin2i * (-7.0 / 24.0 * h * c1 - 7.0 / 24.0 * l * s1 - 49.0 / 72.0 * h * c3 + 49.0 / 72.0 * l * s3 + 0.25 * s2)
          + B * cos2i * (3.5 * l * s1 - 2.5 * h * c1 - 0.5 * s2 + 7.0 / 6.0 * l * s3 + 7.0 / 6.0 * h * c3))
    return da, dh, dl, dlam, di, dL


def glonass_state_from_elements(lambda_rad, delta_i_rad, w_rad, ecc, delta_t_s, delta_t_dot, dt_pr_s):
    """ICD GLONASS 5.1 A.3.1.3 almanac algorithm, PZ-90 position (N,3) km and velocity (N,3) km/s.

    Parameters
    ----------
    lambda_rad, delta_i_rad, w_rad : float
        Almanac lambda_A, Delta i_A, omega_A in radians.
    ecc, delta_t_s, delta_t_dot : float
        epsilon_A, Delta T_A (s/rev), Delta T'_A (s/rev^2).
    dt_pr_s : array (N,)
        Time since the ascending-node epoch (``(N - N_A) 86400 + t_i - t_lambda_A``), s.
    """
    dt = np.atleast_1d(np.asarray(dt_pr_s, dtype=float))
    T_mean = GLO_T_NOMINAL_S + delta_t_s
    W = np.floor(dt / T_mean)
    inc = math.radians(GLO_I_NOMINAL_DEG) + delta_i_rad
    T_dr = T_mean + (2.0 * W + 1.0) * delta_t_dot
    n = 2.0 * math.pi / T_dr
    e, w_a = ecc, w_rad
    si2 = math.sin(inc) ** 2
    # step 5: osculating semi-major axis by iteration
    a = np.cbrt((T_dr / (2.0 * math.pi)) ** 2 * GLO_MU_KM3PS2)
    shape = (2.0 - 2.5 * si2) * (1.0 - e * e) ** 1.5 / (1.0 + e * math.cos(w_a)) ** 2 + (1.0 + e * math.cos(w_a)) ** 3 / (1.0 - e * e)
    for _ in range(20):
        p = a * (1.0 - e * e)
        T_osc = T_dr / (1.0 - 1.5 * GLO_J2 * (GLO_AE_KM / p) ** 2 * shape)
        a_new = np.cbrt((T_osc / (2.0 * math.pi)) ** 2 * GLO_MU_KM3PS2)
        done = np.max(np.abs(a_new - a)) < 1e-9
        a = a_new
        if done:
            break
    p = a * (1.0 - e * e)
    # step 6: secular node and perigee drift
    ci0 = math.cos(inc)
    lam = lambda_rad - (GLO_OMEGA_E_RADPS + 1.5 * GLO_J2 * n * (GLO_AE_KM / p) ** 2 * ci0) * dt
    w = w_a - 0.75 * GLO_J2 * n * (GLO_AE_KM / p) ** 2 * (1.0 - 5.0 * ci0**2) * dt
    # step 7-8: mean longitudes at the node epoch and at the epoch
    E0 = -2.0 * np.arctan(math.sqrt((1.0 - e) / (1.0 + e)) * np.tan(w / 2.0))
    L1 = w + E0 - e * np.sin(E0)
    L2 = L1 + n * (dt - T_mean * W - delta_t_dot * W**2)
    # step 9: short-period corrections
    h0 = e * np.sin(w)
    l0 = e * np.cos(w)
    B = 1.5 * GLO_J2 * (GLO_AE_KM / a) ** 2
    sci = math.sin(inc) * ci0
    c1 = _glo_corrections(B, si2, ci0**2, sci, ci0, h0, l0, L1)
    c2 = _glo_corrections(B, si2, ci0**2, sci, ci0, h0, l0, L2)
    a = a + a * (c2[0] - c1[0])
    h = h0 + c2[1] - c1[1]
    l = l0 + c2[2] - c1[2]
    lam = lam + c2[3] - c1[3]
    inc = inc + c2[4] - c1[4]
    L = L2 + c2[5] - c1[5]
    e = np.sqrt(h * h + l * l)
    w = np.arctan2(h, l)
    # step 10-12: Kepler, position
    E = L - w
    for _ in range(12):
        E = L - w + e * np.sin(E)
    nu = 2.0 * np.arctan(np.sqrt((1.0 + e) / (1.0 - e)) * np.tan(E / 2.0))
    u = nu + w
    p = a * (1.0 - e * e)
    r = p / (1.0 + e * np.cos(nu))
    cl, sl, cu, su, ci, si = np.cos(lam), np.sin(lam), np.cos(u), np.sin(u), np.cos(inc), np.sin(inc)
    x = r * (cl * cu - sl * su * ci)
    y = r * (sl * cu + cl * su * ci)
    z = r * su * si
    # step 13: velocity
    vr = np.sqrt(GLO_MU_KM3PS2 / p) * e * np.sin(nu)
    vu = np.sqrt(GLO_MU_KM3PS2 / p) * (1.0 + e * np.cos(nu))
    vx = vr * (cl * cu - sl * su * ci) - vu * (cl * su + sl * cu * ci) + GLO_OMEGA_E_RADPS * y
    vy = vr * (sl * cu + cl * su * ci) - vu * (sl * su - cl * cu * ci) - GLO_OMEGA_E_RADPS * x
    vz = vr * su * si + vu * cu * si
    return np.stack([x, y, z], -1), np.stack([vx, vy, vz], -1)


def glonass_state(rec: GlonassAlmanacRecord, t_gps_s):
    """GLONASS satellite PZ-90 position (N,3) m, velocity (N,3) m/s, clock (N,) s, clock rate (N,)."""
    t = np.atleast_1d(np.asarray(t_gps_s, dtype=float))
    pos_km, vel_kmps = glonass_state_from_elements(
        rec.lambda_rad, rec.delta_i_rad, rec.w_rad, rec.ecc, rec.delta_t_s, rec.delta_t_dot, t - rec.node_epoch_gps_s
    )
    # ICD: t_glonass = t_sv + tau_n, so the satellite clock offset t_sv - t_sys = -tau_n
    return pos_km * 1e3, vel_kmps * 1e3, np.full_like(t, -rec.tau_n_s), np.zeros_like(t)


def _datum_matrix(src: str, dst: str):
    """(rotation+scale matrix M, translation t) so that x_dst = t + M x_src."""
    if src == dst:
        return None
    h = earth.PZ90_11_TO_WGS84
    if src == "PZ90.11" and dst == "WGS84":
        return h.matrix(), np.asarray(h.t_m)
    Minv = np.linalg.inv(h.matrix())
    return Minv, -Minv @ np.asarray(h.t_m)


def satellite_state(system: str, rec, t_gps_s, datum: str = "WGS84"):
    """Position (N,3) m and velocity (N,3) m/s in ``datum`` ("WGS84" or "PZ90.11"), clock (N,) s, rate (N,)."""
    if system == GPS:
        pos, vel, clk, clk_dot = gps_state(rec, t_gps_s)
        native = "WGS84"
    elif system == GLONASS:
        pos, vel, clk, clk_dot = glonass_state(rec, t_gps_s)
        native = "PZ90.11"
    else:
        from oins.errors import ValidationError

        raise ValidationError("system", "'GPS' or 'GLONASS'", system)
    tr = _datum_matrix(native, datum)
    if tr is not None:
        M, t = tr
        pos = pos @ M.T + t
        vel = vel @ M.T
    return pos, vel, clk, clk_dot
