"""One validation pass before any work: files, fit to the flight, time and memory, outputs.

:func:`check_scenario` is called by ``oins fly``, ``render``, ``dataset`` and ``regress``
after the scenario has loaded (the schema already checked types, ranges and finite
numbers) and before the first stage runs or the first file is written. It raises an
:class:`oins.errors.OinsError` whose one-line message names the scenario file, the key and,
for a data file, its path and line. What it checks:

- **files**: every almanac of ``[gnss] almanac`` is parsed (YUMA, SEM, IAC ``.agp`` /
  ``.agl``); the DEM and the orthophoto of ``[terrain]`` are read (GeoTIFF, SRTM ``.hgt``,
  ESRI ASCII grid);
- **fit**: the flight starts after the GPS epoch and within :data:`MAX_ALMANAC_SPAN_DAYS`
  of each almanac in use (beyond :data:`oins.sensors.gnss.stage.MAX_ALMANAC_AGE_DAYS`
  the GNSS stage warns); every satellite a ``[[faults]]`` entry names exists in that
  system's almanac; the DEM and the orthophoto lie under the route (none of the route's
  ground track over them is refused, part of it is a warning);
- **budget**: the estimated memory (truth steps, IMU samples, GNSS epochs, terrain tiles
  kept in memory) must stay below :data:`MEMORY_FRACTION` of the memory available and the
  estimated run time below :data:`MAX_HOURS`; the estimate is in the message.

The estimates use per-item costs measured on the project's shared 2-core machine
(:data:`COSTS`); they are orders of magnitude, meant to refuse a microsecond time step or a
one-metre mesh over 20 km tiles, not to predict a run to the second.
"""

from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass, field

import numpy as np
from geographiclib.geodesic import Geodesic

from oins import earth
from oins.errors import DataFormatError, InputError, ScenarioError

log = logging.getLogger(__name__)

#: Share of the available memory (``MemAvailable``) a run may be estimated to use.
MEMORY_FRACTION = 0.5
#: Longest estimated run time accepted, h.
MAX_HOURS = 24.0
#: An almanac is refused for a flight further than this from its reference epoch, days
#: (about two years: the constellation has changed and the orbits are fiction; the GNSS
#: stage already warns beyond 30 days).
MAX_ALMANAC_SPAN_DAYS = 730.0

#: Measured costs (shared 2-core machine, ``oins fly demo``): seconds and bytes per item.
COSTS = {
    "truth_step_s": 1.0 / 1.2e4,  # trajectory generator, per (sub-)step
    "truth_step_bytes": 450.0,  # Python lists while flying (9 floats) + the arrays (136 B)
    "imu_sample_s": 1.2e-4,  # IMU model + strapdown, per IMU sample
    "imu_sample_bytes": 400.0,  # increments, strapdown solution, error model
    "gnss_epoch_s": 0.06,  # receiver + SPP + filter, per epoch
    "gnss_epoch_bytes": 20e3,  # ~56 satellites x ~40 arrays x 8 B
    "frame_s_per_px": 0.15 / (640 * 480),  # render + front end + ray-cast truth, per pixel of a frame
    "frame_bytes": 50e3,  # features table rows of one frame
    "output_bytes_per_truth_row": 350.0,  # truth.csv
    "output_bytes_per_imu_row": 180.0,  # imu.csv + free_inertial.csv
    "output_bytes_per_gnss_epoch": 25 * 320.0 + 600.0,  # gnss.csv (tracked rows) + spp/nav/truth rows
    "output_bytes_per_frame": 300 * 110.0,  # features.csv
}


@dataclass
class Estimate:
    """What a run is estimated to take (see :data:`COSTS`)."""

    duration_s: float  #: flight time flown, s
    parts: dict = field(default_factory=dict)  #: key -> (count, seconds, bytes, what)
    output_bytes: float = 0.0

    @property
    def seconds(self) -> float:
        return sum(p[1] for p in self.parts.values())

    @property
    def memory_bytes(self) -> float:
        return sum(p[2] for p in self.parts.values())


def available_memory_bytes() -> float:
    """``MemAvailable`` of /proc/meminfo, else the physical memory, bytes."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024.0
    except OSError:
        pass
    try:
        return float(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return float("inf")


def _source(scenario) -> str:
    src = getattr(scenario, "_source", None)
    return src if src and src != "<scenario>" else f"scenario '{scenario.name}'"


def route_length_m(scenario) -> float:
    """Length of the route along its geodesic legs, m."""
    ell = earth.get_ellipsoid(scenario.route.ellipsoid)
    geod = Geodesic(ell.a_m, ell.f)
    w = scenario.route.waypoints
    return sum(geod.Inverse(a.lat_deg, a.lon_deg, b.lat_deg, b.lon_deg)["s12"] for a, b in zip(w[:-1], w[1:]))


def flight_time_s(scenario, duration_s: float | None = None) -> float:
    """Time flown: the route at its ground speed, or ``duration_s`` (capped by ``[route]
    duration_s``) when shorter, s."""
    t = route_length_m(scenario) / scenario.route.speed_mps
    run = getattr(scenario.route, "run_duration_s", None)
    duration_s = run(duration_s) if run is not None else duration_s
    return t if duration_s is None else min(t, float(duration_s))


def _fmt_bytes(b: float) -> str:
    for unit, k in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if b >= k:
            return f"{b / k:.3g} {unit}"
    return f"{b:.0f} B"


def _fmt_time(s: float) -> str:
    if s >= 3600:
        return f"{s / 3600:.3g} h"
    if s >= 60:
        return f"{s / 60:.3g} min"
    return f"{s:.3g} s"


def estimate(scenario, duration_s: float | None = None, frames: bool = True) -> Estimate:
    """Time, memory and output size of a run (``frames``: the camera renders its frames)."""
    c = COSTS
    route = scenario.route
    T = flight_time_s(scenario, duration_s)
    est = Estimate(T)
    m = scenario.imu.oversample if scenario.imu is not None else 1
    steps = T / route.time_step_s * m
    est.parts["route.time_step_s"] = (steps, steps * c["truth_step_s"], steps * c["truth_step_bytes"],
                                      "{n} steps of " + f"{route.time_step_s:g} s")
    est.output_bytes += T * 10.0 * c["output_bytes_per_truth_row"]
    if scenario.imu is not None:
        rate = scenario.imu.rate_hz or 1.0 / route.time_step_s
        n = T * rate
        est.parts["imu.rate_hz"] = (n, n * c["imu_sample_s"], n * c["imu_sample_bytes"], "{n} IMU samples at " + f"{rate:g} Hz")
        est.output_bytes += n * c["output_bytes_per_imu_row"]
    if scenario.gnss is not None:
        n = T * scenario.gnss.rate_hz
        est.parts["gnss.rate_hz"] = (n, n * c["gnss_epoch_s"], n * c["gnss_epoch_bytes"],
                                     "{n} GNSS epochs at " + f"{scenario.gnss.rate_hz:g} Hz")
        est.output_bytes += n * c["output_bytes_per_gnss_epoch"]
    cam = getattr(scenario, "camera", None)
    if cam is not None and frames:
        vis = getattr(scenario, "vision", None)
        rate = (vis.frame_rate_hz if vis is not None and vis.frame_rate_hz else None) or cam.frame_rate_hz
        n = T * rate
        if vis is not None and vis.max_frames:
            n = min(n, vis.max_frames)
        px = cam.width_px * cam.height_px
        est.parts["camera.frame_rate_hz"] = (n, n * px * c["frame_s_per_px"], n * c["frame_bytes"],
                                             "{n} " + f"{cam.width_px}x{cam.height_px} frames at {rate:g} Hz")
        est.output_bytes += n * c["output_bytes_per_frame"] + cam.preview_frames * px * 7.0
    return est


def check_budget(scenario, est: Estimate, extra_bytes: float = 0.0, extra_key: str | None = None,
                 extra_what: str = "") -> None:
    """Refuse a run estimated to need more than :data:`MEMORY_FRACTION` of the available memory
    or more than :data:`MAX_HOURS` (the message names the key that costs most, and the estimate)."""
    avail = available_memory_bytes()
    mem = est.memory_bytes + extra_bytes
    secs = est.seconds
    too_much_memory = mem > MEMORY_FRACTION * avail
    too_long = secs > MAX_HOURS * 3600.0
    if not (too_much_memory or too_long):
        return
    parts = dict(est.parts)
    if extra_key is not None:
        parts[extra_key] = (0, 0.0, extra_bytes, extra_what)
    idx = 2 if too_much_memory else 1
    key, (count, _, _, what) = max(parts.items(), key=lambda kv: kv[1][idx])
    why = []
    if too_much_memory:
        why.append(f"about {_fmt_bytes(mem)} of memory ({_fmt_bytes(avail)} available, at most "
                   f"{MEMORY_FRACTION:.0%} accepted)")
    if too_long:
        why.append(f"about {_fmt_time(secs)} of run time (at most {MAX_HOURS:g} h accepted)")
    n = what.format(n=f"{count:.3g}") + f" over {est.duration_s:.0f} s of flight" if count else what
    raise ScenarioError(f"{_source(scenario)}: key '{key}': {n} would take {' and '.join(why)}; "
                        "refused before starting")


# --- GNSS: almanacs, validity, faults ------------------------------------------------------


def _id_ranges(ids) -> str:
    ids = sorted(ids)
    out = []
    start = prev = ids[0]
    for i in ids[1:] + [None]:
        if i is not None and i == prev + 1:
            prev = i
            continue
        out.append(f"{start}" if start == prev else f"{start}-{prev}")
        if i is not None:
            start = prev = i
    return ", ".join(out)


def check_gnss(scenario) -> dict:
    """Parse the almanacs, check them against the start time and the faults; returns them."""
    from oins.sensors.gnss import timescale
    from oins.sensors.gnss.almanac import GPS, epoch_gps_s, load_almanac, load_almanacs
    from oins.sensors.gnss.config import GnssStepFault, GnssWaveFault

    src = _source(scenario)
    cfg = scenario.gnss
    start = scenario.route.start_time_utc
    if start < timescale.GPS_EPOCH:
        raise ScenarioError(f"{src}: key 'route.start_time_utc': {start.isoformat()} is before the GPS epoch "
                            f"({timescale.GPS_EPOCH.date()}): GNSS time is not defined then")
    for p in cfg.almanac_paths():
        try:
            load_almanac(p, reference=start)
        except (DataFormatError, InputError) as exc:
            raise ScenarioError(f"{src}: key 'gnss.almanac': {exc}") from None
    almanacs = load_almanacs(cfg.almanac_paths(), reference=start)
    t0 = timescale.utc_to_gps_seconds(start)
    for system in cfg.systems:
        alm = almanacs[system]
        age_d = (t0 - epoch_gps_s(alm)) / timescale.SECONDS_PER_DAY
        if abs(age_d) > MAX_ALMANAC_SPAN_DAYS:
            when = "after" if age_d > 0 else "before"
            raise ScenarioError(
                f"{src}: key 'route.start_time_utc': {start.date()} is {abs(age_d):.0f} days {when} the epoch of the "
                f"{system} almanac {alm.source}; an almanac is used up to {MAX_ALMANAC_SPAN_DAYS:.0f} days from its "
                "epoch (a warning beyond 30): give one of the flight's time as gnss.almanac")
    for i, f in enumerate(scenario.faults):
        if not isinstance(f, (GnssWaveFault, GnssStepFault)):
            continue
        if f.system not in cfg.systems:
            raise ScenarioError(f"{src}: key 'faults[{i}].system': {f.system} is not among gnss.systems "
                                f"({', '.join(cfg.systems)}): the fault would never act")
        alm = almanacs[f.system]
        ids = [r.id for r in alm.records]
        if f.prn not in ids:
            word = "PRN" if f.system == GPS else "slot"
            raise ScenarioError(f"{src}: key 'faults[{i}].prn': no {f.system} satellite with {word} {f.prn} in the "
                                f"almanac {os.path.basename(alm.source)}; it has {word}s {_id_ranges(ids)}")
    return almanacs


# --- terrain: DEM, orthophoto, tiles -------------------------------------------------------


def _route_track_deg(scenario, duration_s: float | None, spacing_m: float = 500.0) -> np.ndarray:
    """(N, 2) lon, lat (deg) of the route's ground track flown within ``duration_s``."""
    ell = earth.get_ellipsoid(scenario.route.ellipsoid)
    geod = Geodesic(ell.a_m, ell.f)
    left = flight_time_s(scenario, duration_s) * scenario.route.speed_mps
    out = []
    w = scenario.route.waypoints
    for a, b in zip(w[:-1], w[1:]):
        line = geod.InverseLine(a.lat_deg, a.lon_deg, b.lat_deg, b.lon_deg)
        s = min(line.s13, left)
        n = max(2, int(s / spacing_m) + 2)
        for k in range(n):
            p = line.Position(s * k / (n - 1))
            out.append((p["lon2"], p["lat2"]))
        left -= s
        if left <= 0:
            break
    return np.array(out)


def _lonlat_crs(scenario):
    import pyproj

    ell = earth.get_ellipsoid(scenario.route.ellipsoid)
    return pyproj.CRS.from_proj4(f"+proj=longlat +a={ell.a_m!r} +rf={1.0 / ell.f!r} +no_defs")


def _coverage(grid, track_deg: np.ndarray, lonlat_crs) -> tuple[float, str]:
    """(share of track points over the grid, the grid's extent in lon/lat words)."""
    import pyproj

    tf = pyproj.Transformer.from_crs(lonlat_crs, grid.crs, always_xy=True)
    with np.errstate(all="ignore"):
        X, Y = tf.transform(track_deg[:, 0], track_deg[:, 1])
        col, row = grid.pixel_of(np.asarray(X), np.asarray(Y))
    H, W = grid.heights_m.shape[:2]
    inside = np.isfinite(col) & np.isfinite(row) & (col >= -0.5) & (col <= W - 0.5) & (row >= -0.5) & (row <= H - 0.5)
    t = grid.transform
    cc = np.array([0, W, 0, W, W / 2, 0, W, W / 2])
    rr = np.array([0, 0, H, H, 0, H / 2, H / 2, H])
    inv = pyproj.Transformer.from_crs(grid.crs, lonlat_crs, always_xy=True)
    with np.errstate(all="ignore"):
        lon, lat = inv.transform(t[0] + cc * t[1] + rr * t[2], t[3] + cc * t[4] + rr * t[5])
    lon, lat = np.asarray(lon), np.asarray(lat)
    ok = np.isfinite(lon) & np.isfinite(lat)
    extent = (f"lon {lon[ok].min():.4f}..{lon[ok].max():.4f} deg, lat {lat[ok].min():.4f}..{lat[ok].max():.4f} deg"
              if ok.any() else "an area that has no longitude/latitude")
    return float(np.mean(inside)) if len(inside) else 0.0, extent


def _check_under_route(src, key, path, grid, scenario, duration_s, what) -> None:
    track = _route_track_deg(scenario, duration_s)
    share, extent = _coverage(grid, track, _lonlat_crs(scenario))
    route = (f"lon {track[:, 0].min():.4f}..{track[:, 0].max():.4f} deg, "
             f"lat {track[:, 1].min():.4f}..{track[:, 1].max():.4f} deg")
    if share == 0.0:
        raise ScenarioError(f"{src}: key '{key}': {path} covers {extent}; the route ({route}) does not pass over "
                            f"it (wrong file, or a {what} in projected units read as degrees: see terrain.dem_crs)")
    if share < 1.0:
        log.warning("%s: %s covers %.0f %% of the route's ground track; the rest is %s", path, what, 100 * share,
                    "flat ground at base_height_m" if what == "DEM" else "procedural texture")


def tile_bytes(tcfg, texel_m: float) -> float:
    """Estimated memory of one terrain tile, bytes: mesh (CPU float64 + geodetic coordinates +
    OpenGL and ray-caster copies), texture and class map, and the texture's build temporaries."""
    nseg = round(tcfg.tile_size_m / tcfg.mesh_spacing_m)
    nv = (nseg + 1) ** 2
    nf = 2 * nseg ** 2
    texels = (tcfg.tile_size_m / texel_m) ** 2
    return nv * 100.0 + nf * 36.0 + texels * 10.0


def terrain_estimate(scenario) -> tuple[float, str, str]:
    """(bytes of the tiles kept in memory, the key that sets them, what) for a run that renders."""
    from oins.render.camera import PinholeCamera
    from oins.render.renderer import nadir_gsd_m
    from oins.terrain.config import TerrainConfig
    from oins.terrain.tiles import auto_texel_m

    tcfg = getattr(scenario, "terrain", None) or TerrainConfig()
    gsd = nadir_gsd_m(PinholeCamera.from_config(getattr(scenario, "camera", None)), scenario)
    texel = auto_texel_m(tcfg, gsd)
    per_tile = tile_bytes(tcfg, texel)
    h = max(w.h_m for w in scenario.route.waypoints) - tcfg.base_height_m
    swath = 2.0 * max(h, 100.0) * math.tan(math.radians(70.0))  # the widest view: 64 deg FOV + bank
    along = route_length_m(scenario) / tcfg.tile_size_m + 1.0
    across = swath / tcfg.tile_size_m + 2.0
    n = min(float(tcfg.max_tiles), math.ceil(along) * math.ceil(across))
    key = "terrain.mesh_spacing_m" if per_tile - (tcfg.tile_size_m / texel) ** 2 * 10.0 > 0.5 * per_tile \
        else "terrain.texel_m"
    nseg = round(tcfg.tile_size_m / tcfg.mesh_spacing_m)
    what = (f"{n:.0f} tiles of {tcfg.tile_size_m:g} m with {nseg + 1}^2 vertices and "
            f"{tcfg.tile_size_m / texel:.0f}^2 texels ({_fmt_bytes(per_tile)} each)")
    return n * per_tile, key, what


def check_terrain(scenario, duration_s: float | None = None) -> None:
    """Read the DEM and the orthophoto and check that they lie under the route."""
    from oins.terrain.dem import load_dem, load_orthophoto

    src = _source(scenario)
    tcfg = getattr(scenario, "terrain", None)
    if tcfg is None:
        return
    if tcfg.source == "dem":
        try:
            dem = load_dem(tcfg.dem_path, crs=tcfg.dem_crs)
        except (DataFormatError, InputError) as exc:
            raise ScenarioError(f"{src}: key 'terrain.dem_path': {exc}") from None
        _check_under_route(src, "terrain.dem_path", tcfg.dem_path, dem, scenario, duration_s, "DEM")
    if tcfg.orthophoto_path:
        try:
            ortho = load_orthophoto(tcfg.orthophoto_path)
        except (DataFormatError, InputError) as exc:
            raise ScenarioError(f"{src}: key 'terrain.orthophoto_path': {exc}") from None
        _check_under_route(src, "terrain.orthophoto_path", tcfg.orthophoto_path, ortho.grid, scenario, duration_s,
                           "orthophoto")


# --- the pass ------------------------------------------------------------------------------


def uses_terrain(scenario, command: str) -> bool:
    """Whether ``command`` builds terrain tiles for this scenario."""
    if command in ("render", "dataset", "regress"):
        return True
    if command == "trajectory":
        return False
    return getattr(scenario, "camera", None) is not None or getattr(scenario, "radar_altimeter", None) is not None


#: The parts of :func:`estimate` each command other than ``fly`` runs.
_PARTS_OF = {"trajectory": ("route.time_step_s",), "render": (),
             "dataset": ("route.time_step_s", "camera.frame_rate_hz"),
             "regress": ("route.time_step_s", "camera.frame_rate_hz")}


def check_scenario(scenario, command: str = "fly", duration_s: float | None = None) -> Estimate:
    """The validation pass of ``command`` (``fly``, ``trajectory``, ``render``, ``dataset``,
    ``regress``) on a loaded scenario; returns the run's estimate. Raises before any work."""
    if duration_s is not None and not (math.isfinite(duration_s) and duration_s > 0):
        raise InputError(f"--duration: expected a finite number of seconds > 0, got {duration_s!r}")
    terrain = uses_terrain(scenario, command)
    est = estimate(scenario, duration_s, frames=command in ("fly", "dataset", "regress"))
    if command != "fly":  # no sensors; render flies at a step of at least 0.05 s to reach its time
        keep = _PARTS_OF[command]
        est.parts = {k: v for k, v in est.parts.items() if k in keep}
    extra = terrain_estimate(scenario) if terrain else (0.0, None, "")
    check_budget(scenario, est, *extra)
    if scenario.gnss is not None and command == "fly":
        check_gnss(scenario)
    if terrain:
        check_terrain(scenario, duration_s)
    return est
