"""The ``ftc`` command line: help of every subcommand, exit codes of bad usage."""

from __future__ import annotations

import pytest

from companion.app.cli import EXIT_USAGE, build_parser, main


def _subcommand_paths(parser, prefix=()):
    for action in parser._actions:  # noqa: SLF001 - argparse exposes subparsers only this way
        if action.__class__.__name__ == "_SubParsersAction":
            for name, sub in action.choices.items():
                yield (*prefix, name)
                yield from _subcommand_paths(sub, (*prefix, name))


@pytest.mark.parametrize("path", [(), *_subcommand_paths(build_parser())])
def test_help_of_every_subcommand(path, capsys) -> None:
    assert main([*path, "--help"]) == 0
    assert "usage: ftc" in capsys.readouterr().out


def test_unknown_subcommand_and_bad_option_exit_2(capsys) -> None:
    assert main(["fly-to-the-moon"]) == EXIT_USAGE
    assert main(["bench", "plant", "--vehicle", "hexacopter"]) == EXIT_USAGE
    assert "invalid choice" in capsys.readouterr().err


def test_bad_url_missing_scenario_and_malformed_toml_exit_2_naming_them(tmp_path, capsys) -> None:
    out = str(tmp_path / "run")
    assert main(["run", "--connect", "carrier-pigeon:1", "--scenario", "perception_lidar_offset",
                 "--out", out]) == EXIT_USAGE
    assert "carrier-pigeon:1" in capsys.readouterr().err
    assert main(["scenario", str(tmp_path / "nowhere.toml"), "--out", out]) == EXIT_USAGE
    assert "nowhere.toml" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "bad"\nvehicle = "tarot650"\nduration_s = 10\n'
                   '[takeoff]\naltitude_m = 500.0\n[trajectory]\nkind = "hold"\n')
    assert main(["scenario", str(bad), "--out", out]) == EXIT_USAGE
    err = capsys.readouterr().err
    assert "bad.toml" in err and "takeoff.altitude_m" in err and "[0.5, 100]" in err
    broken = tmp_path / "broken.toml"
    broken.write_text("name = \n")
    assert main(["scenario", str(broken), "--out", out]) == EXIT_USAGE
    assert "broken.toml" in capsys.readouterr().err


@pytest.mark.parametrize("argv, expected", [
    ([], "ardupilot"), (["--link-filters", "none"], None),
    (["--link-filters", "ardupilot"], "ardupilot")])
def test_run_tells_the_companion_what_the_links_gps_stamps_mean(monkeypatch, tmp_path, argv,
                                                                 expected) -> None:
    """Pass: ``ftc run`` flies with configs/filters/ardupilot.toml (ArduPilot's receiver lag)
    unless told ``--link-filters none`` (a link stamped at the measurement, ftc sitl); an
    unknown name is a usage error (exit 2) before anything connects."""
    import companion.app.live as live
    seen = []

    def fake_run_live(url, scenario, out, **kwargs):
        seen.append(kwargs["link_filters"])
        raise ValueError("stop here")

    monkeypatch.setattr(live, "run_live", fake_run_live)
    base = ["run", "--connect", "tcp:127.0.0.1:1", "--scenario", "nofault_hover",
            "--out", str(tmp_path / "run")]
    assert main([*base, *argv]) == EXIT_USAGE
    assert seen == [expected]
    assert main([*base, "--link-filters", "nmea"]) == EXIT_USAGE
    assert seen == [expected]
