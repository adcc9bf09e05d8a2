"""GNSS simulation: almanacs, GPS/GLONASS orbits, receiver measurement model, faults.

Modules (one per physical model):

- :mod:`.timescale` -- GPS time, UTC leap seconds, GLONASS (Moscow) time.
- :mod:`.almanac` -- YUMA, SEM, IAC ``.agp`` / ``.agl`` parsers.
- :mod:`.orbits` -- satellite position/velocity/clock from almanacs (IS-GPS-200, ICD GLONASS).
- :mod:`.clock` -- receiver clock two-state bias/drift model (seed eq 21).
- :mod:`.iono` -- Klobuchar-type ionosphere.  :mod:`.tropo` -- Saastamoinen troposphere.
- :mod:`.multipath` -- elevation-dependent Gauss-Markov multipath.
- :mod:`.signal` -- C/N0, jamming, tracking threshold, code / rate noise.
- :mod:`.faults` -- wave-structure errors, steps, jamming, spoofing.
- :mod:`.receiver` -- visibility, pseudorange and pseudorange rate generation.
- :mod:`.error_budget` -- the receiver's own (datasheet) error budget: its reported sigmas
  and the SPP weights, never the simulated error parameters.
- :mod:`.stage` -- the ``gnss`` stage of ``oins fly`` (``gnss.parquet``, metrics).

Units: SI (m, s, rad), C/N0 in dB-Hz. ECEF positions are in the scenario's datum
(WGS-84 or PZ-90.11); GLONASS orbits are computed in PZ-90.11 and GPS in WGS-84 and
converted with :data:`oins.earth.PZ90_11_TO_WGS84`.
"""

#: Speed of light in vacuum, m/s (IS-GPS-200).
C_MPS = 299792458.0
