"""The disk cache of rendered frames (oins.render.cache): reuse across run seeds, bit-identical
frames, corrupt files re-rendered, effects applied after the cache, its location."""

import dataclasses
import json
import logging
import os

import numpy as np
import pytest

from oins.cli import main
from oins.render.cache import FrameCache, resolve_cache_dir
from oins.render.renderer import ScenarioRenderer


@pytest.fixture(scope="module")
def cheap(cheap_toml):
    from oins.scenarios.schema import load_scenario
    from oins.scenarios.trajectory import generate

    sc = load_scenario(cheap_toml)
    truth = generate(dataclasses.replace(sc.route.spec(), time_step_s=0.1), duration_s=12.0)
    return sc, truth


@pytest.fixture(scope="module")
def renderer(cheap):
    """One renderer for the module (its tiles built once); each test gives it its own cache."""
    r = ScenarioRenderer(cheap[0])
    yield r
    r.close()


def with_cache(r, folder):
    r.frame_cache = FrameCache(folder)
    return r


def test_runs_with_other_seeds_render_each_frame_once(cheap_toml, tmp_path):
    cache = tmp_path / "cache"
    runs = []
    for seed in (5, 6):
        out = tmp_path / f"run{seed}"
        # the sensor's shot and read noise are drawn per run seed (after the cache): off here, so that
        # the two runs see the same images
        assert main(["fly", str(cheap_toml), "--out", str(out), "--duration", "4", "--seed", str(seed),
                     "--frame-cache", str(cache), "--set", "camera.sensor=off"]) == 0
        runs.append(json.loads((out / "metrics.json").read_text()))
    n = runs[0]["render"]["frames"]
    assert n == 9 and runs[0]["vision"]["frames"] == n
    a, b = (r["timing"]["frame_cache"] for r in runs)
    assert a["dir"] == str(cache)
    # the first run renders every frame once (its previews are then read back by the vision stage) ...
    assert a["misses"] == a["written"] == n and a["hits"] == 2 and a["rejected"] == 0
    # ... the second, with another seed, renders none
    assert b["misses"] == 0 and b["written"] == 0 and b["hits"] == n + 2
    assert len(list(cache.rglob("*.npz"))) == n
    assert runs[0]["render"]["terrain_seed"] == runs[1]["render"]["terrain_seed"] == 4  # the file's seed
    # same frames, so the same vision figures (no IMU here: the prediction uses the true poses)
    assert runs[0]["vision"] == runs[1]["vision"]
    assert (tmp_path / "run5" / "features.parquet").read_bytes() == (tmp_path / "run6" / "features.parquet").read_bytes()
    assert not list(cache.rglob("*.tmp"))


def test_cached_frames_bit_identical_to_fresh_renders(cheap, tmp_path):
    sc, truth = cheap
    times = (0.0, 3.5, 7.0)
    fresh_r = ScenarioRenderer(sc)
    try:
        fresh = [fresh_r.render_time(truth, t) for t in times]
    finally:
        fresh_r.close()
    for rnd in range(2):  # writes, then reads
        r = ScenarioRenderer(sc, frame_cache=tmp_path)
        try:
            got = [r.render_time(truth, t) for t in times]
            st = r.frame_cache.stats
            assert (st.hits, st.misses) == ((0, 3) if rnd == 0 else (3, 0))
        finally:
            r.close()
        for f, g in zip(fresh, got):
            assert f.rgb.dtype == g.rgb.dtype and np.array_equal(f.rgb, g.rgb)
            assert g.depth_m.dtype == np.float32 and np.array_equal(f.depth_m.view(np.uint32), g.depth_m.view(np.uint32))
            assert np.array_equal(f.K, g.K) and np.array_equal(f.C_ec, g.C_ec)


def test_depth_is_stored_only_when_asked_for(cheap, tmp_path):
    """(The haze and the motion blur need the depth: both off here, so only the caller asks for it.)"""
    from oins.render.config import LightConfig

    sc, truth = cheap
    quiet = sc.model_copy(update={"camera": sc.camera.model_copy(update={"sensor": "off"}),
                                  "light": LightConfig(haze=False)})
    r = with_cache(ScenarioRenderer(quiet), tmp_path)
    try:
        a = r.render_time(truth, 2.0, depth=False)
        assert a.depth_m is None
        b = r.render_time(truth, 2.0, depth=False)  # hit
        c = r.render_time(truth, 2.0)  # the entry has no depth: rendered again, now with it
        d = r.render_time(truth, 2.0)  # hit with depth
        st = r.frame_cache.stats
        assert (st.hits, st.misses, st.written) == (2, 2, 2)
        assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.rgb, c.rgb) and np.array_equal(c.depth_m, d.depth_m)
        assert (d.depth_m > 3000).all()
    finally:
        r.close()


@pytest.mark.parametrize("damage", ["truncate", "flip", "other_key", "empty"])
def test_corrupt_file_is_rendered_again_with_a_warning(cheap, renderer, tmp_path, caplog, damage):
    truth = cheap[1]
    r = with_cache(renderer, tmp_path)
    try:
        good = r.render_time(truth, 5.0)
        key = r.frame_key(good.cam_pos_e_m, good.C_ec)
        path = r.frame_cache.path(key)
        raw = path.read_bytes()
        if damage == "truncate":
            path.write_bytes(raw[: len(raw) // 2])
        elif damage == "flip":  # a byte inside the stored colour: caught by the zip CRC
            i = raw.index(b"rgb_zstd.npy") + 2000
            path.write_bytes(raw[:i] + bytes([raw[i] ^ 0xFF]) + raw[i + 1:])
        elif damage == "other_key":  # another frame's file under this name
            other = r.render_time(truth, 9.0)
            path.write_bytes(r.frame_cache.path(r.frame_key(other.cam_pos_e_m, other.C_ec)).read_bytes())
        else:
            path.write_bytes(b"")
        with caplog.at_level(logging.WARNING, logger="oins.render.cache"):
            again = r.render_time(truth, 5.0)
        assert any("corrupt" in rec.getMessage() and str(path) in rec.getMessage() for rec in caplog.records)
        assert r.frame_cache.stats.rejected == 1
        assert np.array_equal(again.rgb, good.rgb) and np.array_equal(again.depth_m, good.depth_m)
        third = r.render_time(truth, 5.0)  # the rewritten file is good again
        assert r.frame_cache.stats.rejected == 1 and np.array_equal(third.rgb, good.rgb)
    finally:
        r.frame_cache = None


def test_image_noise_is_drawn_per_run_seed_after_the_cache(cheap, tmp_path):
    from oins.render.config import CameraConfig

    sc, truth = cheap
    from oins.render.config import LightConfig

    # the legacy additive noise alone (no haze, vignetting or electron noise): the residual is it
    noisy = sc.model_copy(update={"camera": CameraConfig(width_px=160, height_px=120, noise_sigma_dn=4.0, sensor="off",
                                                         vignetting=0.0),
                                  "light": LightConfig(haze=False)})
    frames = {}
    for seed in (1, 2, 1):
        r = ScenarioRenderer(noisy, seed=seed, frame_cache=tmp_path)
        try:
            f = r.render_time(truth, 4.0)
            clean, _ = r.render_clean(f.cam_pos_e_m, f.C_ec, depth=False)
            frames.setdefault(seed, []).append(f.rgb)
        finally:
            r.close()
    assert len(list(tmp_path.rglob("*.npz"))) == 1  # one clean frame, whatever the seed
    assert np.array_equal(frames[1][0], frames[1][1])  # same seed, same noise
    assert not np.array_equal(frames[1][0], frames[2][0])
    resid = frames[2][0].astype(float) - clean
    # 3 * 160 * 120 draws of sigma 4 (clipped at 0/255, rounded): the sample sigma within 5 %
    assert abs(resid.std() - 4.0) < 0.2 and abs(resid.mean()) < 0.1


def test_cache_location(monkeypatch, tmp_path):
    monkeypatch.delenv("OINS_FRAME_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert resolve_cache_dir() == tmp_path / "xdg" / "oins" / "frames"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert resolve_cache_dir() == tmp_path / "home" / ".cache" / "oins" / "frames"
    monkeypatch.setenv("OINS_FRAME_CACHE", str(tmp_path / "env"))
    assert resolve_cache_dir() == tmp_path / "env"
    assert resolve_cache_dir(tmp_path / "opt") == tmp_path / "opt"  # --frame-cache wins
    assert resolve_cache_dir(tmp_path / "opt", disabled=True) is None  # --no-frame-cache
    monkeypatch.setenv("OINS_FRAME_CACHE", "off")
    assert resolve_cache_dir() is None


def test_no_frame_cache_and_unwritable_folder(cheap_toml, tmp_path, monkeypatch, capsys):
    env_cache = tmp_path / "env-cache"
    monkeypatch.setenv("OINS_FRAME_CACHE", str(env_cache))
    out = tmp_path / "run"
    assert main(["fly", str(cheap_toml), "--out", str(out), "--duration", "1", "--no-frame-cache"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["timing"]["frame_cache"]["dir"] is None and not env_cache.exists()
    # a folder that cannot be made: one line, exit 2, nothing written
    blocker = tmp_path / "file"
    blocker.write_text("x")
    capsys.readouterr()
    rc = main(["fly", str(cheap_toml), "--out", str(tmp_path / "o2"), "--frame-cache", str(blocker / "sub")])
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert rc == 2 and len(lines) == 1 and "--frame-cache" in lines[0] and str(blocker / "sub") in lines[0]
    assert not (tmp_path / "o2").exists()
    with pytest.raises(Exception, match="cannot write"):
        FrameCache(blocker / "sub")


def test_rendering_a_frame_never_imports_the_modules_left_out_of_the_code_digest(tmp_path):
    """The frame cache's key leaves out :data:`oins.render.cache.PIXEL_FREE_MODULES`: a fresh
    process that renders a frame (sun, sensor, a tile built from scratch) must not import them."""
    import subprocess
    import sys

    from oins.render import cache

    code = (
        "import sys, dataclasses\n"
        "from oins.scenarios.schema import load_scenario\n"
        "from oins.scenarios.trajectory import generate\n"
        "from oins.render.renderer import ScenarioRenderer\n"
        "sc = load_scenario('demo')\n"
        "truth = generate(dataclasses.replace(sc.route.spec(), time_step_s=0.5), duration_s=3.0)\n"
        "r = ScenarioRenderer(sc)\n"
        "f = r.render_time(truth, 1.0)\n"
        "r.close()\n"
        "assert f.rgb.std() > 0\n"
        "print(','.join(sorted(m for m in sys.modules if m.startswith('oins.'))))\n"
    )
    env = dict(os.environ, OINS_TILE_CACHE="off", OINS_FRAME_CACHE="off")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    loaded = set(out.stdout.strip().splitlines()[-1].split(","))
    assert "oins.terrain.texture" in loaded and "oins.render.renderer" in loaded
    assert not (loaded & cache.PIXEL_FREE_MODULES), loaded & cache.PIXEL_FREE_MODULES
    assert all(m.rsplit(".", 1)[0] in ("oins.render", "oins.terrain") for m in cache.PIXEL_FREE_MODULES)


def test_stored_colour_and_depth_come_back_bit_for_bit():
    """The archive's codecs (row differences, byte planes, Zstandard) are lossless for any
    content: white noise (differences wrap modulo 256 and 2**32), steps, and every special float
    (0, -0, inf, nan payloads, denormals) compared as bits."""
    from oins.render.cache import decode_depth, decode_rgb, encode_depth, encode_rgb

    rng = np.random.default_rng(3)
    rgb = rng.integers(0, 256, (37, 53, 3), dtype=np.uint8)
    rgb[5] = 255
    rgb[6] = 0
    bits = rng.integers(0, 2**32, (37, 53), dtype=np.uint64).astype(np.uint32)
    special = np.array([0.0, -0.0, np.inf, -np.inf, np.nan, 1e-45, 3.4e38, 4000.0], np.float32).view(np.uint32)
    bits[0, :8] = special
    bits[1, :] = np.float32(5123.25).view(np.uint32)
    depth = bits.view(np.float32)
    back_rgb = decode_rgb(encode_rgb(rgb), rgb.shape[:2])
    back_depth = decode_depth(encode_depth(depth), depth.shape)
    assert back_rgb.dtype == np.uint8 and back_rgb.flags.c_contiguous and np.array_equal(back_rgb, rgb)
    assert back_depth.dtype == np.float32 and np.array_equal(back_depth.view(np.uint32), bits)
    with pytest.raises(OSError):  # a wrong size or a cut member is refused, never reshaped
        decode_rgb(encode_rgb(rgb), (37, 54))
    with pytest.raises(OSError):
        decode_depth(encode_depth(depth)[:-5], depth.shape)
