"""Terrain: procedural heightfields and textures, DEM import, tiles along a route, meshes, ray casting."""
