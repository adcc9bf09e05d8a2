"""A command line that explains itself: help texts, `scenarios show`, `validate`, `-v` after the
sub-command, progress as log lines without a terminal."""

import logging

import pytest

from oins.cli import build_parser, main


def _subcommands():
    p = build_parser()
    sub = next(a for a in p._actions if a.__class__.__name__ == "_SubParsersAction")
    return sub.choices


@pytest.mark.parametrize("name", sorted(_subcommands()))
def test_every_subcommand_help_has_a_description_an_example_and_the_files_it_writes(name):
    text = _subcommands()[name].format_help()
    sp = _subcommands()[name]
    assert sp.description and len(sp.description) > 40, name
    assert "example" in text, name
    assert "writes" in text, name
    assert "-v, --verbose" in text, name


def test_scenarios_show_prints_a_builtin_that_loads_back(capsys, tmp_path):
    from oins.scenarios.schema import builtin_text, load_scenario

    assert main(["scenarios", "show", "demo"]) == 0
    text = capsys.readouterr().out
    (tmp_path / "mine.toml").write_text(text)
    assert text == builtin_text("demo") and load_scenario(tmp_path / "mine.toml").name == "demo"
    assert main(["scenarios", "show", "no-such"]) == 2
    err = capsys.readouterr().err
    assert "no-such" in err and "demo" in err


def test_validate_accepts_a_good_file_and_refuses_a_bad_one(capsys, tmp_path):
    from oins.scenarios.schema import builtin_text

    assert main(["validate", "demo"]) == 0
    assert "valid scenario 'demo'" in capsys.readouterr().out
    bad = tmp_path / "bad.toml"
    bad.write_text(builtin_text("demo").replace("ground_speed_kmh = 110.0", 'ground_speed_kmh = "fast"'))
    assert main(["validate", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(bad) in err[0] and "ground_speed_kmh" in err[0]
    assert main(["validate", "demo", "--set", "imu.grade=navy"]) == 2
    assert "imu.grade" in capsys.readouterr().err


def test_verbose_after_the_subcommand():
    p = build_parser()
    assert p.parse_args(["scenarios", "-v"]).verbose == 1
    assert p.parse_args(["-v", "scenarios"]).verbose == 1
    assert p.parse_args(["fly", "demo", "--out", "x", "-vv"]).verbose == 2
    assert p.parse_args(["scenarios"]).verbose == 0


def test_progress_without_a_terminal_is_a_few_log_lines(caplog, monkeypatch):
    from oins import cliargs

    monkeypatch.setattr(cliargs.log_progress, "__defaults__", (0.0,))  # no minimum duration here
    with caplog.at_level(logging.INFO, logger="oins.progress"):
        update = cliargs.tqdm_progress("filter")  # pytest's stderr is not a terminal
        for i in range(101):
            update(i / 100)
    lines = [r.getMessage() for r in caplog.records if r.name == "oins.progress"]
    assert len(lines) == 4 and lines[0].startswith("filter:  25 %") and lines[-1].startswith("filter: 100 %")
