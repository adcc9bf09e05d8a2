"""oins: optical-inertial navigation simulator and estimator.

Conventions (stated once, used everywhere)
-------------------------------------------
Units
    SI and radians inside. Degrees only at the edges (files, CLI, scenario TOML), always
    with a suffix: ``lat_deg``, ``heading_deg``; other suffixes name the unit: ``_m``,
    ``_mps``, ``_mps2``, ``_radps``, ``_s``, ``_dbhz``.
Frames
    ``i`` inertial, ``e`` ECEF, ``n`` local level = ENU (x east, y north, z up),
    ``b`` body = (x right wing, y nose, z up: "RFU"), ``c`` camera = OpenCV
    (x right, y down, z along the optical axis).
Rotations
    ``C_ab`` maps b-resolved vectors to a: ``v_a = C_ab @ v_b``, so ``C_ac = C_ab @ C_bc``.
    Vectors end with their frame: ``omega_ib_b`` (rate of b relative to i, resolved in b).
    Quaternions are Hamilton, scalar first, named ``q_wxyz``.
Attitude
    Heading ``psi``: true heading from north towards east (clockwise from above), so
    ``v_E = V cos(theta) sin(psi)``, ``v_N = V cos(theta) cos(psi)`` (the seed's eq 51
    measures the angle from east; we do not). Pitch ``theta`` positive nose up, roll
    ``gamma`` positive right wing down; ``C_nb = Rz(-psi) Rx(theta) Ry(gamma)``.
Time
    One clock: seconds since scenario start (``t_s``); the scenario's ``start_time_utc``
    fixes the GNSS epoch.
Randomness
    Only through an ``np.random.Generator`` passed in; a scenario seed makes a run
    bit-for-bit reproducible.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("oins")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
