"""A recorded flight (flight test, another tool) as the truth of a run: ``oins fly --trajectory``.

The file is a CSV with a header row: time, latitude, longitude, height, roll, pitch and
heading, in any order, at any (irregular) rate, with noise and gaps. Columns are found by
name (:data:`ALIASES`, case-insensitive) with the unit from a suffix or bracket
(``lat_deg``, ``lat [rad]``, ``h(ft)``; default: s, deg, m), or named explicitly
(``--trajectory-columns t=GPS_TIME:s,lat=Lat,...``). Rows with an empty or non-finite
value are dropped (gaps); time must increase.

Each channel is smoothed by a quintic smoothing spline (FITPACK through
``scipy.interpolate.UnivariateSpline``, residual = the channel's noise estimated from the
data, :func:`smoothing_spline`): position in one local ENU frame at the first sample (exact
ECEF conversion both ways), roll, pitch and unwrapped heading. The
truth the simulators need follows from the splines and their derivatives::

    v_e = C_e0 p'(t)            a_e = C_e0 p''(t)            (ECEF, m/s, m/s^2)
    f_e = a_e + 2 omega_ie x v_e - g_e,     g_e = C_en [0, 0, -g(lat, h)]   (normal gravity)
    f_ib_b = C_nb^T C_ne f_e
    omega_ib_b = omega_nb_b(roll, pitch, rates) + C_nb^T (omega_ie_n + omega_en_n)

(the same physics as the waypoint generator, :mod:`oins.scenarios.trajectory`, in the ECEF
form). The scenario's ``[route]`` still gives the ellipsoid, the time step and the start
time; its waypoints are not flown.
"""

from __future__ import annotations

import csv
import logging
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from oins import earth
from oins.errors import DataFormatError, InputError, ValidationError
from oins.rotations import C_nb_from_euler

log = logging.getLogger(__name__)

KEYS = ("t", "lat", "lon", "h", "roll", "pitch", "heading")
#: Column names recognised for each quantity (lower case, unit suffix removed).
ALIASES = {
    "t": ("t", "time", "timestamp", "gps_time", "gpstime", "utc_time", "sec", "seconds"),
    "lat": ("lat", "latitude", "phi_geodetic"),
    "lon": ("lon", "long", "lng", "longitude"),
    "h": ("h", "height", "alt", "altitude", "ellipsoid_height", "h_ell", "height_ellipsoid"),
    "roll": ("roll", "bank", "phi"),
    "pitch": ("pitch", "theta", "elevation"),
    "heading": ("heading", "yaw", "psi", "true_heading", "hdg"),
}
#: Units (to SI) by quantity kind.
UNITS = {
    "time": {"s": 1.0, "sec": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9, "min": 60.0, "h": 3600.0},
    "angle": {"deg": math.pi / 180.0, "rad": 1.0},
    "length": {"m": 1.0, "km": 1000.0, "ft": 0.3048},
}
_KIND = {"t": "time", "lat": "angle", "lon": "angle", "h": "length", "roll": "angle", "pitch": "angle",
         "heading": "angle"}
_DEFAULT_UNIT = {"time": "s", "angle": "deg", "length": "m"}
#: Fewest samples a recorded trajectory may have.
MIN_SAMPLES = 8


def _split_unit(name: str) -> tuple[str, str | None]:
    """``"Lat [deg]"`` / ``"lat(deg)"`` / ``"lat_deg"`` -> ``("lat", "deg")``; no unit -> None."""
    n = name.strip().lower()
    m = re.fullmatch(r"(.*?)\s*[\[(]\s*([a-z]+)\s*[\])]", n)
    if m:
        return m.group(1).strip(), m.group(2)
    for units in UNITS.values():
        for u in units:
            if n.endswith("_" + u) and len(n) > len(u) + 1:
                return n[: -len(u) - 1], u
    return n, None


def parse_columns_option(text: str | None) -> dict[str, tuple[str, str | None]]:
    """``"t=GPS_TIME:s,lat=Lat"`` -> ``{"t": ("GPS_TIME", "s"), "lat": ("Lat", None)}``."""
    out: dict[str, tuple[str, str | None]] = {}
    if not text:
        return out
    for part in text.split(","):
        if not part.strip():
            continue
        key, sep, rest = part.partition("=")
        key = key.strip().lower()
        if not sep or key not in KEYS or not rest.strip():
            raise ValidationError("--trajectory-columns", f"KEY=COLUMN[:UNIT],... with KEY in {', '.join(KEYS)}", part)
        name, _, unit = rest.partition(":")
        out[key] = (name.strip(), unit.strip().lower() or None)
    return out


def _unit_factor(path, key: str, unit: str | None) -> float:
    kind = _KIND[key]
    unit = unit or _DEFAULT_UNIT[kind]
    if unit not in UNITS[kind]:
        raise DataFormatError(path, 1, f"column for '{key}': unknown {kind} unit {unit!r} "
                                       f"(expected one of {', '.join(UNITS[kind])})")
    return UNITS[kind][unit]


@dataclass
class FlightSamples:
    """Recorded samples in SI: ``t_s`` (N,) s from the first sample; ``lat_rad``, ``lon_rad``, ``h_m``,
    ``roll_rad``, ``pitch_rad``, ``heading_rad`` (N,); ``source`` the file; ``dropped`` rows left out."""

    t_s: np.ndarray
    lat_rad: np.ndarray
    lon_rad: np.ndarray
    h_m: np.ndarray
    roll_rad: np.ndarray
    pitch_rad: np.ndarray
    heading_rad: np.ndarray
    source: str
    dropped: int = 0


def read_flight_csv(path: str | Path, columns: dict[str, tuple[str, str | None]] | str | None = None) -> FlightSamples:
    """Read a recorded flight CSV (module docstring). Raises :class:`DataFormatError` naming the
    file, line or column for anything unusable, before any work is done."""
    path = Path(path)
    if isinstance(columns, str) or columns is None:
        columns = parse_columns_option(columns)
    try:
        with open(path, encoding="utf-8", newline="") as fh:
            rows = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read the trajectory file: {exc}") from None
    rows = [r for r in rows if r and not (len(r) == 1 and not r[0].strip()) and not r[0].lstrip().startswith("#")]
    if not rows:
        raise DataFormatError(path, None, "empty file (expected a header row and samples)")
    header = [h.strip() for h in rows[0]]
    found: dict[str, tuple[int, float]] = {}
    lowered = [h.lower() for h in header]
    for key in KEYS:
        if key in columns:
            name, unit = columns[key]
            if name.lower() not in lowered:
                raise DataFormatError(path, 1, f"no column {name!r} (given for '{key}'); header: {', '.join(header)}")
            j = lowered.index(name.lower())
            base, suffix_unit = _split_unit(header[j])
            found[key] = (j, _unit_factor(path, key, unit or suffix_unit))
            continue
        for j, h in enumerate(header):
            base, unit = _split_unit(h)
            if base in ALIASES[key] or h.lower() in ALIASES[key]:
                if key in found:
                    raise DataFormatError(path, 1, f"two columns for '{key}' ({header[found[key][0]]!r}, {h!r}); "
                                                   "name one with --trajectory-columns")
                found[key] = (j, _unit_factor(path, key, unit))
    missing = [k for k in KEYS if k not in found]
    if missing:
        raise DataFormatError(path, 1, f"no column for {', '.join(missing)} (header: {', '.join(header)}); "
                                       "name them in the header (e.g. t_s, lat_deg, lon_deg, h_m, roll_deg, "
                                       "pitch_deg, heading_deg) or with --trajectory-columns")
    vals = np.full((len(rows) - 1, len(KEYS)), np.nan)
    for i, r in enumerate(rows[1:]):
        for k, key in enumerate(KEYS):
            j, _ = found[key]
            cell = r[j].strip() if j < len(r) else ""
            if cell == "":
                continue
            try:
                vals[i, k] = float(cell)
            except ValueError:
                raise DataFormatError(path, i + 2, f"column {header[j]!r}: not a number: {cell!r}") from None
    ok = np.all(np.isfinite(vals), axis=1)
    dropped = int(np.sum(~ok))
    line_of = np.nonzero(ok)[0] + 2
    vals = vals[ok] * np.array([found[k][1] for k in KEYS])
    if len(vals) < MIN_SAMPLES:
        raise DataFormatError(path, None, f"{len(vals)} complete samples, expected at least {MIN_SAMPLES}")
    dt = np.diff(vals[:, 0])
    if np.any(dt <= 0):
        i = int(np.argmax(dt <= 0))
        raise DataFormatError(path, int(line_of[i + 1]), "time does not increase")
    lat, lon = vals[:, 1], vals[:, 2]
    if np.any(np.abs(lat) > math.radians(85.0)):
        i = int(np.argmax(np.abs(lat) > math.radians(85.0)))
        raise DataFormatError(path, int(line_of[i]), "latitude beyond +-85 deg (or not in the stated unit)")
    if np.any(np.abs(lon) > math.pi + 1e-9):
        i = int(np.argmax(np.abs(lon) > math.pi + 1e-9))
        raise DataFormatError(path, int(line_of[i]), "longitude beyond +-180 deg (or not in the stated unit)")
    if dropped:
        log.warning("%s: %d row(s) with empty or non-finite values left out (gaps)", path, dropped)
    return FlightSamples(vals[:, 0] - vals[0, 0], lat, lon, vals[:, 3], vals[:, 4], vals[:, 5], vals[:, 6], str(path),
                         dropped)


#: Degree of the smoothing splines (quintic: acceleration and angular rate are smooth).
SPLINE_DEGREE = 5
#: Order of the coefficient differences penalised (3: the jerk; the limit of heavy smoothing is a parabola).
PENALTY_ORDER = 3


def noise_sigma(t_s: np.ndarray, y: np.ndarray) -> float:
    """Robust estimate of the white noise on samples ``y`` (N,) at times ``t_s`` (N,), same unit.

    Each interior sample minus the straight line through its neighbours is, for a signal smooth
    at the sampling scale, noise only: ``r_i = y_i - (b y_{i-1} + a y_{i+1})`` with
    ``a = (t_i - t_{i-1}) / (t_{i+1} - t_{i-1})``, ``b = 1 - a``, ``Var r_i = sigma^2 (1 + a^2 + b^2)``.
    The median absolute value (times 1.4826) ignores the few samples at manoeuvre corners and gaps.
    """
    t, y = np.asarray(t_s, float), np.asarray(y, float)
    if len(t) < 3:
        return 0.0
    a = (t[1:-1] - t[:-2]) / (t[2:] - t[:-2])
    b = 1.0 - a
    r = (y[1:-1] - (b * y[:-2] + a * y[2:])) / np.sqrt(1.0 + a * a + b * b)
    return float(1.4826 * np.median(np.abs(r)))


def smoothing_spline(t_s: np.ndarray, y: np.ndarray, sigma: float | None = None):
    """A penalised B-spline (P-spline, Eilers & Marx 1996) through noisy samples.

    Degree :data:`SPLINE_DEGREE` on equally spaced knots at the median sample spacing; the
    coefficients minimise ``|y - B c|^2 + lam |D c|^2`` (``D``: differences of order
    :data:`PENALTY_ORDER`), ``lam`` chosen so that the residual RMS equals the noise ``sigma``
    (:func:`noise_sigma` by default; Reinsch's criterion). Gaps are bridged by the penalty.
    Every solve is banded, O(N). Returns a :class:`scipy.interpolate.BSpline`.
    """
    from scipy.interpolate import BSpline
    from scipy.linalg import solveh_banded
    from scipy import sparse

    t, y = np.asarray(t_s, float), np.asarray(y, float)
    k, q = SPLINE_DEGREE, PENALTY_ORDER
    sig = noise_sigma(t, y) if sigma is None else float(sigma)
    h = float(np.median(np.diff(t)))
    n_int = max(1, int(math.ceil((t[-1] - t[0]) / h - 1e-9)))
    h = (t[-1] - t[0]) / n_int
    knots = t[0] + h * np.arange(-k, n_int + k + 1)
    B = BSpline.design_matrix(np.clip(t, knots[k], knots[-k - 1]), knots, k).tocsc()
    m = B.shape[1]
    D = sparse.diags([np.diff(np.eye(q + 1), q, axis=0)[0][::-1][j] * np.ones(m - q) for j in range(q + 1)],
                     list(range(q + 1)), shape=(m - q, m))
    BtB, DtD = (B.T @ B).tocsr(), (D.T @ D).tocsr()
    Bty = B.T @ y
    bw = max(k, q)

    def solve(lam):
        A = BtB + lam * DtD
        ab = np.zeros((bw + 1, m))
        for off in range(bw + 1):
            ab[bw - off, off:] = A.diagonal(off)
        c = solveh_banded(ab, Bty, check_finite=False)
        return c, float(np.mean((B @ c - y) ** 2))

    lo, hi = -10.0, 12.0  # log10 lam
    c, res = solve(10.0 ** lo)
    if res < sig * sig:
        for _ in range(50):  # the residual grows with lam: bisect for res = sigma^2
            mid = 0.5 * (lo + hi)
            c_mid, r_mid = solve(10.0 ** mid)
            if r_mid < sig * sig:
                lo, c = mid, c_mid
            else:
                hi = mid
            if hi - lo < 1e-3:
                break
    return BSpline(knots, c, k, extrapolate=True)


class RecordedTrajectory:
    """Smoothing splines through recorded samples; :meth:`sample` gives a
    :class:`~oins.scenarios.trajectory.Trajectory` at any step (module docstring).

    Parameters
    ----------
    samples : FlightSamples
    ellipsoid : the ellipsoid the latitudes and heights refer to (the scenario's)
    """

    def __init__(self, samples: FlightSamples, ellipsoid: earth.Ellipsoid):
        self.samples = samples
        self.ellipsoid = ellipsoid
        s = samples
        self.lat0, self.lon0, self.h0 = float(s.lat_rad[0]), float(s.lon_rad[0]), float(s.h_m[0])
        x, y, z = earth.geodetic_to_ecef(s.lat_rad, s.lon_rad, s.h_m, ellipsoid)
        enu = np.column_stack(earth.ecef_to_enu(x, y, z, self.lat0, self.lon0, self.h0, ellipsoid))
        angles = np.column_stack([s.roll_rad, s.pitch_rad, np.unwrap(s.heading_rad)])
        self.noise_sigma = {"position_m": [noise_sigma(s.t_s, enu[:, k]) for k in range(3)],
                            "attitude_deg": [math.degrees(noise_sigma(s.t_s, angles[:, k])) for k in range(3)]}
        self._pos = [smoothing_spline(s.t_s, enu[:, k]) for k in range(3)]
        self._att = [smoothing_spline(s.t_s, angles[:, k]) for k in range(3)]
        self.residual_rms = {
            "position_m": [float(np.sqrt(np.mean((sp(s.t_s) - enu[:, k]) ** 2))) for k, sp in enumerate(self._pos)],
            "attitude_deg": [float(np.degrees(np.sqrt(np.mean((sp(s.t_s) - angles[:, k]) ** 2))))
                             for k, sp in enumerate(self._att)],
        }

    @property
    def duration_s(self) -> float:
        return float(self.samples.t_s[-1])

    def describe(self) -> dict:
        """What ``metrics["trajectory"]`` records about the recorded flight."""
        return {"source": self.samples.source, "samples": int(len(self.samples.t_s)),
                "dropped_rows": self.samples.dropped, "duration_s": self.duration_s,
                "smoothing": f"degree-{SPLINE_DEGREE} smoothing splines, residual = estimated noise",
                "noise_sigma_enu_m": self.noise_sigma["position_m"],
                "noise_sigma_roll_pitch_heading_deg": self.noise_sigma["attitude_deg"],
                "residual_rms_enu_m": self.residual_rms["position_m"],
                "residual_rms_roll_pitch_heading_deg": self.residual_rms["attitude_deg"]}

    def evaluate(self, t_s: np.ndarray, leg: float = 0.0):
        """The truth at times ``t_s`` (s, within the recording) as a Trajectory."""
        from oins.scenarios.trajectory import Trajectory, omega_nb_b_from_euler_rates

        t = np.asarray(t_s, float)
        ell = self.ellipsoid
        p = np.column_stack([sp(t) for sp in self._pos])
        dp = np.column_stack([sp.derivative(1)(t) for sp in self._pos])
        ddp = np.column_stack([sp.derivative(2)(t) for sp in self._pos])
        C_e0 = earth.C_en(self.lat0, self.lon0)
        x, y, z = earth.enu_to_ecef(p[:, 0], p[:, 1], p[:, 2], self.lat0, self.lon0, self.h0, ell)
        lat, lon, h = earth.ecef_to_geodetic(x, y, z, ell)
        v_e = dp @ C_e0.T
        a_e = ddp @ C_e0.T
        C_en = earth.C_en(lat, lon)
        v_n = np.einsum("kji,kj->ki", C_en, v_e)
        g = earth.gravity_somigliana(lat, h, ell)
        w_ie_e = np.array([0.0, 0.0, ell.omega_ie_radps])
        f_e = a_e + 2.0 * np.cross(w_ie_e, v_e) + C_en[:, :, 2] * g[:, None]
        roll, pitch, head = (sp(t) for sp in self._att)
        droll, dpitch, dhead = (sp.derivative(1)(t) for sp in self._att)
        C_nb = C_nb_from_euler(roll, pitch, head)
        f_n = np.einsum("kji,kj->ki", C_en, f_e)
        f_b = np.einsum("kji,kj->ki", C_nb, f_n)
        w_nb_b = omega_nb_b_from_euler_rates(roll, pitch, droll, dpitch, dhead)
        w_in_n = earth.omega_ie_n(lat, ell) + earth.omega_en_n(lat, h, v_n, ell)
        w_ib_b = w_nb_b + np.einsum("kji,kj->ki", C_nb, w_in_n)
        return Trajectory(t_s=t, lat_rad=lat, lon_rad=(lon + math.pi) % (2 * math.pi) - math.pi, h_m=h, v_n_mps=v_n,
                          roll_rad=roll, pitch_rad=pitch, heading_rad=np.mod(head, 2 * math.pi), f_ib_b_mps2=f_b,
                          omega_ib_b_radps=w_ib_b, leg=np.full(len(t), float(leg)), ellipsoid=ell)

    def sample(self, spec, duration_s: float | None = None, oversample: int = 1):
        """The truth every ``spec.time_step_s / oversample`` from 0 to the end of the recording
        (or ``duration_s``), as the waypoint generator would give it."""
        if spec.ellipsoid.name != self.ellipsoid.name:
            raise ValidationError("route.ellipsoid", f"the recording's {self.ellipsoid.name}", spec.ellipsoid.name)
        end = self.duration_s if duration_s is None else min(duration_s, self.duration_s)
        n = int(math.floor(end / spec.time_step_s + 1e-9)) * oversample + 1
        return self.evaluate(np.arange(n) * (spec.time_step_s / oversample))


def load_recorded(path: str | Path, scenario, columns: str | dict | None = None) -> RecordedTrajectory:
    """Read and smooth a recorded flight for ``scenario`` (its route's ellipsoid)."""
    return RecordedTrajectory(read_flight_csv(path, columns), earth.get_ellipsoid(scenario.route.ellipsoid))
