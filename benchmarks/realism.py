"""Realism of the rendered ground: power-spectrum slope and corner density per land cover, beside Landsat.

For clean renders (no image effects) of a scenario at a few times:

* every pixel's land cover (the depth buffer back-projected to the ground, then
  :meth:`TerrainModel.land_cover_at`);
* the frame cut into ``--window`` px squares; a square where one class covers >= 75 % of the
  pixels counts for that class ("mixed" otherwise); the slope ``beta`` of its radially
  averaged power spectrum (``P ~ k^beta``, :func:`oins.terrain.spectrum.spectral_slope`,
  fitted over 4 cycles/window .. 0.35 cycles/px) is printed per class (median and range),
  "land" being every square with < 25 % water;
* the slope of the frame's 480 x 480 centre crop (the issue's measure);
* Harris corners (``oins.vision.harris.detect``, default parameters, no bucketing) per
  10^4 pixels of each class;

beside the slopes of five 128 px windows and of the whole 256 x 256 Landsat crop kept in
``tests/data/landsat_rgb_crop256.tif`` (see ``tests/data/SOURCES.md``), and the CPU time to
build a terrain tile (mesh + texture, fresh model) at the camera's texel size, without and
with the disk tile cache.

Run: ``PYOPENGL_PLATFORM=osmesa .venv/bin/python benchmarks/realism.py [--times 0,50,100] [--tiles 4]``
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time
from pathlib import Path

os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")

import numpy as np  # noqa: E402

from oins import earth  # noqa: E402
from oins.render.camera import PinholeCamera  # noqa: E402
from oins.render.renderer import ScenarioRenderer, nadir_gsd_m  # noqa: E402
from oins.scenarios.schema import load_scenario  # noqa: E402
from oins.scenarios.trajectory import generate  # noqa: E402
from oins.terrain import landcover as lc  # noqa: E402
from oins.terrain.spectrum import spectral_slope  # noqa: E402
from oins.terrain.tiles import TerrainModel  # noqa: E402
from oins.vision import harris  # noqa: E402

LANDSAT = Path(__file__).resolve().parents[1] / "tests" / "data" / "landsat_rgb_crop256.tif"
MAJORITY = 0.75


def pixel_classes(r: ScenarioRenderer, frame) -> np.ndarray:
    """(H, W) land-cover codes of a frame's pixels (255 where the depth is 0)."""
    cam = r.camera
    H, W = frame.depth_m.shape
    uu, vv = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    rays = cam.pixel_rays(np.stack([uu.ravel(), vv.ravel()], 1))
    z = frame.depth_m.ravel().astype(np.float64)
    p_e = frame.cam_pos_e_m + (rays * z[:, None]) @ frame.C_ec.T
    lat, lon, _ = earth.ecef_to_geodetic(p_e[:, 0], p_e[:, 1], p_e[:, 2], r.terrain.ellipsoid)
    cls = r.terrain.land_cover_at(lat, lon).reshape(H, W)
    cls[frame.depth_m == 0] = 255
    return cls


def window_slopes(rgb, cls, win):
    """[(class or 'mixed', water fraction, slope)] of the frame's ``win`` px squares (centred grid)."""
    H, W = cls.shape
    r0, c0 = (H % win) // 2, (W % win) // 2
    out = []
    for r in range(r0, H - win + 1, win):
        for c in range(c0, W - win + 1, win):
            cw = cls[r:r + win, c:c + win]
            counts = np.bincount(cw.ravel(), minlength=256)
            top = int(np.argmax(counts))
            name = lc.CLASS_NAMES.get(top, "none") if counts[top] >= MAJORITY * cw.size else "mixed"
            out.append((name, counts[lc.WATER] / cw.size, spectral_slope(rgb[r:r + win, c:c + win])))
    return out


def corner_counts(rgb, cls):
    """Harris corners (no bucketing) and pixels inside the detector's border, per class code."""
    p = harris.HarrisParams(grid=(1, 1), max_per_cell=1_000_000)
    c = harris.detect(rgb, p)
    uv = np.rint(np.asarray(c.uv)).astype(int)
    b = p.border_px
    inner = cls[b:-b, b:-b]
    corners = np.bincount(cls[uv[:, 1], uv[:, 0]], minlength=256) if len(uv) else np.zeros(256, int)
    return corners, np.bincount(inner.ravel(), minlength=256)


def landsat_slopes(win=128):
    import rasterio

    with rasterio.open(LANDSAT) as ds:
        a = np.moveaxis(ds.read([1, 2, 3]), 0, -1)
    h = win // 2
    corners = [(0, 0), (0, win), (win, 0), (win, win), (h, h)]
    return [spectral_slope(a[r:r + win, c:c + win]) for r, c in corners], spectral_slope(a)


def tile_build_ms(sc, texel_m, n, cache_dir=None):
    """CPU times (process time: a shared machine's load does not count), ms, to build ``n`` fresh
    tiles (mesh + texture) of the scenario's terrain, without a disk cache (``cache_dir`` None) or
    through one (built twice: the second pass reads the cache)."""
    cfg = sc.terrain.model_copy(update={"texel_m": texel_m})
    scn = sc.model_copy(update={"terrain": cfg})
    out = []
    for _ in range(1 if cache_dir is None else 2):
        m = TerrainModel.from_scenario(scn, tile_cache=cache_dir)
        ts = []
        for i in range(n):
            t0 = time.process_time()
            m.build_tile(3 + i, -2)
            ts.append(1000.0 * (time.process_time() - t0))
        out.append(ts)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="demo")
    ap.add_argument("--times", default="0,50,100,150,200,250", help="frame times, s (comma-separated)")
    ap.add_argument("--window", type=int, default=128, help="square side, px")
    ap.add_argument("--tiles", type=int, default=4, help="tiles built for the build-time figure (0 = skip)")
    args = ap.parse_args()
    sc = load_scenario(args.scenario)
    times = [float(t) for t in args.times.split(",")]
    truth = generate(dataclasses.replace(sc.route.spec(), time_step_s=0.1), duration_s=max(times) + 1.0)
    r = ScenarioRenderer(sc, effects=False, terrain=TerrainModel.from_scenario(
        sc, camera_gsd_m=nadir_gsd_m(PinholeCamera.from_config(sc.camera), sc), tile_cache=None))
    per: dict[str, list[float]] = {}
    crops = []
    corners = np.zeros(256, int)
    pixels = np.zeros(256, int)
    for t in times:
        f = r.render_time(truth, t)
        cls = pixel_classes(r, f)
        for name, water, s in window_slopes(f.rgb, cls, args.window):
            per.setdefault(name, []).append(s)
            if water < 0.25:
                per.setdefault("land", []).append(s)
        H, W = cls.shape
        e = min(H, W, 480)
        crops.append(spectral_slope(f.rgb[(H - e) // 2:(H + e) // 2, (W - e) // 2:(W + e) // 2]))
        c, p = corner_counts(f.rgb, cls)
        corners += c
        pixels += p
    texel = r.terrain.texel_m
    r.close()

    print(f"{args.scenario}: {len(times)} clean frames {W}x{H} at t = {args.times} s, texel {texel:g} m; "
          f"spectral slope beta (P ~ k^beta) of {args.window} px squares")
    print(f"{'class':<9} {'squares':>7} {'median':>7} {'min':>6} {'max':>6}   {'corners / 1e4 px':>16}")
    codes = {v: k for k, v in lc.CLASS_NAMES.items()}
    for name in ["land"] + list(lc.CLASS_NAMES.values()) + ["mixed"]:
        s = np.array(per.get(name, []), float)
        s = s[np.isfinite(s)]
        dens = ""
        if name in codes and pixels[codes[name]] > 0:
            dens = f"{1e4 * corners[codes[name]] / pixels[codes[name]]:16.2f}"
        if len(s) == 0 and not dens:
            continue
        stat = (f"{np.median(s):7.2f} {s.min():6.2f} {s.max():6.2f}" if len(s) else f"{'-':>7} {'-':>6} {'-':>6}")
        print(f"{name:<9} {len(s):7d} {stat}   {dens}")
    print(f"frame 480 x 480 centre crops: " + " ".join(f"{x:.2f}" for x in crops)
          + f" (median {np.median(crops):.2f})")
    ls, whole = landsat_slopes(args.window)
    print(f"Landsat ({LANDSAT.name}, 300 m pixels): {args.window} px windows " + " ".join(f"{x:.2f}" for x in ls)
          + f", whole 256 x 256 crop {whole:.2f}")
    if args.tiles > 0:
        import tempfile

        (ts,) = tile_build_ms(sc, texel, args.tiles)
        print(f"tile build (mesh + texture, {sc.terrain.tile_size_m:g} m, texel {texel:g} m, no disk cache): "
              f"median {np.median(ts):.0f} ms CPU over {args.tiles} tiles (" + ", ".join(f"{x:.0f}" for x in ts) + ")")
        with tempfile.TemporaryDirectory() as d:
            _, ts = tile_build_ms(sc, texel, args.tiles, d)
        print(f"tile from the disk cache (oins.terrain.tilecache): median {np.median(ts):.0f} ms CPU ("
              + ", ".join(f"{x:.0f}" for x in ts) + ")")


if __name__ == "__main__":
    main()
