"""The terrain as a mesh file users can open (Blender, MeshLab): the tiles along a route, or in a
latitude/longitude box, with their texture, through trimesh.

Which tiles
    Without bounds: every tile within ``margin_m`` of the route's waypoint legs (straight lines
    in the terrain plane, sampled every quarter tile); default margin: the nadir swath's half
    width at the route's height. With bounds ``(lat_min, lon_min, lat_max, lon_max)`` degrees:
    the tiles that cover the box. At most :data:`MAX_EXPORT_TILES`.
Frame
    Vertices in metres, in a local ENU frame (x east, y north, z up) at the centre of the
    exported tiles' plane box, height 0 on the ellipsoid (float64 ECEF -> ENU, then float32 in
    the file). A glTF (``.glb``) file is Y-up by its specification: its nodes hold (x, z, -y); the
    frame's origin (``origin_lat_deg, origin_lon_deg``) is in the scene's ``extras``.
Formats (by the suffix)
    ``.glb``: one textured mesh per tile (its colour image, mip-mapped by the viewer). ``.ply``,
    ``.obj``: one mesh of all tiles with vertex colours (the texture's mean over each vertex's
    cell), no image files beside them.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from oins import earth
from oins.errors import InputError

#: Largest number of tiles one export writes (about 10 MB of texture each at the default texel).
MAX_EXPORT_TILES = 400
SUFFIXES = (".glb", ".ply", ".obj")


def check_export_path(out: str | Path) -> str:
    """The format (suffix) of an export path; refuses an unknown suffix (:class:`InputError`)."""
    suf = Path(out).suffix.lower()
    if suf not in SUFFIXES:
        raise InputError(f"--out {out}: cannot write a mesh with suffix {suf or '(none)'!r} (use .glb, .ply or .obj)")
    return suf


def parse_bounds(text: str) -> tuple[float, float, float, float]:
    """``"LAT_MIN,LON_MIN,LAT_MAX,LON_MAX"`` (degrees) -> a tuple; refuses anything else (:class:`InputError`)."""
    parts = [p.strip() for p in str(text).split(",")]
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        vals = []
    if len(vals) != 4 or not all(math.isfinite(v) for v in vals):
        raise InputError(f"--bounds {text!r}: expected four numbers LAT_MIN,LON_MIN,LAT_MAX,LON_MAX (degrees)")
    la0, lo0, la1, lo1 = vals
    if not (-89.0 <= la0 < la1 <= 89.0 and -180.0 <= lo0 < lo1 <= 180.0):
        raise InputError(f"--bounds {text!r}: need -89 <= LAT_MIN < LAT_MAX <= 89 and -180 <= LON_MIN < LON_MAX <= 180")
    return la0, lo0, la1, lo1


def route_tiles(terrain, scenario, margin_m: float | None = None) -> list[tuple[int, int]]:
    """Tile indices within ``margin_m`` (default: the nadir half swath) of the route's legs."""
    wps = scenario.route.waypoints
    if margin_m is None:
        from oins.render.config import CameraConfig

        cam = getattr(scenario, "camera", None) or CameraConfig()
        h = max(w.h_m for w in wps) - terrain.config.base_height_m
        margin_m = max(h, 0.0) * math.tan(math.radians(cam.hfov_deg) / 2.0)
    lat = np.radians([w.lat_deg for w in wps])
    lon = np.radians([w.lon_deg for w in wps])
    x, y = terrain.geodetic_to_plane(lat, lon)
    s = terrain.config.tile_size_m
    pts = [np.column_stack([x[:1], y[:1]])]
    for i in range(len(wps) - 1):
        n = max(int(math.ceil(math.hypot(x[i + 1] - x[i], y[i + 1] - y[i]) / (0.25 * s))), 1)
        f = np.arange(1, n + 1) / n
        pts.append(np.column_stack([x[i] + f * (x[i + 1] - x[i]), y[i] + f * (y[i + 1] - y[i])]))
    P = np.concatenate(pts)
    k = int(math.ceil(margin_m / s)) + 1
    out = set()
    for px, py in P:
        ix0, iy0 = int(math.floor(px / s)), int(math.floor(py / s))
        for ix in range(ix0 - k, ix0 + k + 1):
            for iy in range(iy0 - k, iy0 + k + 1):
                # distance from the point to the tile's square
                dx = max(ix * s - px, 0.0, px - (ix + 1) * s)
                dy = max(iy * s - py, 0.0, py - (iy + 1) * s)
                if math.hypot(dx, dy) <= margin_m:
                    out.add((ix, iy))
    return sorted(out)


def bounds_tiles(terrain, bounds) -> list[tuple[int, int]]:
    """Tile indices that cover a (lat_min, lon_min, lat_max, lon_max) degree box."""
    la0, lo0, la1, lo1 = bounds
    la = np.radians(np.linspace(la0, la1, 17))
    lo = np.radians(np.linspace(lo0, lo1, 17))
    LA, LO = np.meshgrid(la, lo)
    x, y = terrain.geodetic_to_plane(LA.ravel(), LO.ravel())
    s = terrain.config.tile_size_m
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise InputError(f"--bounds {la0},{lo0},{la1},{lo1}: the box lies too far from the terrain's origin")
    ix0, ix1 = int(math.floor(x.min() / s)), int(math.floor(x.max() / s))
    iy0, iy1 = int(math.floor(y.min() / s)), int(math.floor(y.max() / s))
    n = (ix1 - ix0 + 1) * (iy1 - iy0 + 1)
    if n > MAX_EXPORT_TILES:
        raise InputError(f"--bounds {la0},{lo0},{la1},{lo1}: covers {n} tiles, at most {MAX_EXPORT_TILES}: "
                         "give a smaller box")
    return [(ix, iy) for ix in range(ix0, ix1 + 1) for iy in range(iy0, iy1 + 1)]


def vertex_colors(tile) -> np.ndarray:
    """(V, 4) uint8 colours of a tile's vertices: the texture's mean over each vertex's cell."""
    import cv2

    tex = tile.texture
    n = int(round(math.sqrt(tile.n_grid)))
    small = cv2.resize(tex, (n, n), interpolation=cv2.INTER_AREA)  # row 0 = north
    rgb = small[::-1].reshape(-1, 3)  # vertex rows run northwards
    return np.column_stack([rgb, np.full(len(rgb), 255, np.uint8)])


def export_terrain(terrain, indices, out: str | Path) -> dict:
    """Write the tiles ``indices`` of ``terrain`` (a :class:`oins.terrain.tiles.TerrainModel`) to ``out``.

    Returns a summary: ``tiles``, ``vertices``, ``faces``, ``origin_lat_deg``, ``origin_lon_deg``,
    ``bounds_enu_m`` ((2, 3) min / max in the local ENU frame), ``format``.
    """
    import trimesh
    from PIL import Image

    fmt = check_export_path(out)
    if not indices:
        raise InputError("terrain export: no tiles selected")
    if len(indices) > MAX_EXPORT_TILES:
        raise InputError(f"terrain export: {len(indices)} tiles selected, at most {MAX_EXPORT_TILES}: "
                         "give a smaller --bounds")
    s = terrain.config.tile_size_m
    ixs = [i for i, _ in indices]
    iys = [j for _, j in indices]
    xc = 0.5 * (min(ixs) + max(ixs) + 1) * s
    yc = 0.5 * (min(iys) + max(iys) + 1) * s
    lat0, lon0 = (float(np.asarray(v).ravel()[0]) for v in terrain.plane_to_geodetic(xc, yc))
    origin = np.array(earth.geodetic_to_ecef(lat0, lon0, 0.0, terrain.ellipsoid), dtype=np.float64)
    C_en = earth.C_en(lat0, lon0)
    meshes = []
    for ix, iy in indices:
        tile = terrain.tile(ix, iy)
        # the surface only: the skirt under the tile edges is a rendering device (no cracks)
        ng = tile.n_grid
        faces = tile.faces[np.all(tile.faces < ng, axis=1)]
        v_n = (tile.vertices_e_m()[:ng] - origin) @ C_en  # ENU at the origin
        if fmt == ".glb":
            visual = trimesh.visual.TextureVisuals(uv=tile.uv[:ng], image=Image.fromarray(tile.texture))
            v = np.column_stack([v_n[:, 0], v_n[:, 2], -v_n[:, 1]])  # glTF is Y-up
            meshes.append((f"tile_{ix}_{iy}", trimesh.Trimesh(v, faces, visual=visual, process=False)))
        else:
            meshes.append((f"tile_{ix}_{iy}", trimesh.Trimesh(v_n, faces, vertex_colors=vertex_colors(tile),
                                                              process=False)))
    summary_v = sum(len(m.vertices) for _, m in meshes)
    summary_f = sum(len(m.faces) for _, m in meshes)
    allv = np.concatenate([m.vertices for _, m in meshes])
    if fmt == ".glb":
        allv = np.column_stack([allv[:, 0], -allv[:, 2], allv[:, 1]])
    extras = {"origin_lat_deg": math.degrees(lat0), "origin_lon_deg": math.degrees(lon0), "frame": "ENU, m",
              "tiles": [list(i) for i in indices]}
    from oins import io

    with io.atomic_path(Path(out)) as tmp:
        if fmt == ".glb":
            scene = trimesh.Scene()
            for name, m in meshes:
                scene.add_geometry(m, geom_name=name, node_name=name)
            scene.metadata.update(extras)
            data = scene.export(file_type="glb")
        else:
            mesh = trimesh.util.concatenate([m for _, m in meshes])
            data = mesh.export(file_type=fmt[1:])
        Path(tmp).write_bytes(data if isinstance(data, bytes) else data.encode())
    return {"tiles": len(indices), "vertices": int(summary_v), "faces": int(summary_f),
            "origin_lat_deg": math.degrees(lat0), "origin_lon_deg": math.degrees(lon0),
            "bounds_enu_m": np.stack([allv.min(axis=0), allv.max(axis=0)]), "format": fmt}
