"""Disk cache of built terrain tiles (mesh and texture), shared by runs.

A tile takes about 0.5 s of CPU to build at 4 m texels (the texture's noise octaves,
parcels, crowns); a tile read back from this cache takes a few milliseconds.

Key
    SHA-256 of everything a tile depends on: :data:`TILE_CACHE_VERSION`, the source code
    of ``oins.terrain`` (any edit there invalidates the cache), the ``[terrain]`` keys
    but ``max_tiles``, the terrain seed, the texel size, the plane origin (float64 bits),
    the ellipsoid (a, f bits), the bytes of a DEM or orthophoto file (SHA-256), the tile
    index and what is stored (``mesh`` or ``texture``).
Layout and format
    ``DIR/<k[:2]>/<k>.npz``: an uncompressed ``np.savez`` of the arrays (the texture as
    PNG bytes, lossless). Written to a temporary name and renamed (atomic on POSIX), so
    concurrent runs may share a folder; a file that does not load is removed and the tile
    built again.
Location
    The environment variable ``OINS_TILE_CACHE`` (a folder; ``off`` or empty: no cache),
    else ``$XDG_CACHE_HOME/oins/tiles`` (``~/.cache/oins/tiles``).
"""

from __future__ import annotations

import functools
import hashlib
import io as _io
import json
import logging
import os
import zipfile
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

#: Bump when a change outside ``oins.terrain`` changes the tiles.
TILE_CACHE_VERSION = 1
#: Environment variable naming the cache folder (``off`` or empty: no cache).
CACHE_ENV = "OINS_TILE_CACHE"
_OFF = ("", "off", "none", "0", "no", "false")


def resolve_tile_cache_dir() -> Path | None:
    """``$OINS_TILE_CACHE``, else ``$XDG_CACHE_HOME/oins/tiles``; None when switched off."""
    env = os.environ.get(CACHE_ENV)
    if env is not None:
        return None if env.strip().lower() in _OFF else Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "oins" / "tiles"


@functools.cache
def terrain_code_digest() -> str:
    """SHA-256 of the source files of ``oins.terrain`` (computed once)."""
    import oins.terrain

    h = hashlib.sha256()
    for f in sorted(Path(oins.terrain.__file__).parent.glob("*.py")):
        h.update(f"{f.name}\0".encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def terrain_key_material(terrain) -> dict:
    """Everything but the tile index that a tile of ``terrain`` (a TerrainModel) depends on."""
    cfg = terrain.config.model_dump(mode="json")
    cfg.pop("max_tiles", None)
    files = {}
    for name in ("dem_path", "orthophoto_path"):
        if cfg.get(name):
            with open(cfg[name], "rb") as fh:
                files[name] = hashlib.file_digest(fh, "sha256").hexdigest()
    e = terrain.ellipsoid
    return {"version": TILE_CACHE_VERSION, "code": terrain_code_digest(), "config": cfg, "files": files,
            "seed": terrain.seed, "texel_m": float(terrain.texel_m).hex(),
            "origin_rad": [terrain.origin_lat_rad.hex(), terrain.origin_lon_rad.hex()],
            "ellipsoid": [float(e.a_m).hex(), float(e.f).hex()]}


class TileCache:
    """Tile arrays on disk under ``root`` (see the module notes); ``static`` is the terrain's key material."""

    def __init__(self, root, static: dict):
        self.root = Path(root)
        self._static = hashlib.sha256(json.dumps(static, sort_keys=True, separators=(",", ":")).encode()).hexdigest()
        self.hits = 0
        self.misses = 0

    def _path(self, index, kind: str) -> Path:
        k = hashlib.sha256(f"{self._static}/{int(index[0])}/{int(index[1])}/{kind}".encode()).hexdigest()
        return self.root / k[:2] / f"{k}.npz"

    def get(self, index, kind: str) -> dict | None:
        """The arrays stored for tile ``index`` and ``kind``, or None."""
        p = self._path(index, kind)
        if not p.is_file():
            self.misses += 1
            return None
        try:
            with np.load(p, allow_pickle=False) as z:
                out = {k: z[k] for k in z.files}
            if "texture_png" in out:
                import cv2

                bgr = cv2.imdecode(out.pop("texture_png"), cv2.IMREAD_COLOR)
                if bgr is None:
                    raise ValueError("bad PNG")
                out["texture"] = np.ascontiguousarray(bgr[:, :, ::-1])
        except (OSError, ValueError, KeyError, zipfile.BadZipFile) as exc:
            log.warning("tile cache %s: unreadable (%s), removed", p, exc)
            p.unlink(missing_ok=True)
            self.misses += 1
            return None
        self.hits += 1
        return out

    def put(self, index, kind: str, arrays: dict) -> None:
        """Store arrays for tile ``index`` and ``kind`` (a ``texture`` (n, n, 3) uint8 goes in as PNG)."""
        p = self._path(index, kind)
        arrays = dict(arrays)
        if "texture" in arrays:
            import cv2

            ok, buf = cv2.imencode(".png", np.ascontiguousarray(arrays.pop("texture")[:, :, ::-1]))
            if not ok:
                return
            arrays["texture_png"] = buf
        try:
            p.parent.mkdir(parents=True, exist_ok=True)
            bio = _io.BytesIO()
            np.savez(bio, **arrays)
            tmp = p.with_name(f".{p.name}.{os.getpid()}.tmp")
            tmp.write_bytes(bio.getvalue())
            os.replace(tmp, p)
        except OSError as exc:  # a full or read-only disk: the run goes on without caching
            log.warning("tile cache %s: cannot write (%s)", p, exc)
