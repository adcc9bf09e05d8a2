"""``oins terrain export SCENARIO --out terrain.glb [--bounds LAT0,LON0,LAT1,LON1]``: the terrain
tiles along the route (or in a box) as a GLB, PLY or OBJ mesh (:mod:`oins.terrain.mesh_export`)."""

from __future__ import annotations

from oins.cliargs import add_set_option
from oins.cliargs import nonneg_float as _nonneg_float
from oins.cliargs import out_path as _out_path


def _cmd_export(args) -> int:
    from oins import io
    from oins.render.config import CameraConfig
    from oins.render.renderer import nadir_gsd_m
    from oins.render.camera import PinholeCamera
    from oins.scenarios.preflight import check_scenario
    from oins.scenarios.schema import load_scenario
    from oins.terrain.mesh_export import bounds_tiles, check_export_path, export_terrain, parse_bounds, route_tiles
    from oins.terrain.tiles import TerrainModel

    check_export_path(args.out)
    bounds = parse_bounds(args.bounds) if args.bounds is not None else None
    sc = load_scenario(args.scenario, args.set)
    check_scenario(sc, "render")  # the terrain files and the budget, as for a render
    io.check_output(args.out, "--out", "file")
    cam = PinholeCamera.from_config(getattr(sc, "camera", None) or CameraConfig())
    terrain = TerrainModel.from_scenario(sc, camera_gsd_m=nadir_gsd_m(cam, sc))
    light = getattr(sc, "light", None)
    # the texture as the renderer sees it: bare albedo when the renderer lights the ground
    terrain.baked_hillshade = light is not None and light.model == "baked"
    idx = bounds_tiles(terrain, bounds) if bounds is not None else route_tiles(terrain, sc, args.margin)
    summary = export_terrain(terrain, idx, args.out)
    lo, hi = summary["bounds_enu_m"]
    print(f"wrote {args.out}: {summary['tiles']} tiles, {summary['vertices']} vertices, {summary['faces']} faces; "
          f"local ENU frame at {summary['origin_lat_deg']:.6f}, {summary['origin_lon_deg']:.6f} deg "
          f"(x {lo[0]:.0f}..{hi[0]:.0f} m, y {lo[1]:.0f}..{hi[1]:.0f} m, z {lo[2]:.0f}..{hi[2]:.0f} m)")
    return 0


def register(subparsers) -> None:
    """Add ``oins terrain export`` to the CLI (see ``oins.cli.EXTRA_COMMANDS``)."""
    t = subparsers.add_parser("terrain", help="terrain tools (export the tiles as a mesh)")
    sub = t.add_subparsers(dest="terrain_command", metavar="TERRAIN_COMMAND")
    s = sub.add_parser("export", help="write the terrain tiles along the route as a .glb, .ply or .obj mesh")
    s.add_argument("scenario", help="built-in scenario name or path to a TOML file")
    s.add_argument("--out", required=True, type=_out_path, help="output mesh: .glb (textured), .ply or .obj (vertex colours)")
    s.add_argument("--bounds", default=None, metavar="LAT_MIN,LON_MIN,LAT_MAX,LON_MAX",
                   help="export the tiles covering this box (degrees) instead of the route's")
    s.add_argument("--margin", type=_nonneg_float, default=None, metavar="M",
                   help="tiles within M metres of the route (default: the camera's nadir half swath)")
    add_set_option(s)
    s.set_defaults(func=_cmd_export)
