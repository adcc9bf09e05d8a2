"""Waypoint trajectory generator: the truth of a flight and its ideal IMU outputs.

The aircraft flies at constant speed ``V`` along geodesics between waypoints
(GeographicLib lines), with coordinated fly-by turns (bank limited to ``max_bank``,
roll rate limited to ``max_roll_rate``) and climbs/descents (flight-path angle limited to
``max_pitch``, pitch rate limited). No wind: heading = track, pitch = flight-path angle,
no sideslip, no angle of attack.

Kinematics (n = ENU, see the ``oins`` package docstring), state
``(lat, lon, h, psi, theta, gamma)``::

    v_n   = V [cos(theta) sin(psi), cos(theta) cos(psi), sin(theta)]
    lat'  = v_N / (M + h)          lon' = v_E / ((N + h) cos(lat))       h' = v_U
    psi'  = v_E tan(lat) / (N + h) + g tan(gamma) / (V cos(theta))
    theta' = q (pitch-rate command)   gamma' = p (roll-rate command)

The first term of ``psi'`` is the heading change of a geodesic (Clairaut), so zero bank
flies a geodesic; the second is the coordinated turn (``g`` the normal gravity at the
aircraft). The guidance picks, at each tick of ``guidance_rate_hz`` (hold ``H``), the
roll and pitch rates to reach one hold later; over the hold the rate blends from its
value at the tick to that target by a smoothstep, ``r(u) = r0 + (r1 - r0)(3u^2 - 2u^3)``
with ``u`` the fraction of the hold, so the rates are continuous with a continuous slope
(C1; the slope is zero at the ticks) and the angles are their closed-form integrals (a
quartic in time within a hold). A rate moves by at most its limit per ``_RATE_RISE_S``
(roll acceleration <= 10 deg/s^2 with the 5 deg/s default), and the targets keep the
bank and pitch within their limits at every instant (:func:`_limit_rate`). Stepped rate
commands (held constant between ticks, as before) met the strapdown's two-sample coning
and sculling corrections at every tick: an ideal IMU's free-inertial round trip left
1.5 cm through the demo's turn and 13.5 cm through seed-male's first; with the blend the
round trip stays below a millimetre through a turn. The position, heading and the rest
are integrated by RK4 at the scenario step. The ideal IMU outputs follow from the state
and its exact derivatives (seed eq 51-58, re-derived; the seed's angle conventions are
not used)::

    f_n        = dv_n/dt + (2 omega_ie_n + omega_en_n) x v_n - g_n,   g_n = [0, 0, -g(lat, h)]
    f_ib_b     = C_nb^T f_n
    omega_ib_b = omega_nb_b + C_nb^T (omega_ie_n + omega_en_n)

with ``g`` the Somigliana normal gravity (with height) of the route's ellipsoid.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, fields
from typing import Callable

import numpy as np
from geographiclib.geodesic import Geodesic

from oins import earth
from oins.errors import ValidationError
from oins.rotations import C_nb_from_euler

log = logging.getLogger(__name__)

DEG = math.pi / 180.0

#: Column names of the truth table written by ``oins trajectory`` / ``oins fly``.
TRUTH_COLUMNS = (
    "t_s", "lat_deg", "lon_deg", "h_m", "v_e_mps", "v_n_mps", "v_u_mps",
    "roll_deg", "pitch_deg", "heading_deg",
    "f_b_x_mps2", "f_b_y_mps2", "f_b_z_mps2",
    "omega_ib_b_x_radps", "omega_ib_b_y_radps", "omega_ib_b_z_radps",
    "leg",
)

# Guidance gains (documented, not tuned per scenario).
_HEADING_GAIN_PER_S = 0.15  # commanded turn rate per rad of heading error
_ROLL_GAIN_PER_S = 1.5  # commanded roll rate per rad of bank error
_PITCH_GAIN_PER_S = 1.0  # commanded pitch rate per rad of flight-path error
_XTRACK_L1_M = 2000.0  # cross-track capture distance
_XTRACK_MAX_RAD = 30.0 * DEG
_VERTICAL_MARGIN_M = 3000.0  # reach a waypoint's height this far before it
_RATE_RISE_S = 0.5  # a roll or pitch rate moves by at most its limit in this time (roll accel 10 deg/s^2)


@dataclass(frozen=True)
class RouteSpec:
    """Route parameters in SI units (built from the scenario's ``[route]``)."""

    waypoints_rad_m: tuple[tuple[float, float, float], ...]  # (lat_rad, lon_rad, h_m)
    speed_mps: float
    max_bank_rad: float
    max_roll_rate_radps: float
    max_pitch_rad: float
    max_pitch_rate_radps: float
    time_step_s: float
    ellipsoid: earth.Ellipsoid
    guidance_rate_hz: float = 10.0
    duration_s: float | None = None  #: the flight stops here (``[route] duration_s``); None = at the last waypoint


@dataclass
class Trajectory:
    """Truth of a flight, sampled at ``t_s``.

    Attributes
    ----------
    t_s : (N,) s since scenario start
    lat_rad, lon_rad, h_m : (N,) geodetic position on ``ellipsoid``
    v_n_mps : (N, 3) ENU velocity
    roll_rad, pitch_rad, heading_rad : (N,) Euler angles (oins convention)
    f_ib_b_mps2 : (N, 3) ideal specific force in body axes
    omega_ib_b_radps : (N, 3) ideal angular rate in body axes (includes Earth and transport rates)
    leg : (N,) index of the leg being flown (0 = first leg)
    """

    t_s: np.ndarray
    lat_rad: np.ndarray
    lon_rad: np.ndarray
    h_m: np.ndarray
    v_n_mps: np.ndarray
    roll_rad: np.ndarray
    pitch_rad: np.ndarray
    heading_rad: np.ndarray
    f_ib_b_mps2: np.ndarray
    omega_ib_b_radps: np.ndarray
    leg: np.ndarray
    ellipsoid: earth.Ellipsoid

    def __len__(self) -> int:
        return len(self.t_s)

    @property
    def C_nb(self) -> np.ndarray:
        """(N, 3, 3) body-to-ENU DCMs."""
        return C_nb_from_euler(self.roll_rad, self.pitch_rad, self.heading_rad)

    def distance_m(self) -> float:
        """Flown distance along the path (3-D, trapezoidal integral of speed), m."""
        speed = np.linalg.norm(self.v_n_mps, axis=1)
        return float(np.sum(0.5 * (speed[1:] + speed[:-1]) * np.diff(self.t_s)))

    def table(self, every: int = 1) -> np.ndarray:
        """Rows of :data:`TRUTH_COLUMNS`, degrees where the column says so; every ``every``-th sample."""
        s = slice(None, None, every)
        return np.column_stack(
            [
                self.t_s[s], np.degrees(self.lat_rad[s]), np.degrees(self.lon_rad[s]), self.h_m[s],
                self.v_n_mps[s], np.degrees(self.roll_rad[s]), np.degrees(self.pitch_rad[s]),
                np.degrees(self.heading_rad[s]), self.f_ib_b_mps2[s], self.omega_ib_b_radps[s], self.leg[s],
            ]
        )

    def slice(self, start: int | None, stop: int | None, step: int | None = None, copy: bool = False) -> "Trajectory":
        """Samples ``start:stop:step`` as a new trajectory (views of these arrays, or with
        ``copy`` arrays of its own, so that this one's memory can be freed)."""
        if copy:
            v = self.slice(start, stop, step)
            return Trajectory(*(np.array(getattr(v, f.name)) for f in fields(v) if f.name != "ellipsoid"), v.ellipsoid)
        s = slice(start, stop, step)
        return Trajectory(
            self.t_s[s], self.lat_rad[s], self.lon_rad[s], self.h_m[s], self.v_n_mps[s], self.roll_rad[s],
            self.pitch_rad[s], self.heading_rad[s], self.f_ib_b_mps2[s], self.omega_ib_b_radps[s], self.leg[s],
            self.ellipsoid,
        )


def output_stride(rate_hz: float, time_step_s: float, name: str = "rate") -> int:
    """Every how many steps a ``rate_hz`` output samples the truth; the rate must divide the
    step rate ``1 / time_step_s`` (a 3 Hz table from a 100 Hz truth would really be 3.03 Hz)."""
    steps = 1.0 / (rate_hz * time_step_s)
    k = int(round(steps))
    if k < 1 or abs(steps - k) > 1e-6 * k:
        step_hz = 1.0 / time_step_s
        raise ValidationError(name, f"the truth rate {step_hz:g} Hz divided by an integer (e.g. {step_hz:g}, "
                                    f"{step_hz / 10:g}, {step_hz / 100:g} Hz)", rate_hz)
    return k


def _geodesic(ell: earth.Ellipsoid) -> Geodesic:
    return Geodesic(ell.a_m, ell.f)


class _Leg:
    """A geodesic leg between two waypoints, with the fly-by lead distance at its end."""

    def __init__(self, geod: Geodesic, a, b):
        self.h_start_m = a[2]
        self.h_end_m = b[2]
        self.line = geod.InverseLine(math.degrees(a[0]), math.degrees(a[1]), math.degrees(b[0]), math.degrees(b[1]))
        self.length_m = self.line.s13
        self.azi_end_deg = self.line.Position(self.length_m, Geodesic.AZIMUTH)["azi2"]
        self.azi_start_deg = self.line.azi1
        self.lead_m = 0.0  # set by the route for interior waypoints
        self.turn_rad = 0.0


def fly_by_geometry(course_change_rad: float, speed_mps: float, max_bank_rad: float, max_roll_rate_radps: float, g: float):
    """Turn radius, lead distance and ideal miss distance of a fly-by turn.

    Returns ``(radius_m, lead_m, miss_m)``: the steady-turn radius ``V^2/(g tan(bank))``,
    the distance before the waypoint at which the turn starts (tangent length plus half
    the roll-in distance), and the closest approach of the ideal circular turn to the
    waypoint, ``R (1/cos(dchi/2) - 1)``.
    """
    radius = speed_mps**2 / (g * math.tan(max_bank_rad))
    half = 0.5 * abs(course_change_rad)
    roll_in_s = max_bank_rad / max_roll_rate_radps
    lead = radius * math.tan(half) + 0.5 * speed_mps * roll_in_s * min(1.0, abs(course_change_rad) / (10 * DEG))
    miss = radius * (1.0 / math.cos(half) - 1.0)
    return radius, lead, miss


def _wrap_pi(x: float) -> float:
    return (x + math.pi) % (2.0 * math.pi) - math.pi


def _blend_rate(r0: float, r1: float, u: float) -> float:
    """Rate at the fraction ``u`` (0..1) of a guidance hold: the smoothstep
    ``r0 + (r1 - r0) (3 u^2 - 2 u^3)`` (continuous, with zero slope at both ends)."""
    return r0 + (r1 - r0) * u * u * (3.0 - 2.0 * u)


def _blend_angle(r0: float, r1: float, u: float) -> float:
    """Integral of :func:`_blend_rate` from 0 to ``u``, in units of the hold (multiply by H)."""
    return r0 * u + (r1 - r0) * u * u * u * (1.0 - 0.5 * u)


def _limit_rate(rate_cmd: float, angle: float, rate_now: float, max_angle: float, max_rate: float,
                hold: float) -> float:
    """The rate to reach at the end of the next hold: ``rate_cmd`` moved by at most
    ``max_rate H / _RATE_RISE_S`` from ``rate_now``, then limited so that ``|angle|`` stays
    within ``max_angle`` (the angle limit wins over the rise limit).

    Over the hold the rate blends from ``rate_now`` to the result ``r``; the angle at its end
    is ``angle + H (rate_now + r) / 2``. Keeping ``angle_end + H max(r, 0) <= max_angle`` (and
    the mirror image) at every tick bounds the angle inside this hold and the next one
    whatever rate the next tick picks (between two ticks the rate is monotone, so the angle
    can only peak inside a hold whose end rate has the other sign, and then by less than
    ``H rate_now``). ``r = 0`` always satisfies it, so the bounds never cross.
    """
    step = max_rate * hold / _RATE_RISE_S
    rate_cmd = max(rate_now - step, min(rate_now + step, rate_cmd))
    base = angle + 0.5 * hold * rate_now
    hi = max(0.0, (max_angle - base) / (1.5 * hold))
    lo = min(0.0, (-max_angle - base) / (1.5 * hold))
    return max(lo, min(hi, rate_cmd))


def build_legs(spec: RouteSpec) -> list[_Leg]:
    """Geodesic legs of the route, with fly-by lead distances at interior waypoints."""
    geod = _geodesic(spec.ellipsoid)
    wps = spec.waypoints_rad_m
    legs = [_Leg(geod, wps[i], wps[i + 1]) for i in range(len(wps) - 1)]
    g = float(earth.gravity_somigliana(wps[0][0], wps[0][2], spec.ellipsoid))
    for i in range(len(legs) - 1):
        dchi = _wrap_pi(math.radians(legs[i + 1].azi_start_deg - legs[i].azi_end_deg))
        _, lead, _ = fly_by_geometry(dchi, spec.speed_mps, spec.max_bank_rad, spec.max_roll_rate_radps, g)
        legs[i].lead_m = min(lead, 0.45 * legs[i].length_m, 0.45 * legs[i + 1].length_m)
        legs[i].turn_rad = dchi
        if legs[i].lead_m < lead:
            log.warning("waypoint %d: a %.0f deg turn needs %.0f m of lead before the waypoint but the legs "
                        "allow %.0f m; the turn starts late and overshoots the next leg (no fly-over/"
                        "teardrop turns yet)", i + 1, math.degrees(abs(dchi)), lead, legs[i].lead_m)
    return legs


def generate(
    spec: RouteSpec,
    duration_s: float | None = None,
    progress: Callable[[float], None] | None = None,
    oversample: int = 1,
) -> Trajectory:
    """Fly the route and return its truth.

    Parameters
    ----------
    spec : RouteSpec
    duration_s : float, optional
        Stop after this many seconds (default: at the last waypoint), capped by ``spec.duration_s``.
    progress : callable, optional
        Called with the fraction of the route done (0..1) now and then.
    oversample : int, optional
        Integrate and sample at ``spec.time_step_s / oversample`` (default 1: the scenario
        step). Guidance still runs at the same instants (every ``oversample`` times more
        sub-steps), so the rate profiles are the same functions of time and
        ``traj.t_s[::oversample]`` are the scenario-step instants. Used by the IMU model to
        integrate rates inside a step (:mod:`oins.sensors.imu`).
    """
    ell = spec.ellipsoid
    a, e2 = ell.a_m, ell.e2
    if not (isinstance(oversample, int) and oversample >= 1):
        raise ValidationError("oversample", "an integer >= 1", oversample)
    dt = spec.time_step_s / oversample
    V = spec.speed_mps
    legs = build_legs(spec)
    total_len = sum(leg.length_m for leg in legs)
    if duration_s is not None and not (math.isfinite(duration_s) and duration_s > 0):
        raise ValidationError("duration_s", "a finite number > 0", duration_s)
    if spec.duration_s is not None:
        duration_s = spec.duration_s if duration_s is None else min(duration_s, spec.duration_s)
    t_max = duration_s if duration_s is not None else 10.0 * total_len / V + 3600.0
    n_max = (int(math.floor(t_max / spec.time_step_s + 1e-9))) * oversample + 1
    guidance_every = max(1, int(round(1.0 / (spec.guidance_rate_hz * spec.time_step_s)))) * oversample

    lat, lon, h = spec.waypoints_rad_m[0]
    psi = math.radians(legs[0].azi_start_deg)
    theta = 0.0
    gam = 0.0
    gscale = float(earth.gravity_somigliana(lat, h, ell))  # the guidance's gravity (held per tick)
    hold = guidance_every * dt  # guidance interval H, s
    # the blend of a hold at the sub-step starts, mid-points and ends: s(u) and H * (u, S(u))
    u_start = [m / guidance_every for m in range(guidance_every)]
    u_mid = [(m + 0.5) / guidance_every for m in range(guidance_every)]
    u_end = [(m + 1) / guidance_every for m in range(guidance_every)]
    blend_start = [_blend_rate(0.0, 1.0, u) for u in u_start]
    lin_mid, blend_mid = [hold * u for u in u_mid], [hold * _blend_angle(0.0, 1.0, u) for u in u_mid]
    lin_end, blend_end = [hold * u for u in u_end], [hold * _blend_angle(0.0, 1.0, u) for u in u_end]
    # Somigliana normal gravity with height (earth.gravity_somigliana, inlined for the scalar loop)
    g_k = (ell.b_m * ell.gamma_p_mps2) / (a * ell.gamma_e_mps2) - 1.0
    g_m = ell.omega_ie_radps**2 * a * a * ell.b_m / ell.gm_m3ps2
    g_c1, g_c2, g_c3 = 2.0 / a * (1.0 + ell.f + g_m), 2.0 / a * 2.0 * ell.f, 3.0 / (a * a)

    def deriv(lat, h, psi, theta, gam):
        sl = math.sin(lat)
        s2 = sl * sl
        w = math.sqrt(1.0 - e2 * s2)
        n_r = a / w + h
        m_r = a * (1.0 - e2) / (w * w * w) + h
        g = ell.gamma_e_mps2 * (1.0 + g_k * s2) / w * (1.0 - (g_c1 - g_c2 * s2) * h + g_c3 * h * h)
        vh = V * math.cos(theta)
        ve = vh * math.sin(psi)
        vn = vh * math.cos(psi)
        dpsi = ve * math.tan(lat) / n_r + g * math.tan(gam) / vh
        return vn / m_r, ve / (n_r * math.cos(lat)), V * math.sin(theta), dpsi

    cols = {k: [] for k in ("lat", "lon", "h", "psi", "theta", "gam", "p", "q", "leg")}
    k_leg = 0
    s_along = 0.0
    # roll (p) and pitch (q) rates: from (p0, q0) at the last guidance tick to (p1, q1) one
    # hold later (smoothstep, _blend_rate); theta0, gam0 are the angles at that tick
    p0 = p1 = q0 = q1 = 0.0
    theta0, gam0 = theta, gam
    finished = False
    n = 0
    last_report = 0.0
    done_before = 0.0
    while n < n_max:
        m = n % guidance_every
        if m == 0:
            leg = legs[k_leg]
            # closest point on the leg's geodesic (two Gauss-Newton steps in the local plane)
            for _ in range(2):
                pos = leg.line.Position(s_along, Geodesic.LATITUDE | Geodesic.LONGITUDE | Geodesic.AZIMUTH)
                latl = math.radians(pos["lat2"])
                sl = math.sin(latl)
                w = math.sqrt(1.0 - e2 * sl * sl)
                dn = (lat - latl) * (a * (1.0 - e2) / w**3 + h)
                de = _wrap_pi(lon - math.radians(pos["lon2"])) * (a / w + h) * math.cos(latl)
                az = math.radians(pos["azi2"])
                s_along += dn * math.cos(az) + de * math.sin(az)
            xtrack = de * math.cos(az) - dn * math.sin(az)  # + right of track
            remaining = leg.length_m - s_along
            if k_leg < len(legs) - 1 and remaining <= leg.lead_m:
                done_before += s_along
                k_leg += 1
                leg = legs[k_leg]
                s_along = 0.0
                continue  # recompute the closest point on the new leg
            if k_leg == len(legs) - 1 and remaining <= 0.0:
                finished = True
            # lateral: heading to fly, turn-rate command, bank command, roll rate
            psi_des = az - max(-_XTRACK_MAX_RAD, min(_XTRACK_MAX_RAD, math.atan(xtrack / _XTRACK_L1_M)))
            vh = V * math.cos(theta)
            r_cmd = _HEADING_GAIN_PER_S * _wrap_pi(psi_des - psi)
            bank_cmd = max(-spec.max_bank_rad, min(spec.max_bank_rad, math.atan(vh * r_cmd / gscale)))
            p_cmd = max(-spec.max_roll_rate_radps, min(spec.max_roll_rate_radps, _ROLL_GAIN_PER_S * (bank_cmd - gam)))
            # vertical: constant gradient to reach the next waypoint's height 3 km before it,
            # then hold it (gradient dh / 1 km, a time constant of about 1000 m / V)
            dh = leg.h_end_m - h
            run = max(remaining - _VERTICAL_MARGIN_M, 1000.0)
            theta_cmd = max(-spec.max_pitch_rad, min(spec.max_pitch_rad, math.atan2(dh, run)))
            if abs(dh) < 0.5 and abs(theta) < 1e-9:
                theta_cmd = theta
            q_cmd = max(-spec.max_pitch_rate_radps, min(spec.max_pitch_rate_radps, _PITCH_GAIN_PER_S * (theta_cmd - theta)))
            p0, p1 = p1, _limit_rate(p_cmd, gam, p1, spec.max_bank_rad, spec.max_roll_rate_radps, hold)
            q0, q1 = q1, _limit_rate(q_cmd, theta, q1, spec.max_pitch_rad, spec.max_pitch_rate_radps, hold)
            theta0, gam0 = theta, gam
            gscale = float(earth.gravity_somigliana(lat, h, ell))
            if progress is not None:
                frac = min(1.0, (done_before + s_along) / total_len)
                if duration_s is not None:
                    frac = max(frac, n / n_max)
                if frac - last_report >= 0.01:
                    progress(frac)
                    last_report = frac
        cols["lat"].append(lat)
        cols["lon"].append(lon)
        cols["h"].append(h)
        cols["psi"].append(psi)
        cols["theta"].append(theta)
        cols["gam"].append(gam)
        cols["p"].append(p0 + (p1 - p0) * blend_start[m])
        cols["q"].append(q0 + (q1 - q0) * blend_start[m])
        cols["leg"].append(k_leg)
        n += 1
        if finished or n >= n_max:
            break
        # RK4 step; theta and gamma are the closed-form integrals of the blended rates
        th2 = theta0 + q0 * lin_mid[m] + (q1 - q0) * blend_mid[m]
        ga2 = gam0 + p0 * lin_mid[m] + (p1 - p0) * blend_mid[m]
        th4 = theta0 + q0 * lin_end[m] + (q1 - q0) * blend_end[m]
        ga4 = gam0 + p0 * lin_end[m] + (p1 - p0) * blend_end[m]
        k1 = deriv(lat, h, psi, theta, gam)
        k2 = deriv(lat + 0.5 * dt * k1[0], h + 0.5 * dt * k1[2], psi + 0.5 * dt * k1[3], th2, ga2)
        k3 = deriv(lat + 0.5 * dt * k2[0], h + 0.5 * dt * k2[2], psi + 0.5 * dt * k2[3], th2, ga2)
        k4 = deriv(lat + dt * k3[0], h + dt * k3[2], psi + dt * k3[3], th4, ga4)
        lat += dt / 6.0 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        lon += dt / 6.0 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        h += dt / 6.0 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
        psi += dt / 6.0 * (k1[3] + 2 * k2[3] + 2 * k3[3] + k4[3])
        theta, gam = th4, ga4
    if progress is not None:
        progress(1.0)
    arr = {k: np.asarray(v) for k, v in cols.items()}
    t_s = np.arange(len(arr["lat"])) * dt
    lon_w = (arr["lon"] + np.pi) % (2 * np.pi) - np.pi
    return _kinematics(spec, t_s, arr["lat"], lon_w, arr["h"], arr["psi"], arr["theta"], arr["gam"], arr["p"], arr["q"], arr["leg"])


def omega_nb_b_from_euler_rates(roll_rad, pitch_rad, roll_rate_radps, pitch_rate_radps, heading_rate_radps):
    """Body rate relative to ENU, (N, 3) rad/s in body axes, from the Euler angles and their rates.

    With ``C_nb = Rz(-psi) Rx(theta) Ry(gamma)``:
    ``omega_nb_b = Ry(gamma)^T (Rx(theta)^T [0, 0, -psi'] + [theta', 0, 0]) + [0, gamma', 0]``.
    Arrays (N,) in rad and rad/s.
    """
    gam, dpsi, q, p = roll_rad, heading_rate_radps, pitch_rate_radps, roll_rate_radps
    ct, st = np.cos(pitch_rad), np.sin(pitch_rad)
    cg, sg = np.cos(gam), np.sin(gam)
    a_vec = np.column_stack([np.zeros_like(dpsi), -st * dpsi, -ct * dpsi])  # Rx(theta)^T @ [0,0,-dpsi]
    a_vec[:, 0] += q
    # Ry(gamma)^T @ a: Ry = [[cg,0,sg],[0,1,0],[-sg,0,cg]]
    return np.column_stack([cg * a_vec[:, 0] - sg * a_vec[:, 2], a_vec[:, 1] + p, sg * a_vec[:, 0] + cg * a_vec[:, 2]])


def _kinematics(spec: RouteSpec, t_s, lat, lon, h, psi, theta, gam, p, q, leg) -> Trajectory:
    """Velocity, specific force and angular rate from the state and its derivatives."""
    ell = spec.ellipsoid
    V = spec.speed_mps
    m_m, n_m = earth.radii_of_curvature(lat, ell)
    g = earth.gravity_somigliana(lat, h, ell)
    ct, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(psi), np.sin(psi)
    vh = V * ct
    v_n = np.column_stack([vh * sp, vh * cp, V * st])
    dpsi = v_n[:, 0] * np.tan(lat) / (n_m + h) + g * np.tan(gam) / vh
    dv_n = np.column_stack(
        [V * (-st * q * sp + ct * cp * dpsi), V * (-st * q * cp - ct * sp * dpsi), V * ct * q]
    )
    w_ie = earth.omega_ie_n(lat, ell)
    w_en = earth.omega_en_n(lat, h, v_n, ell)
    g_n = np.column_stack([np.zeros_like(g), np.zeros_like(g), -g])
    f_n = dv_n + np.cross(2.0 * w_ie + w_en, v_n) - g_n
    C_nb = C_nb_from_euler(gam, theta, psi)
    f_b = np.einsum("kji,kj->ki", C_nb, f_n)
    w_nb_b = omega_nb_b_from_euler_rates(gam, theta, p, q, dpsi)
    w_in_b = np.einsum("kji,kj->ki", C_nb, w_ie + w_en)
    return Trajectory(
        t_s=t_s, lat_rad=lat, lon_rad=lon, h_m=h, v_n_mps=v_n, roll_rad=gam, pitch_rad=theta,
        heading_rad=np.mod(psi, 2 * np.pi), f_ib_b_mps2=f_b, omega_ib_b_radps=w_nb_b + w_in_b,
        leg=leg.astype(float), ellipsoid=ell,
    )
