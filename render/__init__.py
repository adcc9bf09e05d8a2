"""Rendering: camera model and off-screen renderer (pyrender on OSMesa), colour and depth frames."""
