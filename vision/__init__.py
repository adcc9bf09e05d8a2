"""Vision front end: Harris detection, descriptors, matching, tracks, geometry, detector evaluation.

Modules
-------
harris          Harris response (equal to OpenCV's cornerHarris), NMS, sub-pixel peaks, bucketing
descriptors     ORB/BRIEF (default) or SIFT descriptors at given corners
matching        mutual nearest neighbour + ratio test, prediction windows, RANSAC verification
tracks          Tracker: persistent IDs, birth, death, re-identification
geometry        projection, N-view triangulation, height-map intersection, resection (+ covariances)
frontend        the front end on rendered frames, scored against ray-cast truth
stage           the ``vision`` stage of ``oins fly`` (features.parquet, metrics["vision"])
config          the scenario's ``[vision]`` section
evaluation      repeatability, localization error, matching score, MMA against exact correspondences
detectors       registry of detectors for ``oins detectors``
dataset         ``oins dataset``: EuRoC/ASL datasets with depth, poses and correspondences
regress         ``oins regress record/check``
kornia_backend  batched Harris responses and descriptors with torch/kornia (extra ``oins[kornia]``)
cli             registration of the sub-commands
"""
