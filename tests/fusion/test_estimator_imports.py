"""The estimators never import the scoring code (which reads the simulator's truth)."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
ESTIMATORS = ["fusion/filter.py", "fusion/spp.py", "fusion/strapdown.py", "fusion/camera_model.py",
              "fusion/measurements.py", "fusion/radalt_model.py", "fusion/gnss_integrity.py",
              "fusion/vision_fade.py", "fusion/landmark_map.py", "fusion/error_model.py", "vision/tracks.py"]
SCORING = ("oins.fusion.scoring", "oins.fusion.integrity_scoring", "oins.scenarios")


@pytest.mark.parametrize("path", ESTIMATORS)
def test_estimator_does_not_import_scoring(path):
    tree = ast.parse((ROOT / path).read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
            names |= {f"{node.module}.{a.name}" for a in node.names}
    assert not [n for n in names if n.startswith(SCORING)], path
