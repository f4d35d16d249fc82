"""Every error a user can cause is an FtcollectError from errors.py, and reaches them as a
message that says what to do, never a traceback."""

from __future__ import annotations

import ast
import importlib
import inspect
import pkgutil
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

import ftcollect
from ftcollect import errors
from ftcollect.cli import main
from ftcollect.errors import FtcollectError, LogError
from ftcollect.logfile import Frame, LogWriter, read_log

SRC = Path(ftcollect.__file__).parent
BUILTINS = {"ValueError", "RuntimeError", "TypeError", "KeyError", "IndexError", "AttributeError"}


def test_every_ftcollect_error_lives_in_errors_py():
    for info in pkgutil.walk_packages([str(SRC)], "ftcollect."):
        if info.name.startswith(("ftcollect.train", "ftcollect.estimators")):
            pytest.importorskip("torch")
        module = importlib.import_module(info.name)
        for name, obj in vars(module).items():
            if inspect.isclass(obj) and issubclass(obj, FtcollectError):
                assert obj.__module__ == "ftcollect.errors", f"{info.name}.{name} is defined in {obj.__module__}"


def test_no_builtin_exception_is_raised_in_the_package():
    found = []
    for path in sorted(SRC.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Raise) and node.exc is not None:
                exc = node.exc.func if isinstance(node.exc, ast.Call) else node.exc
                if isinstance(exc, ast.Name) and exc.id in BUILTINS:
                    found.append(f"{path.relative_to(SRC)}:{node.lineno} raises {exc.id}")
    assert not found, found


def _a_log(path: Path, **metadata: str) -> Path:
    with LogWriter(path, metadata, tuple(f"joint{i}" for i in range(1, 7)), with_truth=False) as w:
        for k in range(20):
            w.write(Frame(k * 10_000_000, np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(6), None))
    return path


def test_a_log_of_another_major_schema_is_refused_naming_its_version_and_writer(tmp_path):
    log = _a_log(tmp_path / "future.mcap", log_schema_version="2.0.0", software_version="9.1.0")
    with pytest.raises(LogError, match=r"log schema 2\.0\.0 \(written by ftcollect 9\.1\.0\).*ftcollect==9\.1\.0"):
        read_log(log)
    result = CliRunner().invoke(main, ["convert", str(log), "--name", "x", "--version", "0.1.0",
                                       "--out", str(tmp_path / "reg")])
    assert result.exit_code == 1 and "log schema 2.0.0" in result.output and "Traceback" not in result.output
    same_major = _a_log(tmp_path / "minor.mcap", log_schema_version="1.7.0")
    assert read_log(same_major).metadata["log_schema_version"] == "1.7.0"      # a minor version adds


def test_a_cutoff_at_nyquist_is_a_message(tmp_path):
    (tmp_path / "logs").mkdir()
    log = _a_log(tmp_path / "logs" / "fsds_ik1_s0_e0000.mcap", recipe="fsds", ik_class="1")
    result = CliRunner().invoke(main, ["convert", str(log.parent), "--name", "x", "--version", "0.1.0",
                                       "--cutoff", "60", "--out", str(tmp_path / "reg")])
    assert result.exit_code == 1, result.output
    assert "Nyquist frequency 50 Hz" in result.output and "--cutoff" in result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)


def test_a_model_that_cannot_be_built_is_a_bad_option(tmp_path):
    pytest.importorskip("torch")
    result = CliRunner().invoke(main, ["train", "--data", str(tmp_path), "--configs", "fsds_ik1", "--model",
                                       "cnn", "--window", "5", "--out", str(tmp_path / "run")])
    assert result.exit_code == 2 and "at least 9 frames" in result.output


def test_each_area_has_its_error_class():
    areas = {"RobotDescriptionError", "SetpointError", "RobotStateError", "SimulationError", "IKError",
             "PlanningError", "ControlError", "RecipeError", "LogError", "MappingError", "SignalError",
             "ReleaseError", "DataError", "TrainError", "CheckpointError", "ExportError", "EstimatorError"}
    assert areas <= set(vars(errors))
    assert all(issubclass(getattr(errors, a), FtcollectError) for a in areas)
