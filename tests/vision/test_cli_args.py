"""Options of `oins dataset`, `oins detectors`, `oins regress`: out-of-range values are usage errors (exit 2)."""

import pytest

from oins.cli import main


@pytest.mark.parametrize("argv", [
    ["dataset", "demo", "--out", "{tmp}/d", "--duration", "1", "--grid-step", "0"],   # ZeroDivisionError before
    ["dataset", "demo", "--out", "{tmp}/d", "--duration", "1", "--frames", "-3"],     # ValueError traceback
    ["dataset", "demo", "--out", "{tmp}/d", "--duration", "1", "--seed", "-3"],       # accepted before
    ["detectors", "{tmp}", "--max-keypoints", "-5"],                                   # cv2.error traceback
    ["regress", "record", "demo", "--baseline", "{tmp}/b.json", "--seed", "-1"],
])
def test_out_of_range_options_exit_2(tmp_path, capsys, argv):
    with pytest.raises(SystemExit) as exc:
        main([a.replace("{tmp}", str(tmp_path)) for a in argv])
    assert exc.value.code == 2
    assert "expected an integer >=" in capsys.readouterr().err
    assert not (tmp_path / "d").exists()
