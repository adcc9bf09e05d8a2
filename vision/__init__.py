"""Vision front end: Harris detection, descriptors, matching, tracks, geometry, detector evaluation."""
