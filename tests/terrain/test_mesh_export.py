"""`oins terrain export`: the tiles along a route as GLB / PLY / OBJ that trimesh loads back with
the expected vertex count and bounds; bad suffix and bounds refused (exit 2, nothing written)."""

import numpy as np
import pytest
import trimesh

from oins.cli import main

CHEAP_TERRAIN = """
name = "export"
seed = 3
[route]
waypoints = [
    { lat_deg = 45.00, lon_deg = 45.00, h_m = 1500.0 },
    { lat_deg = 45.00, lon_deg = 45.03, h_m = 1500.0 },
]
ground_speed_kmh = 108.0
[terrain]
tile_size_m = 1024.0
mesh_spacing_m = 64.0
texel_m = 32.0
relief_m = 300.0
[camera]
width_px = 64
height_px = 48
"""


@pytest.fixture(scope="module")
def toml(tmp_path_factory):
    p = tmp_path_factory.mktemp("export") / "export.toml"
    p.write_text(CHEAP_TERRAIN)
    return p


def _expected(toml, margin):
    from oins.scenarios.schema import load_scenario
    from oins.terrain.mesh_export import route_tiles
    from oins.terrain.tiles import TerrainModel

    sc = load_scenario(str(toml))
    t = TerrainModel.from_scenario(sc)
    idx = route_tiles(t, sc, margin)
    n = int(round(t.config.tile_size_m / t.config.mesh_spacing_m)) + 1
    h = np.concatenate([t.tile(*i, texture=False).h_m[:n * n] for i in idx])  # the surface (no skirt)
    return len(idx), n * n, h


@pytest.mark.parametrize("suffix", [".glb", ".ply", ".obj"])
def test_export_loads_back(toml, tmp_path, suffix, capsys):
    out = tmp_path / f"terrain{suffix}"
    assert main(["terrain", "export", str(toml), "--out", str(out), "--margin", "300"]) == 0
    assert "wrote" in capsys.readouterr().out
    n_tiles, per_tile, h = _expected(toml, 300.0)
    # the route runs 2.4 km east: tiles on both sides of it within 300 m
    assert n_tiles >= 3
    loaded = trimesh.load(str(out), process=False)
    if isinstance(loaded, trimesh.Scene):
        assert len(loaded.geometry) == n_tiles
        verts = np.concatenate([g.vertices for g in loaded.geometry.values()])
        assert all(isinstance(g.visual, trimesh.visual.TextureVisuals) for g in loaded.geometry.values())
        verts = np.column_stack([verts[:, 0], -verts[:, 2], verts[:, 1]])  # glTF Y-up -> ENU
    else:
        verts = loaded.vertices
        assert loaded.visual.kind == "vertex"
    assert len(verts) == n_tiles * per_tile
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    # heights above the ellipsoid, less the earth's curvature drop (< 1 m within 2 km of the origin)
    assert lo[2] == pytest.approx(h.min(), abs=1.5) and hi[2] == pytest.approx(h.max(), abs=1.5)
    # the plane box of whole tiles, centred on the frame's origin (to the projection's 1e-4 scale)
    width = hi[0] - lo[0]
    assert width == pytest.approx(round(width / 1024.0) * 1024.0, rel=2e-3)
    assert abs(lo[0] + hi[0]) < 5.0 and abs(lo[1] + hi[1]) < 5.0


def test_export_with_bounds(toml, tmp_path):
    out = tmp_path / "box.ply"
    assert main(["terrain", "export", str(toml), "--out", str(out), "--bounds", "45.0,45.0,45.005,45.005"]) == 0
    m = trimesh.load(str(out), process=False)
    assert len(m.vertices) % (17 * 17) == 0 and 1 <= len(m.vertices) // (17 * 17) <= 4


@pytest.mark.parametrize("args", [["--out", "t.stl"], ["--out", "t"], ["--out", "t.glb", "--bounds", "45,45,44,46"],
                                  ["--out", "t.glb", "--bounds", "45,45,46"], ["--out", "t.glb", "--bounds", "a,b,c,d"],
                                  ["--out", "t.glb", "--bounds", "0,0,80,170"]])
def test_bad_input_refused(toml, tmp_path, monkeypatch, args, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["terrain", "export", str(toml), *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("oins: error:") and err.count("\n") == 1
    assert not [p for p in tmp_path.iterdir() if p.name != "export.toml"]
