"""oins.io: atomic writers leave ordinary files and name the user's path in errors."""

import os
import stat

import numpy as np
import pytest

from oins import io


def test_written_files_follow_the_umask(tmp_path):
    old = os.umask(0o022)
    try:
        io.write_csv(tmp_path / "a.csv", ["x"], np.zeros((2, 1)))
        io.write_json(tmp_path / "a.json", {"a": 1})
    finally:
        os.umask(old)
    for name in ("a.csv", "a.json"):
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == 0o644


def test_destination_is_a_folder_names_it_and_leaves_no_temp(tmp_path):
    (tmp_path / "out").mkdir()
    with pytest.raises(OSError) as exc:
        io.write_csv(tmp_path / "out", ["x"], np.zeros((2, 1)))
    assert exc.value.filename == str(tmp_path / "out")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
