"""Bad options and files given to the recipes, `sim-check` and `scene`: each case must exit as
expected, say what is wrong (naming the option) and what to do, print no traceback, and
leave every file as it was (tests/cli_cases.py). A refused run writes no log."""

from __future__ import annotations

from pathlib import Path

import pytest

from cli_cases import Case, run_case

FAST = ("--ik-class", "1", "--frames", "20", "--out", "{d}/logs")


def _a_log(d: Path) -> None:
    """A log of the run the case repeats, already in --out."""
    run_case(Case("setup", ("fsds", *FAST), "wrote", 0, creates=("logs/*",)), d)


def _file(name: str, text: str):
    def setup(d: Path) -> None:
        (d / name).write_text(text)
    return setup


def _no_log(d: Path, out: str) -> None:
    assert not list(d.rglob("*.mcap*")), list(d.rglob("*.mcap*"))


CASES = [
    Case("duration-negative", ("fsds", "--ik-class", "1", "--duration", "-1", "--out", "{d}/logs"),
         r"--duration.*'-1': give a positive duration like 90s", 2, check=_no_log),
    Case("duration-zero", ("fsds", "--ik-class", "1", "--duration", "0s", "--out", "{d}/logs"),
         r"--duration.*positive duration", 2, check=_no_log),
    Case("duration-unparsable", ("fsds", "--ik-class", "1", "--duration", "ten minutes", "--out", "{d}/logs"),
         r"--duration.*not a duration like 90s, 10m or 2h", 2, check=_no_log),
    Case("episode-negative", ("fsds", "--ik-class", "1", "--episode", "-5s", "--out", "{d}/logs"),
         r"--episode.*positive duration", 2, check=_no_log),
    Case("duration-and-frames", ("fsds", "--ik-class", "1", "--duration", "10s", "--frames", "5",
                                 "--out", "{d}/logs"), r"--duration or --frames, not both", 2, check=_no_log),
    Case("frames-zero", ("fsds", "--ik-class", "1", "--frames", "0", "--out", "{d}/logs"),
         r"--frames.*0 is not in the range x>=1", 2, check=_no_log),
    Case("workers-zero", ("fsds", *FAST, "--workers", "0"), r"--workers.*x>=1", 2, check=_no_log),
    Case("workers-above-the-cores", ("fsds", *FAST, "--workers", "64"),
         r"warning: --workers 64 on \d+ CPU core\(s\).*no faster than with --workers \d+.*wrote", 0,
         creates=("logs/*",)),
    Case("unknown-ik-class", ("fsds", "--ik-class", "7", "--frames", "10", "--out", "{d}/logs"),
         r"unknown IK class 7", 1, check=_no_log),
    Case("log-exists", ("fsds", *FAST), r"exists; logs are never overwritten: choose another --out or --seed", 1,
         _a_log),
    Case("out-is-a-file", ("fsds", "--ik-class", "1", "--frames", "10", "--out", "{d}/file"),
         r"--out.*is a file", 2, _file("file", "not a directory")),
    Case("classes-file-missing", ("fsds", "--ik-class", "1", "--frames", "10", "--classes", "{d}/none.toml",
                                  "--out", "{d}/logs"), r"none\.toml", 1, check=_no_log),
    Case("classes-file-not-toml", ("fsds", "--ik-class", "1", "--frames", "10", "--classes", "{d}/c.toml",
                                   "--out", "{d}/logs"), r"c\.toml", 1, _file("c.toml", "[[class]\nid = "),
         check=_no_log),
    Case("classes-file-missing-keys", ("fsds", "--ik-class", "1", "--frames", "10", "--classes", "{d}/c.toml",
                                       "--out", "{d}/logs"), r"c\.toml.*(missing|name|branch)", 1,
         _file("c.toml", "[[class]]\nid = 1\n"), check=_no_log),
    Case("control-rate-not-whole-physics-steps", ("fsds", *FAST, "--control-rate", "130"),
         r"whole|physics", 1, check=_no_log),
    Case("csds-force-range-one-value", ("csds", *FAST, "--force-range", "30"), r"--force-range.*LOW,HIGH", 2,
         check=_no_log),
    Case("csds-hold-negative", ("csds", *FAST, "--hold", "-5s"), r"--hold.*positive duration", 2, check=_no_log),
    Case("csds-redraw-unparsable", ("csds", *FAST, "--redraw", "often"), r"--redraw.*not a duration", 2,
         check=_no_log),
    Case("pids-tilt-out-of-range", ("pids", *FAST, "--max-tilt", "20"), r"--max-tilt.*0<=x<=10", 2, check=_no_log),
    Case("pids-push-zero", ("pids", *FAST, "--push", "0"), r"--push.*x>=0\.1", 2, check=_no_log),
    Case("tool-unknown", ("fsds", *FAST, "--tool", "gripper"), r"--tool.*'gripper' is not one of", 2,
         check=_no_log),
    Case("sim-check-rate", ("sim-check", "--seconds", "1", "--control-rate", "130"), r"whole|physics", 1),
    Case("scene-exists", ("scene", "--out", "{d}/scene.xml"), r"scene\.xml exists; pass --force", 1,
         _file("scene.xml", "<mujoco/>")),
    Case("scene-config-missing", ("scene", "--config", "{d}/none.toml", "--out", "{d}/s.xml"), r"none\.toml", 1),
]


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input(case: Case, tmp_path: Path) -> None:
    run_case(case, tmp_path / "d")


def test_the_duration_help_says_a_bare_number_is_seconds():
    from click.testing import CliRunner

    from ftcollect.cli import main

    text = " ".join(CliRunner().invoke(main, ["fsds", "--help"]).output.split())
    assert "(a bare number is seconds)" in text
