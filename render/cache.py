"""Disk cache of rendered frames, shared by runs (a sweep over seeds and IMU grades renders each frame once).

What is cached
    The CLEAN render of a camera pose: colour (H, W, 3) uint8 and, when asked for, the
    z-depth (H, W) float32, lit by the sun. The air (haze), the motion (blur, rolling shutter)
    and the sensor (exposure, shot and read noise) and the image effects (noise, blur, JPEG)
    depend on the depth, the truth's motion and the run seed: they are applied after the cache
    (:meth:`oins.render.renderer.ScenarioRenderer.render`), never stored.
Key
    SHA-256 of everything the clean image depends on: :data:`RENDER_VERSION`, the source
    code of ``oins.render`` and ``oins.terrain`` (any edit there invalidates the cache), the
    GL stack (pyrender, PyOpenGL, the OpenGL vendor / renderer / version strings), the
    terrain (its ``[terrain]`` keys but ``max_tiles``, its seed, texel size, plane origin,
    ellipsoid, and the contents of a DEM or orthophoto file), the true camera's size,
    intrinsics and distortion, the render settings (near / far planes, backend, flags), the
    ``[light]`` keys and (with ``model = "sun"``) the sun's time grid point
    (:meth:`~oins.render.renderer.ScenarioRenderer.sun_time_utc`), and
    the exact float64 bits of the camera pose (``cam_pos_e_m``, ``C_ec``). The pose is the
    renderer's only per-frame input, so it stands for the route, the frame time and the
    camera mount: a change of the trajectory generator can never serve a stale frame.
Layout and format
    ``DIR/<k[:2]>/<k>.npz`` (``k`` the hex key): an uncompressed ``np.savez`` archive with
    ``key`` (the hex key again), ``rgb_zstd`` (the colour's three planes, each row's
    differences modulo 256) and, if stored, ``depth_zstd`` (the float32 depth's bits, each
    row's differences modulo 2**32, split into four byte planes), both Zstandard level 1
    (pyarrow's codec): lossless, about 5 ms of CPU to write a 640 x 480 frame with its depth
    where PNG + deflate took 26 ms (the first flight of a route writes every frame). About
    540 kB colour + 480 kB depth per 640 x 480 frame of the default terrain.
Concurrency and integrity
    A file is written to a temporary name in its folder and renamed into place (atomic on
    POSIX), so concurrent runs may share a folder; two runs missing the same frame write
    identical bytes. A read checks the zip CRCs, the stored key, the PNG and the array
    sizes; a file failing any check is reported (warning), removed and rendered again.
Location
    ``--frame-cache DIR`` of ``oins fly``, else the environment variable ``OINS_FRAME_CACHE``,
    else ``$XDG_CACHE_HOME/oins/frames`` (``~/.cache/oins/frames``); ``--no-frame-cache`` or
    ``OINS_FRAME_CACHE=off`` switch it off (:func:`resolve_cache_dir`).
"""

from __future__ import annotations

import functools
import hashlib
import io as _io
import json
import logging
import os
import zipfile
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa

from oins import io
from oins.errors import InputError

log = logging.getLogger(__name__)

#: Bump when a change outside ``oins.render`` / ``oins.terrain`` (whose sources are hashed
#: into every key) changes the rendered pixels.
RENDER_VERSION = 1

#: Environment variable naming the cache folder (``off`` or empty: no cache).
CACHE_ENV = "OINS_FRAME_CACHE"

_OFF = ("", "off", "none", "0", "false", "no")


def default_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/oins/frames``, or ``~/.cache/oins/frames``."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "oins" / "frames"


def resolve_cache_dir(option: str | os.PathLike | None = None, disabled: bool = False) -> Path | None:
    """The cache folder a command uses: ``option`` (``--frame-cache``), else ``$OINS_FRAME_CACHE``,
    else :func:`default_cache_dir`; None when ``disabled`` (``--no-frame-cache``) or switched off
    by the environment variable (``off``, empty)."""
    if disabled:
        return None
    if option is not None:
        return Path(option).expanduser()
    env = os.environ.get(CACHE_ENV)
    if env is not None:
        return None if env.strip().lower() in _OFF else Path(env).expanduser()
    return default_cache_dir()


@dataclass
class CacheStats:
    """Counts of one renderer's cache use (not reproducible results: they depend on what
    earlier runs left in the folder)."""

    hits: int = 0
    misses: int = 0
    rejected: int = 0  #: unreadable or corrupt files (removed and rendered again)
    written: int = 0
    write_errors: int = 0

    def as_dict(self) -> dict:
        return asdict(self)


#: The archive members of the colour and the depth (see the module docstring).
RGB_MEMBER, DEPTH_MEMBER = "rgb_zstd", "depth_zstd"


@functools.cache
def _zstd() -> pa.Codec:
    return pa.Codec("zstd", compression_level=1)


def encode_rgb(rgb: np.ndarray) -> bytes:
    """The ``rgb_zstd`` member of a colour image (H, W, 3) uint8."""
    planes = np.ascontiguousarray(np.moveaxis(np.asarray(rgb, np.uint8), 2, 0))
    d = planes.copy()
    d[:, :, 1:] -= planes[:, :, :-1]  # modulo 256
    return _zstd().compress(d, asbytes=True)


def decode_rgb(b, shape: tuple[int, int]) -> np.ndarray:
    """The (H, W, 3) uint8 colour of an ``rgb_zstd`` member; ``shape`` = (H, W)."""
    d = np.frombuffer(_zstd().decompress(b, 3 * shape[0] * shape[1], asbytes=True), np.uint8)
    planes = np.cumsum(d.reshape(3, *shape), axis=2, dtype=np.uint8)
    return np.ascontiguousarray(np.moveaxis(planes, 0, 2))


def encode_depth(depth_m: np.ndarray) -> bytes:
    """The ``depth_zstd`` member of a depth map (H, W) float32."""
    bits = np.ascontiguousarray(depth_m, dtype="<f4").view("<u4")
    d = bits.copy()
    d[:, 1:] -= bits[:, :-1]  # modulo 2**32
    return _zstd().compress(np.ascontiguousarray(d.view(np.uint8).reshape(-1, 4).T), asbytes=True)


def decode_depth(b, shape: tuple[int, int]) -> np.ndarray:
    """The (H, W) float32 depth of a ``depth_zstd`` member; ``shape`` = (H, W)."""
    n = shape[0] * shape[1]
    planes = np.frombuffer(_zstd().decompress(b, 4 * n, asbytes=True), np.uint8).reshape(4, n)
    d = np.ascontiguousarray(planes.T).view("<u4").reshape(shape)
    return np.cumsum(d, axis=1, dtype="<u4").view("<f4").astype(np.float32, copy=False)


class CorruptEntry(Exception):
    """A cache file that fails a check (internal: turned into a warning and a re-render)."""


class FrameCache:
    """A folder of cached clean renders (see the module docstring).

    Parameters
    ----------
    root : the folder (created if missing; must be writable)
    option : the name to give in errors (e.g. ``"--frame-cache"``)

    Raises
    ------
    oins.errors.InputError
        The folder cannot be created or written (before any rendering).
    """

    def __init__(self, root: str | os.PathLike, option: str = "--frame-cache"):
        self.root = Path(root).expanduser()
        try:
            self.root.mkdir(parents=True, exist_ok=True)
            probe = self.root / f".probe.{os.getpid()}"
            probe.write_bytes(b"")
            probe.unlink()
        except OSError as exc:
            raise InputError(f"{option} {self.root}: cannot write there ({exc.strerror or exc})") from None
        self.stats = CacheStats()
        self._warned_write = False

    def path(self, key: str) -> Path:
        return self.root / key[:2] / f"{key}.npz"

    # -- read -------------------------------------------------------------------------------------
    def get(self, key: str, shape: tuple[int, int], depth: bool) -> tuple[np.ndarray, np.ndarray | None] | None:
        """The cached ``(rgb (H, W, 3) uint8, depth (H, W) float32 or None)`` of ``key``, or None
        (a miss: no file, no depth stored though ``depth`` is asked for, or a corrupt file).

        ``shape`` = (H, W) expected.
        """
        p = self.path(key)
        try:
            with np.load(p, allow_pickle=False) as z:
                names = set(z.files)
                if depth and DEPTH_MEMBER not in names:
                    self.stats.misses += 1
                    return None
                rgb, dep = self._decode(z, key, shape, depth)
        except FileNotFoundError:
            self.stats.misses += 1
            return None
        except (CorruptEntry, OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, pa.ArrowException) as exc:
            log.warning("frame cache: %s is corrupt (%s); rendering the frame again", p, exc)
            self.stats.rejected += 1
            self.stats.misses += 1
            try:
                p.unlink()
            except OSError:
                pass
            return None
        self.stats.hits += 1
        return rgb, dep

    @staticmethod
    def _decode(z, key: str, shape: tuple[int, int], depth: bool):
        stored = bytes(z["key"]).decode("ascii", "replace")
        if stored != key:
            raise CorruptEntry(f"holds key {stored[:12]}..., expected {key[:12]}...")
        rgb = decode_rgb(z[RGB_MEMBER], shape)
        dep = decode_depth(z[DEPTH_MEMBER], shape) if depth else None
        return rgb, dep

    # -- write ------------------------------------------------------------------------------------
    def put(self, key: str, rgb: np.ndarray, depth_m: np.ndarray | None) -> None:
        """Store a clean render (atomically). A failed write is a warning, never an error: the
        run goes on without caching that frame."""
        members = {"key": np.frombuffer(key.encode("ascii"), np.uint8),
                   RGB_MEMBER: np.frombuffer(encode_rgb(rgb), np.uint8)}
        if depth_m is not None:
            members[DEPTH_MEMBER] = np.frombuffer(encode_depth(depth_m), np.uint8)
        buf = _io.BytesIO()
        np.savez(buf, **members)
        try:
            # a cache file is not an output of the run: keep it out of the run's manifest
            with io.recording(lambda _p: None), io.atomic_path(self.path(key)) as tmp:
                tmp.write_bytes(buf.getvalue())
        except OSError as exc:
            self.stats.write_errors += 1
            if not self._warned_write:
                log.warning("frame cache: cannot write %s (%s); going on without caching", self.path(key),
                            exc.strerror or exc)
                self._warned_write = True
            return
        self.stats.written += 1


def digest_json(obj) -> str:
    """SHA-256 hex of ``obj`` as canonical JSON (sorted keys, exact float repr)."""
    return hashlib.sha256(json.dumps(obj, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def file_digest(path: str | os.PathLike) -> str:
    """SHA-256 hex of a file's bytes (a DEM or orthophoto in the key)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


#: Modules of ``oins.terrain`` that rendering never imports (the truth's ray caster, the realism
#: benchmark's spectrum; tested): they cannot change a pixel, so they stay out of
#: :func:`code_digest` and editing them keeps the cached frames. (``onboard_map`` stays in: the
#: scenario schema imports its ``[height_map]`` section.)
PIXEL_FREE_MODULES = frozenset({"oins.terrain.raycast", "oins.terrain.spectrum"})


@functools.cache
def code_digest() -> str:
    """SHA-256 of the source files of ``oins.render`` and ``oins.terrain`` but
    :data:`PIXEL_FREE_MODULES` (computed once)."""
    import oins.render
    import oins.terrain

    h = hashlib.sha256()
    for pkg in (oins.render, oins.terrain):
        root = Path(pkg.__file__).parent
        for f in sorted(root.glob("*.py")):
            if f"{pkg.__name__}.{f.stem}" in PIXEL_FREE_MODULES:
                continue
            h.update(f"{pkg.__name__}/{f.name}\0".encode())
            h.update(f.read_bytes())
    return h.hexdigest()


def pose_key(static_digest: str, cam_pos_e_m: np.ndarray, C_ec: np.ndarray) -> str:
    """The key of one frame: the renderer's static digest and the pose's float64 bits."""
    h = hashlib.sha256(static_digest.encode())
    h.update(np.ascontiguousarray(cam_pos_e_m, dtype="<f8").tobytes())
    h.update(np.ascontiguousarray(C_ec, dtype="<f8").tobytes())
    return h.hexdigest()
