"""The `ftcollect` command line: one click group, thin commands over library functions."""

from __future__ import annotations

from typing import cast

import click
import numpy as np

from ftcollect import __version__
from ftcollect.errors import FtcollectError


class _Group(click.Group):
    """Turns every FtcollectError into a one-line message and exit status 2."""

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except FtcollectError as exc:
            raise click.ClickException(str(exc)) from exc


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="ftcollect")
def main() -> None:
    """Force sensing without a force/torque sensor: collect, convert, train, evaluate."""


def _row(label: str, values: np.ndarray, fmt: str = "{:8.3f}") -> str:
    return f"  {label:<34s}" + " ".join(fmt.format(v) for v in values)


@main.command("sim-check")
@click.option("--seconds", type=click.FloatRange(min=0.1), default=10.0, show_default=True,
              help="Simulated seconds of the motion phase.")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--control-rate", type=click.FloatRange(min=1.0), default=100.0, show_default=True,
              help="Setpoint rate in Hz (100 as in the paper; 125 for b-CAP's 8 ms).")
@click.option("--tool", type=click.Choice(["sphere50", "pin20"]), default="sphere50", show_default=True)
def sim_check(seconds: float, seed: int, control_rate: float, tool: str) -> None:
    """Run a short simulated episode of the VS060 and print what it measured."""
    from ftcollect.robots.scene import ToolName
    from ftcollect.sim.check import run_sim_check

    r = run_sim_check(seconds=seconds, seed=seed, control_period=1.0 / control_rate,
                      tool=cast(ToolName, tool))
    axes = "      Fx       Fy       Fz       Tx       Ty       Tz"
    joints = " ".join(f"{n:>8s}" for n in r.joint_names)
    click.echo(f"VS060 in MuJoCo, tool {tool}, control period {r.control_period * 1e3:g} ms, "
               f"physics 1 kHz, seed {seed}")
    click.echo(f"  motion phase: {r.motion_seconds:g} s simulated at {r.real_time_factor:.0f}x real "
               f"time (tick loop reading the ground truth too); {r.pushes} manual pushes; "
               f"collision detection on in {r.contact_periods} periods")
    click.echo(f"\n  {'motor currents [A]':<34s}{joints}")
    click.echo(_row("peak |i|", r.peak_current))
    click.echo(_row("rated", r.rated_current))
    click.echo(f"\n  {'F/T, gravity compensated [N, Nm]':<34s}{axes}")
    click.echo(_row("at rest (after tare)", r.ft_at_rest))
    click.echo(_row("10 N push down: reading", r.ft_pushed))
    click.echo(_row("10 N push down: true", r.ft_push_expected))
    click.echo(_row("moving + pushes: RMS vs true", r.ft_rms_error))
    click.echo(_row("moving + pushes: peak |true|", r.ft_peak))
    if r.ft_saturated:
        click.echo(f"  F/T saturated in {r.ft_saturated} samples")


@main.command("scene")
@click.option("--config", "config_path", type=click.Path(dir_okay=False), default=None,
              help="Scene TOML (tool, ft_sensor, [table], [plate], [[holes]]).")
@click.option("--tool", type=click.Choice(["sphere50", "pin20", "none"]), default=None,
              help="Override the tool.")
@click.option("--out", type=click.Path(dir_okay=False, writable=True), required=True,
              help="Where to write the composed MJCF.")
@click.option("--force", is_flag=True, help="Overwrite --out if it exists.")
def scene(config_path: str | None, tool: str | None, out: str, force: bool) -> None:
    """Write the composed scene MJCF (robot + sensor + tool + fixtures), e.g. to open it in
    MuJoCo's viewer: python -m mujoco.viewer --mjcf=scene.xml"""
    import dataclasses
    from pathlib import Path

    from ftcollect.robots import RobotModel, SceneConfig
    from ftcollect.robots.scene import ToolName

    cfg = SceneConfig.load(config_path) if config_path else SceneConfig()
    if tool is not None:
        cfg = dataclasses.replace(cfg, tool=None if tool == "none" else cast(ToolName, tool))
    model = RobotModel.load(cfg)
    path = Path(out)
    if path.exists() and not force:
        raise click.ClickException(f"{out} exists; pass --force to overwrite it")
    try:
        path.write_text(model.xml)
    except OSError as exc:
        raise click.ClickException(f"cannot write {out}: {exc.strerror}") from exc
    t = model.tool
    click.echo(f"wrote {out}: {model.mj.nbody} bodies, {model.mj.ngeom} geoms, {model.mj.npair} "
               f"contact pairs; model hash {model.model_hash[:12]}")
    if t.name is not None:
        click.echo(f"tool {t.name}: {t.mass:.4f} kg, CoM {np.round(t.com, 4).tolist()} m, "
                   f"tip {np.round(t.tip, 4).tolist()} m (sensor frame)")


if __name__ == "__main__":
    main()
