"""An experiment's tables and figures, from what its episodes left (experiments/common.py).

Written into the experiment's directory:

- table.md / table.csv: the paper's table for the experiment, RMSE per axis of each
  estimator against the F/T measurement over every frame after the tare. For the
  force-controlled experiments, first each estimator on its own run (the loop closed on
  it), then every estimator on the run closed on the sensor (all on the same motion, as the
  paper's figures compare them); free motion has one run for all. And the sensor's own
  error against the simulator's truth, where there is one.
- rmse_all.csv: every (run, estimator) pair.
- outcome.md / outcome.json: what the task achieved per run (experiment by experiment:
  the normal-force error of the spiral, the guiding error, the depth of every insertion
  trial and the success count) and whether it passed.
- figures/RUN.png: estimate vs measured over time per axis of the run's first episode, one
  colour per estimator, the measurement black, the truth grey.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ftcollect.errors import ExperimentError
from ftcollect.experiments.common import trace_path
from ftcollect.experiments.estimators import SENSOR
from ftcollect.experiments.trace import TraceData, read_trace

HEADER = ("Fx", "Fy", "Fz", "Tx", "Ty", "Tz")
PAPER_TABLE = {"free-motion": "Table II", "spiral": "Table III", "guide": "Table IV", "insert": "Table V"}


@dataclass
class Run:
    """One controller's episodes: their traces and outcomes, in episode order."""

    controller: str
    traces: list[TraceData] = field(default_factory=list)
    outcomes: list[dict[str, Any]] = field(default_factory=list)

    def rmse(self, label: str) -> tuple[np.ndarray, int]:
        """(6,) RMSE of `label` against the measurement after the tare, and the frames."""
        est, meas = [], []
        for t in self.traces:
            keep = t.phase != "still"
            est.append(t.estimates[label][keep])
            meas.append(t.measured[keep])
        e, m = np.concatenate(est), np.concatenate(meas)
        if not len(e):
            return np.full(6, np.nan), 0
        return np.sqrt(np.mean((e - m) ** 2, axis=0)), len(e)

    def sensor_error(self) -> tuple[np.ndarray, int] | None:
        """The measurement's RMSE against the simulator's truth, where there is one."""
        meas = np.concatenate([t.measured[t.phase != "still"] for t in self.traces])
        truth = np.concatenate([t.truth[t.phase != "still"] for t in self.traces])
        if not len(truth) or not np.isfinite(truth).all():
            return None
        return np.sqrt(np.mean((meas - truth) ** 2, axis=0)), len(meas)

    @property
    def passed(self) -> bool:
        return bool(self.outcomes) and all(o.get("passed") for o in self.outcomes)


def load_runs(directory: Path, experiment: str | None = None) -> list[Run]:
    """Every run under `directory` (a --dry-run's rehearsal left out): the episodes' outcome
    files grouped by controller, checked to be one experiment's, every run with the same
    estimators."""
    runs: dict[str, Run] = {}
    for path in sorted(directory.rglob("*.outcome.json")):
        if "dry-run" in path.relative_to(directory).parts:
            continue
        try:
            outcome = json.loads(path.read_text())
            controller = outcome["controller"]
        except (OSError, json.JSONDecodeError, KeyError, TypeError) as exc:
            raise ExperimentError(f"{path} cannot be read ({exc}): run the experiment again into an empty --out") \
                from exc
        made = outcome.get("experiment", experiment)
        if experiment is not None and made != experiment:
            raise ExperimentError(f"{path} is from a {made} experiment, not {experiment}: give --experiment {made}, "
                                  "or the directory of a single experiment")
        log = path.with_name(path.name.removesuffix(".outcome.json") + ".mcap")
        run = runs.setdefault(controller, Run(controller))
        run.traces.append(read_trace(trace_path(log)))
        run.outcomes.append(outcome)
    if not runs:
        raise ExperimentError(f"{directory} holds no experiment's episodes (*.outcome.json): run an experiment "
                              "with --out there first")
    labels = {tuple(t.estimates) for r in runs.values() for t in r.traces}
    if len(labels) > 1:
        raise ExperimentError(f"{directory} holds runs of different estimators ({' / '.join(map(', '.join, labels))}): "
                              "an experiment's directory holds one experiment's runs; run it again into an empty --out")
    return list(runs.values())


class _Rows(list):
    """The table's rows, as Markdown lines are made of them (kept for table.csv)."""

    def row(self, label: str, rmse: np.ndarray, frames: int) -> str:
        self.append([label, *(f"{v:.6g}" for v in rmse), frames])
        return f"| {label} | " + " | ".join(f"{v:.3f}" for v in rmse) + f" | {frames} |"


def _table_head() -> list[str]:
    return ["| Model | " + " | ".join(f"{h} ({'N' if h[0] == 'F' else 'Nm'})" for h in HEADER) + " | frames |",
            "|---|" + "---:|" * (len(HEADER) + 1)]


def tables(experiment: str, runs: list[Run]) -> tuple[str, list[list[Any]], list[list[Any]]]:
    """(table.md's text, table.csv's rows, rmse_all.csv's rows)."""
    rows = _Rows()
    _row = rows.row
    lines = [f"# {experiment}: RMSE against the F/T measurement (the paper's {PAPER_TABLE[experiment]})", ""]
    every: list[list[Any]] = []
    for run in runs:
        for label in run.traces[0].estimates:
            r, n = run.rmse(label)
            every.append([run.controller, label, *(f"{v:.6g}" for v in r), n])
    if experiment == "free-motion":
        run = runs[0]
        lines += ["Every estimator online on the same free motion.", "", *_table_head()]
        lines += [_row(label, *run.rmse(label)) for label in run.traces[0].estimates]
        lines.append("")
    else:
        own = [r for r in runs if r.controller != SENSOR and r.controller in r.traces[0].estimates]
        if own:
            lines += ["Each estimator on its own run, the force loop closed on it.", "", *_table_head()]
            lines += [_row(f"{r.controller} (in the loop)", *r.rmse(r.controller)) for r in own]
            lines.append("")
        sensor = [r for r in runs if r.controller == SENSOR]
        if sensor and sensor[0].traces[0].estimates:
            lines += ["Every estimator on the run closed on the F/T sensor (the same motion for all).", "",
                      *_table_head()]
            lines += [_row(label, *sensor[0].rmse(label)) for label in sensor[0].traces[0].estimates]
            lines.append("")
    error = next((e for e in (r.sensor_error() for r in runs) if e is not None), None)
    if error is not None:
        lines += ["The measurement itself against the simulator's truth (the F/T sensor's noise and calibration):",
                  "", *_table_head(), _row("F/T sensor vs truth", *error)]
    return "\n".join(lines).rstrip() + "\n", rows, every


def outcomes(experiment: str, runs: list[Run]) -> str:
    """outcome.md's text: what the task achieved per run."""
    lines = [f"# {experiment}: the task's outcome", ""]

    def f(v: Any, fmt: str = "{:.2f}") -> str:
        return "-" if v is None else fmt.format(v)
    if experiment == "spiral":
        lines += [f"Normal-force reference {runs[0].outcomes[0].get('reference_n', 20):g} N, measured by the F/T "
                  "sensor over the hold and the spiral.", "",
                  "| controller | contact | spiral done | mean (N) | RMS error (N) | max error (N) | passed | stop |",
                  "|---|---|---|---:|---:|---:|---|---|"]
        for r in runs:
            for o in r.outcomes:
                lines.append(f"| {r.controller} | {'yes' if o.get('touched') else 'no'} | "
                             f"{'yes' if o.get('completed') else 'no'} | {f(o.get('normal_mean_n'))} | "
                             f"{f(o.get('normal_rms_error_n'))} | {f(o.get('normal_max_error_n'))} | "
                             f"{'PASS' if o.get('passed') else 'FAIL'} | {o.get('stop') or ''} |")
    elif experiment == "guide":
        lines += ["Guiding error: the tool's velocity against what the admittance law does with the hand's "
                  "measured force.", "",
                  "| controller | guiding error (mm/s) | relative | ideal speed RMS (mm/s) | hand force RMS (N) | "
                  "passed | stop |", "|---|---:|---:|---:|---:|---|---|"]
        for r in runs:
            for o in r.outcomes:
                lines.append(f"| {r.controller} | {f(o.get('guiding_error_mm_s'), '{:.1f}')} | "
                             f"{f(o.get('relative_guiding_error'))} | {f(o.get('ideal_speed_rms_mm_s'), '{:.1f}')} | "
                             f"{f(o.get('hand_force_rms_n'), '{:.1f}')} | {'PASS' if o.get('passed') else 'FAIL'} | "
                             f"{o.get('stop') or ''} |")
    elif experiment == "insert":
        depth = runs[0].outcomes[0].get("success_depth_mm", 18.0)
        lines += [f"Depth of the pin's end below the rim per trial (mm); success: {depth:g} mm, no stop, the "
                  "measured force within the trial's ceiling.", "",
                  f"| controller | trials | reached {depth:g} mm | depth per trial (mm) | mean depth (mm) | "
                  "peak force (N) | outcomes |", "|---|---:|---:|---|---:|---:|---|"]
        for r in runs:
            depths = [o.get("depth_mm") for o in r.outcomes]
            seen = [d for d in depths if d is not None]
            lines.append(f"| {r.controller} | {len(r.outcomes)} | {sum(bool(o.get('passed')) for o in r.outcomes)} | "
                         + ", ".join(f(d, "{:.1f}") for d in depths) + f" | {f(np.mean(seen) if seen else None, '{:.1f}')} | "
                         + f"{f(max((o.get('peak_force_n') or 0) for o in r.outcomes), '{:.0f}')} | "
                         + ", ".join(_trial_end(o) for o in r.outcomes) + " |")
    else:
        lines += ["| run | episodes | frames | stopped early |", "|---|---:|---:|---:|"]
        for r in runs:
            lines.append(f"| {r.controller} | {len(r.outcomes)} | {sum(o['frames'] for o in r.outcomes)} | "
                         f"{sum(bool(o.get('stop')) for o in r.outcomes)} |")
    return "\n".join(lines) + "\n"


def _trial_end(o: dict[str, Any]) -> str:
    """How a trial ended, in a word: the recipe's outcome, or the stop that cut it short."""
    if o.get("outcome"):
        return str(o["outcome"])
    stop = str(o.get("stop") or "")
    return "safety stop (F/T)" if stop.startswith("F/T magnitude") else (stop.split(":")[0] or "-")


def figure(run: Run, path: Path) -> None:
    """Estimate vs measured over the run's first episode, one panel per axis."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = run.traces[0]
    fig, axes = plt.subplots(6, 1, figsize=(9, 11), sharex=True)
    for k, ax in enumerate(axes):
        if np.isfinite(t.truth[:, k]).all():
            ax.plot(t.t, t.truth[:, k], color="0.6", lw=0.8, ls="--", label="truth (simulator)")
        ax.plot(t.t, t.measured[:, k], color="black", lw=1.0, label="F/T sensor")
        for label, est in t.estimates.items():
            ax.plot(t.t, est[:, k], lw=0.8, label=label)
        ax.set_ylabel(f"{HEADER[k]} ({'N' if k < 3 else 'Nm'})")
    axes[0].set_title(f"{run.controller} in the loop" if run.controller != "none" else "free motion")
    axes[0].legend(fontsize=7, loc="upper right", ncol=2)
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


@dataclass
class ExperimentReport:
    experiment: str
    directory: Path
    runs: list[Run]
    table: str
    outcome: str

    @property
    def failed(self) -> list[str]:
        """The runs closed on an estimator or the sensor whose task failed."""
        return [r.controller for r in self.runs if not r.passed]


def report(directory: str | Path, experiment: str) -> ExperimentReport:
    """Write the experiment's tables, outcome and figures into `directory` (see the module)."""
    directory = Path(directory)
    runs = load_runs(directory, experiment)
    order = {SENSOR: 0}
    runs.sort(key=lambda r: order.get(r.controller, 1))
    table, rows, every = tables(experiment, runs)
    outcome = outcomes(experiment, runs)
    (directory / "table.md").write_text(table)
    for name, head, body in (("table.csv", ["model"], rows), ("rmse_all.csv", ["run", "estimator"], every)):
        with (directory / name).open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow([*head, *(f"rmse_{h.lower()}" for h in HEADER), "frames"])
            w.writerows(body)
    (directory / "outcome.md").write_text(outcome)
    (directory / "outcome.json").write_text(json.dumps(
        {"experiment": experiment, "runs": {r.controller: {"passed": r.passed, "episodes": r.outcomes}
                                            for r in runs}}, indent=1) + "\n")
    (directory / "figures").mkdir(exist_ok=True)
    for r in runs:
        if len(r.traces[0].t) and (r.traces[0].estimates or np.isfinite(r.traces[0].truth).all()):
            figure(r, directory / "figures" / f"{r.controller}.png")
    return ExperimentReport(experiment, directory, runs, table, outcome)
