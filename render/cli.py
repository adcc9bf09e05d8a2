"""``oins render SCENARIO --time T --out frame.png [--depth depth.npy]``: render one frame."""

from __future__ import annotations

import logging
import math
from pathlib import Path

from oins.cliargs import add_set_option
from oins.cliargs import nonneg_float as _nonneg_float
from oins.cliargs import nonneg_int as _nonneg_int
from oins.cliargs import number
from oins.cliargs import out_path as _out_path

log = logging.getLogger(__name__)
_pos_int = number(int, 16)

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


def write_image(path, rgb) -> None:
    """Write an (H, W, 3) uint8 RGB image atomically; the format follows the suffix (.png, .jpg)."""
    import cv2

    from oins import io
    from oins.errors import InputError

    path = Path(path)
    ok, buf = cv2.imencode(path.suffix, rgb[:, :, ::-1]) if path.suffix.lower() in IMAGE_SUFFIXES else (False, None)
    if not ok:
        raise InputError(f"{path}: cannot write an image with suffix {path.suffix!r} (use .png or .jpg)")
    with io.atomic_path(path) as tmp:
        tmp.write_bytes(buf.tobytes())


def _cmd_render(args) -> int:
    import dataclasses

    import numpy as np

    from oins import io
    from oins.errors import InputError, ValidationError
    from oins.render.renderer import ScenarioRenderer
    from oins.scenarios.preflight import check_scenario
    from oins.scenarios.schema import load_scenario
    from oins.scenarios.trajectory import generate

    sc = load_scenario(args.scenario, args.set)
    out = Path(args.out)
    if out.suffix.lower() not in IMAGE_SUFFIXES:
        raise InputError(f"{args.out}: cannot write an image with suffix {out.suffix!r} (use .png or .jpg)")
    if not (math.isfinite(args.time) and args.time >= 0):
        raise ValidationError("--time", "a finite number of seconds >= 0", args.time)
    if args.width is not None or args.height is not None:
        sc = _with_camera_size(sc, args.width, args.height)
    # every input and output before any work: a depth path that cannot be written must not
    # leave the PNG written
    check_scenario(sc, "render", duration_s=args.time + 1.0)
    io.check_output(out, "--out", "file")
    if args.depth is not None:
        if Path(args.depth).suffix.lower() != ".npy":
            raise InputError(f"--depth {args.depth}: expected a .npy file path")
        io.check_output(args.depth, "--depth", "file")
    spec = sc.route.spec()
    # the pose is interpolated, so a coarser step than the scenario's is enough to reach T quickly
    spec = dataclasses.replace(spec, time_step_s=max(spec.time_step_s, 0.05))
    truth = generate(spec, duration_s=args.time + 2.0 * spec.time_step_s)
    if args.time > truth.t_s[-1]:
        raise InputError(f"--time {args.time} s is after the end of the flight ({truth.t_s[-1]:.1f} s)")
    renderer = ScenarioRenderer(sc, seed=args.seed)
    try:
        frame = renderer.render_time(truth, args.time)
    finally:
        renderer.close()
    write_image(out, frame.rgb)
    msg = f"wrote {out}: {frame.rgb.shape[1]}x{frame.rgb.shape[0]} at t = {args.time:.3f} s"
    if args.depth is not None:
        try:
            with io.atomic_path(Path(args.depth)) as tmp:
                with open(tmp, "wb") as fh:
                    np.save(fh, frame.depth_m)
        except OSError:
            out.unlink(missing_ok=True)  # both outputs or neither
            raise
        valid = frame.depth_m[frame.depth_m > 0]
        rng = f"{valid.min():.1f}..{valid.max():.1f} m" if valid.size else "no terrain"
        msg += f"; depth {args.depth} ({rng})"
    print(msg)
    return 0


def _with_camera_size(sc, width: int | None, height: int | None):
    """``sc`` with ``[camera]`` width/height replaced, validated like the scenario file."""
    import pydantic

    from oins.errors import ScenarioError
    from oins.render.config import CameraConfig
    from oins.schema_types import describe_error

    data = (sc.camera or CameraConfig()).model_dump()
    data.update({k: v for k, v in (("width_px", width), ("height_px", height)) if v is not None})
    try:
        cam = CameraConfig.model_validate(data)
    except pydantic.ValidationError as exc:
        text = describe_error(exc, data, prefix="camera.")
        raise ScenarioError(f"--width/--height: {text}") from None
    return sc.model_copy(update={"camera": cam})


def register(subparsers) -> None:
    """Add ``oins render`` to the CLI (see ``oins.cli.EXTRA_COMMANDS``)."""
    s = subparsers.add_parser("render", help="render one camera frame of a scenario (colour PNG, optional depth)")
    s.add_argument("scenario", help="built-in scenario name or path to a TOML file")
    s.add_argument("--time", type=_nonneg_float, required=True, help="scenario time of the frame, s")
    s.add_argument("--out", required=True, type=_out_path, help="output image (.png or .jpg)")
    s.add_argument("--depth", type=_out_path, default=None, help="also write the z-depth (H, W) float32 metres as .npy")
    s.add_argument("--seed", type=_nonneg_int, default=None, help="run seed (default: the scenario's)")
    s.add_argument("--width", type=_pos_int, default=None, help="override [camera] width_px")
    s.add_argument("--height", type=_pos_int, default=None, help="override [camera] height_px")
    add_set_option(s)
    s.set_defaults(func=_cmd_render)
