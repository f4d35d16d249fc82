"""The command line, as a user runs it."""

from __future__ import annotations

import shutil
import subprocess
import sys

import pytest
from click.testing import CliRunner

from ftcollect import __version__
from ftcollect.cli import main


def test_version_and_help():
    runner = CliRunner()
    assert runner.invoke(main, ["--version"]).output.strip() == f"ftcollect, version {__version__}"
    result = runner.invoke(main, ["--help"])
    assert result.exit_code == 0 and "sim-check" in result.output


def test_sim_check_prints_the_summary():
    result = CliRunner().invoke(main, ["sim-check", "--seconds", "2", "--seed", "1"])
    assert result.exit_code == 0, result.output
    out = result.output
    for needle in ("real time", "peak |i|", "rated", "10 N push down: reading", "RMS vs true"):
        assert needle in out
    reading = [float(x) for x in out.split("10 N push down: reading")[1].split("\n")[0].split()]
    assert reading[2] == pytest.approx(10.0, abs=0.1)            # Fz, sensor z points down at home


def test_sim_check_at_8_ms():
    result = CliRunner().invoke(main, ["sim-check", "--seconds", "1", "--control-rate", "125"])
    assert result.exit_code == 0, result.output
    assert "control period 8 ms" in result.output


def test_bad_option_is_a_clear_error():
    result = CliRunner().invoke(main, ["sim-check", "--control-rate", "130"])
    assert result.exit_code != 0
    assert "whole number" in result.output


@pytest.mark.skipif(shutil.which("ftcollect") is None and not (sys.prefix and shutil.which(
    "ftcollect", path=f"{sys.prefix}/bin")), reason="console script not installed")
def test_console_script_is_installed():
    exe = shutil.which("ftcollect") or shutil.which("ftcollect", path=f"{sys.prefix}/bin")
    out = subprocess.run([exe, "--version"], capture_output=True, text=True, check=True).stdout
    assert __version__ in out


def test_scene_writes_a_loadable_mjcf_from_a_toml_file(tmp_path):
    import mujoco

    cfg = tmp_path / "scene.toml"
    cfg.write_text('tool = "pin20"\n[plate]\npos = [0.5, 0.0, 0.02]\n[[holes]]\npos = [0.4, 0.2, 0.03]\n')
    out = tmp_path / "scene.xml"
    result = CliRunner().invoke(main, ["scene", "--config", str(cfg), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "tool pin20: 0.1529 kg" in result.output
    m = mujoco.MjModel.from_xml_path(str(out))
    assert m.body("plate").pos.tolist() == [0.5, 0.0, 0.02]
    assert m.body("hole0").pos.tolist() == [0.4, 0.2, 0.03]
    again = CliRunner().invoke(main, ["scene", "--config", str(cfg), "--out", str(out)])
    assert again.exit_code != 0 and "--force" in again.output


def test_scene_file_errors_say_what_is_wrong(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("tool = 'pin20'\n[plate]\nposition = [0, 0, 0]\n")
    result = CliRunner().invoke(main, ["scene", "--config", str(bad), "--out", str(tmp_path / "x.xml")])
    assert result.exit_code != 0 and "known keys" in result.output
    missing = CliRunner().invoke(main, ["scene", "--config", str(tmp_path / "none.toml"),
                                        "--out", str(tmp_path / "x.xml")])
    assert missing.exit_code != 0 and "cannot read scene file" in missing.output
