"""Rendering: camera model and off-screen renderer (pyrender on OSMesa), colour and depth frames.

Modules
-------
``config``    the ``[camera]`` scenario section (:class:`CameraConfig`)
``camera``    :class:`PinholeCamera` (OpenCV conventions, square pixels, horizontal FOV kept)
``pose``      ``camera_pose(truth, index_or_time, camera)``, ``world_to_pixel`` (the renderer's projection)
``renderer``  :class:`ScenarioRenderer` (``render(cam_pos_e_m, C_ec) -> Frame``, ``render_time``),
              :class:`TileRenderer`, :class:`Frame`
``effects``   sensor noise, blur, JPEG
``cli``       ``oins render``;  ``stage``: the ``render`` stage of ``oins fly``
"""
