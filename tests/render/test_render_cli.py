"""``oins render`` and the render stage of ``oins fly`` on a cheap scenario."""

import numpy as np
import pytest

from oins.cli import main


def test_render_command_writes_png_and_depth(cheap_toml, tmp_path, capsys):
    import cv2

    out, depth = tmp_path / "f.png", tmp_path / "d.npy"
    assert main(["render", str(cheap_toml), "--time", "10", "--out", str(out), "--depth", str(depth)]) == 0
    img = cv2.imread(str(out))
    d = np.load(depth)
    assert img.shape == (120, 160, 3) and d.shape == (120, 160) and d.dtype == np.float32
    assert (d > 3000).all() and (d < 4000).all()
    assert "wrote" in capsys.readouterr().out


@pytest.mark.parametrize("args, msg", [
    (["--time", "1e6"], "after the end"),
    (["--time", "1", "--out-suffix", ".txt"], "suffix"),
])
def test_render_command_bad_input(cheap_toml, tmp_path, capsys, args, msg):
    suffix = ".png"
    if "--out-suffix" in args:
        suffix = args[-1]
        args = args[:-2]
    rc = main(["render", str(cheap_toml), *args, "--out", str(tmp_path / f"x{suffix}")])
    assert rc == 2 and msg in capsys.readouterr().err


def test_render_stage_previews(cheap_toml, tmp_path):
    import dataclasses

    from oins.render.stage import stage_render
    from oins.scenarios.runner import RunContext
    from oins.scenarios.schema import load_scenario
    from oins.scenarios.trajectory import generate

    sc = load_scenario(cheap_toml)
    ctx = RunContext(scenario=sc, seed=sc.seed, out_dir=tmp_path)
    ctx.truth = generate(dataclasses.replace(sc.route.spec(), time_step_s=0.1), duration_s=20.0)
    stage_render(ctx)
    try:
        m = ctx.metrics["render"]
        assert m["frames"] == 41 and m["width_px"] == 160 and m["preview_frames"] == [0, 40]
        assert (tmp_path / "frames" / "frame_00040.png").exists() and (tmp_path / "frames" / "depth_00000.npy").exists()
        assert len(ctx.products["frame_times_s"]) == 41
    finally:
        ctx.products["renderer"].close()
