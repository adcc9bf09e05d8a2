"""Terrain: procedural heightfields and textures, DEM import, tiles along a route, meshes, ray casting.

Modules
-------
``config``       the ``[terrain]`` scenario section (:class:`TerrainConfig`)
``noise``        hashed, non-repeating gradient noise, fBm, ridged multifractal, domain warping
``heightfield``  procedural heights, lakes and river valleys on the terrain plane
``landcover``    where fields (parcels), forest, villages (houses, streets), roads are
``texture``      tile textures: land-cover colours, detail, baked hill-shade
``tiles``        :class:`TerrainModel`: terrain plane (transverse Mercator), geodetically anchored
                 tiles (:class:`Tile`), LRU cache, tiles a camera sees
``dem``          GeoTIFF / SRTM ``.hgt`` / ESRI ASCII DEMs, orthophoto draping
``raycast``      :class:`TerrainRaycaster` (open3d): pixel -> world point, visibility, occlusion
"""
