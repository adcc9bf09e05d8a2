"""Truth trajectory of a scenario: route geometry and the consistency of the ideal IMU outputs.

    .venv/bin/python benchmarks/trajectory.py [--scenario seed-male]

Prints the flown length against the geodesic legs minus the fly-by cut-offs, the closest
approach to each turn waypoint beside the ideal circular miss and the lead distance, speed
and bank extremes, and the largest differences between the generator's f_ib_b / omega_ib_b
and a 4th-order finite-difference reconstruction (the same one the tests use).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
from geographiclib.geodesic import Geodesic

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "scenarios"))

from test_trajectory import FD_HALF, _reconstruct, _smooth  # noqa: E402

from oins import earth  # noqa: E402
from oins.scenarios import trajectory as T  # noqa: E402
from oins.scenarios.schema import load_scenario  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="seed-male")
    a = ap.parse_args()
    sc = load_scenario(a.scenario)
    spec = sc.route.spec()
    t0 = time.perf_counter()
    tr = T.generate(spec)
    wall = time.perf_counter() - t0
    print(f"{sc.name}: {len(tr)} steps, {tr.t_s[-1] / 3600:.3f} h, {tr.distance_m() / 1000:.3f} km "
          f"(generated in {wall:.1f} s)")
    legs = T.build_legs(spec)
    g = float(earth.gravity_somigliana(spec.waypoints_rad_m[0][0], spec.waypoints_rad_m[0][2], spec.ellipsoid))
    geod = Geodesic(spec.ellipsoid.a_m, spec.ellipsoid.f)
    expected = sum(leg.length_m for leg in legs)
    for k, leg in enumerate(legs[:-1]):
        radius, lead, miss = T.fly_by_geometry(leg.turn_rad, spec.speed_mps, spec.max_bank_rad,
                                               spec.max_roll_rate_radps, g)
        expected -= 2 * radius * math.tan(abs(leg.turn_rad) / 2) - radius * abs(leg.turn_rad)
        wp = spec.waypoints_rad_m[k + 1]
        d = min(geod.Inverse(math.degrees(wp[0]), math.degrees(wp[1]), math.degrees(la), math.degrees(lo))["s12"]
                for la, lo in zip(tr.lat_rad[::10], tr.lon_rad[::10]))
        print(f"waypoint {k + 1}: turn {math.degrees(leg.turn_rad):+.1f} deg, closest {d:.1f} m "
              f"(ideal circular miss {miss:.1f} m, lead {leg.lead_m:.1f} m)")
    print(f"length {tr.distance_m():.1f} m vs legs minus cut-offs {expected:.1f} m: "
          f"{100 * (tr.distance_m() / expected - 1):+.3f} % (limit 0.1 %)")
    vh = np.hypot(tr.v_n_mps[:, 0], tr.v_n_mps[:, 1])
    print(f"ground speed {vh.min():.4f} .. {vh.max():.4f} m/s, |bank| max {np.degrees(np.abs(tr.roll_rad)).max():.4f} deg")
    f_b, w_b = _reconstruct(tr, spec)
    ok = _smooth(tr, spec)
    print(f"finite differences: |f_ib_b| diff max {np.max(np.abs(f_b - tr.f_ib_b_mps2[FD_HALF:-FD_HALF])[ok]):.2e} m/s^2, "
          f"|omega_ib_b| diff max {np.max(np.abs(w_b - tr.omega_ib_b_radps[FD_HALF:-FD_HALF])[ok]):.2e} rad/s")


if __name__ == "__main__":
    main()
