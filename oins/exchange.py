"""Trajectory files other tools read: TUM (evo, rpg tools), GeoJSON (RFC 7946) and KML.

- **TUM**: one pose a line, ``t x y z qx qy qz qw`` (space separated, scalar-last Hamilton
  quaternion of the body-to-frame rotation), here in one local ENU frame (x east, y north,
  z up, metres) whose origin and ellipsoid are stated in the ``#`` header lines
  (``evo_ape tum truth.tum estimate.tum`` reads them). The body frame is oins' (x right
  wing, y nose, z up).
- **GeoJSON** (RFC 7946): a FeatureCollection; positions are ``[lon, lat, h]`` in degrees
  and metres on WGS-84 (a PZ-90.11 run is transformed with :func:`oins.earth.pz90_to_wgs84`).
- **KML** 2.2: one Placemark a track (``LineString``, ``altitudeMode`` absolute) and one a
  point event. KML's altitude is above mean sea level; oins writes ellipsoidal heights, so
  Google Earth draws them off by the geoid undulation (tens of metres), as said in the file.
"""

from __future__ import annotations

import json
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from oins import earth, io
from oins.rotations import quat_from_dcm


@dataclass
class Track:
    """A geodetic track: ``t_s`` (K,) s; ``lat_rad``, ``lon_rad``, ``h_m`` (K,) on ``ellipsoid``;
    ``q_nb_wxyz`` (K, 4) body-to-local-ENU attitude (optional for GeoJSON/KML)."""

    name: str
    t_s: np.ndarray
    lat_rad: np.ndarray
    lon_rad: np.ndarray
    h_m: np.ndarray
    ellipsoid: earth.Ellipsoid
    q_nb_wxyz: np.ndarray | None = None
    properties: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class EnuOrigin:
    """Origin of a local ENU frame: geodetic ``lat_rad``, ``lon_rad``, ``h_m`` on ``ellipsoid``."""

    lat_rad: float
    lon_rad: float
    h_m: float
    ellipsoid: earth.Ellipsoid

    def header(self) -> list[str]:
        """``#`` lines stating the frame (for TUM files)."""
        return [
            f"frame: local ENU (x east, y north, z up; m) tangent at lat {np.degrees(self.lat_rad):.9f} deg, "
            f"lon {np.degrees(self.lon_rad):.9f} deg, h {self.h_m:.3f} m on {self.ellipsoid.name}",
            "body: x right wing, y nose, z up; q = Hamilton body-to-frame rotation, scalar last",
        ]


def local_poses(track: Track, origin: EnuOrigin) -> tuple[np.ndarray, np.ndarray]:
    """Positions (K, 3) m and attitudes ``q_wxyz`` (K, 4) of ``track`` in the ENU frame of ``origin``.

    The position is the exact ECEF difference rotated into the origin's ENU axes (no flat-Earth
    approximation); the attitude is ``C_0b = C_0e C_en(lat, lon) C_nb``.
    """
    ell = origin.ellipsoid
    x, y, z = earth.geodetic_to_ecef(track.lat_rad, track.lon_rad, track.h_m, ell)
    e, n, u = earth.ecef_to_enu(x, y, z, origin.lat_rad, origin.lon_rad, origin.h_m, ell)
    pos = np.column_stack([e, n, u])
    if track.q_nb_wxyz is None:
        return pos, np.tile([1.0, 0.0, 0.0, 0.0], (len(pos), 1))
    from oins.rotations import dcm_from_quat

    C_0e = earth.C_en(origin.lat_rad, origin.lon_rad).T
    C_en = earth.C_en(track.lat_rad, track.lon_rad)
    C_0b = np.einsum("ij,kjl,klm->kim", C_0e, C_en, dcm_from_quat(track.q_nb_wxyz))
    return pos, quat_from_dcm(C_0b)


def write_tum(path: str | os.PathLike, track: Track, origin: EnuOrigin, comment: Sequence[str] = ()) -> None:
    """Write ``track`` as a TUM trajectory in the ENU frame of ``origin`` (atomically)."""
    pos, q = local_poses(track, origin)
    lines = [f"# {c}" for c in (*comment, *origin.header(), "columns: t_s x_m y_m z_m qx qy qz qw")]
    rows = np.column_stack([track.t_s, pos, q[:, 1:], q[:, :1]])
    body = "\n".join(" ".join([f"{r[0]:.6f}", *(f"{v:.6f}" for v in r[1:4]), *(f"{v:.12f}" for v in r[4:])])
                     for r in rows)
    io.write_text_atomic(path, "\n".join(lines) + "\n" + body + ("\n" if len(rows) else ""))


def wgs84_lon_lat_h(track: Track) -> np.ndarray:
    """(K, 3) ``[lon_deg, lat_deg, h_m]`` on WGS-84 (RFC 7946's datum)."""
    lat, lon, h = track.lat_rad, track.lon_rad, track.h_m
    if track.ellipsoid.name != earth.WGS84.name:
        xyz = np.column_stack(earth.geodetic_to_ecef(lat, lon, h, track.ellipsoid))
        lat, lon, h = earth.ecef_to_geodetic(*earth.pz90_to_wgs84(xyz).T, earth.WGS84)
    return np.column_stack([np.degrees(lon), np.degrees(lat), h])


def _coords(track: Track) -> list[list[float]]:
    # 1e-7 deg is about 1 cm: beyond the tracks' accuracy, within RFC 7946's advice on precision
    return [[round(float(a), 8), round(float(b), 8), round(float(c), 3)] for a, b, c in wgs84_lon_lat_h(track)]


def write_geojson(path: str | os.PathLike, tracks: Sequence[Track], points: Sequence[dict] = (),
                  properties: dict | None = None) -> None:
    """Write tracks (LineString features) and point events as an RFC 7946 FeatureCollection.

    ``points``: dicts with ``lat_deg``, ``lon_deg``, ``h_m`` (WGS-84) and any further properties.
    """
    feats = []
    for tr in tracks:
        props = {"name": tr.name, "t_start_s": float(tr.t_s[0]) if len(tr.t_s) else None,
                 "t_end_s": float(tr.t_s[-1]) if len(tr.t_s) else None, **tr.properties}
        feats.append({"type": "Feature", "properties": props,
                      "geometry": {"type": "LineString", "coordinates": _coords(tr)}})
    for p in points:
        props = {k: v for k, v in p.items() if k not in ("lat_deg", "lon_deg", "h_m")}
        feats.append({"type": "Feature", "properties": props, "geometry": {
            "type": "Point", "coordinates": [round(p["lon_deg"], 8), round(p["lat_deg"], 8), round(p["h_m"], 3)]}})
    doc = {"type": "FeatureCollection", "features": feats}
    if properties:
        doc["properties"] = properties  # a foreign member (RFC 7946 6.1)
    io.write_text_atomic(path, json.dumps(doc, separators=(",", ":")) + "\n")


#: KML line colours (aabbggrr) by track name; others white.
KML_COLOURS = {"truth": "ff00c000", "estimate": "ff0000ff"}
_KML_NS = "http://www.opengis.net/kml/2.2"


def write_kml(path: str | os.PathLike, tracks: Sequence[Track], points: Sequence[dict] = (),
              name: str = "oins run") -> None:
    """Write tracks and point events as KML 2.2 (stdlib XML; deterministic bytes)."""
    ET.register_namespace("", _KML_NS)
    k = f"{{{_KML_NS}}}"
    root = ET.Element(k + "kml")
    doc = ET.SubElement(root, k + "Document")
    ET.SubElement(doc, k + "name").text = name
    ET.SubElement(doc, k + "description").text = (
        "Heights are above the WGS-84 ellipsoid, not mean sea level (altitudeMode absolute draws "
        "them off by the geoid undulation).")
    for tr in tracks:
        style = ET.SubElement(doc, k + "Style", id=f"style-{tr.name}")
        ls = ET.SubElement(style, k + "LineStyle")
        ET.SubElement(ls, k + "color").text = KML_COLOURS.get(tr.name, "ffffffff")
        ET.SubElement(ls, k + "width").text = "2"
    for tr in tracks:
        pm = ET.SubElement(doc, k + "Placemark")
        ET.SubElement(pm, k + "name").text = tr.name
        desc = ", ".join(f"{a}: {b}" for a, b in tr.properties.items())
        if desc:
            ET.SubElement(pm, k + "description").text = desc
        ET.SubElement(pm, k + "styleUrl").text = f"#style-{tr.name}"
        line = ET.SubElement(pm, k + "LineString")
        ET.SubElement(line, k + "altitudeMode").text = "absolute"
        ET.SubElement(line, k + "coordinates").text = " ".join(
            f"{a:.8f},{b:.8f},{c:.3f}" for a, b, c in wgs84_lon_lat_h(tr))
    for p in points:
        pm = ET.SubElement(doc, k + "Placemark")
        ET.SubElement(pm, k + "name").text = str(p.get("name", "event"))
        desc = ", ".join(f"{a}: {b}" for a, b in p.items() if a not in ("lat_deg", "lon_deg", "h_m", "name"))
        if desc:
            ET.SubElement(pm, k + "description").text = desc
        pt = ET.SubElement(pm, k + "Point")
        ET.SubElement(pt, k + "altitudeMode").text = "absolute"
        ET.SubElement(pt, k + "coordinates").text = f"{p['lon_deg']:.8f},{p['lat_deg']:.8f},{p['h_m']:.3f}"
    ET.indent(root)
    io.write_text_atomic(path, '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode")
                         + "\n")
