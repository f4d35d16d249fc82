"""Running a recipe's episodes: the output checks, then every episode in this process or in
`workers` forked ones, in order, with progress; and what the run did (RunSummary).

Episodes are independent and seeded from (run seed, index) only, so the logs are the same
bytes with any number of workers.
"""

from __future__ import annotations

import multiprocessing as mp
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from multiprocessing.context import BaseContext
from pathlib import Path
from typing import TypeVar

from ftcollect.collect.config import RecipeConfig
from ftcollect.collect.episode import EpisodeResult, EpisodeSpec, episode_specs, log_path
from ftcollect.errors import LogError
from ftcollect.robot import Backend

C = TypeVar("C", bound=RecipeConfig)
# a recipe's episode: a module-level function (worker processes receive it by name)
RunEpisode = Callable[[C, EpisodeSpec, Path, Backend], EpisodeResult]
Progress = Callable[[EpisodeResult], None]


@dataclass(frozen=True)
class RunSummary:
    episodes: list[EpisodeResult]
    wall_s: float
    control_period: float

    @property
    def frames(self) -> int:
        return sum(e.frames for e in self.episodes)

    @property
    def real_time_factor(self) -> float:
        return self.frames * self.control_period / self.wall_s if self.wall_s > 0 else 0.0

    def count(self, name: str) -> int:
        return sum(e.counts.get(name, 0) for e in self.episodes)


def check_output(out_dir: Path, paths: Sequence[Path]) -> None:
    """The output directory is writable and none of the logs exists yet."""
    probe = out_dir / ".ftcollect_write_test"
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise LogError(f"cannot write to {out_dir}: {exc.strerror}; choose a writable --out") from exc
    for p in paths:
        if p.exists() or p.with_name(p.name + ".active").exists():
            raise LogError(f"{p} exists; logs are never overwritten: choose another --out or --seed")


def collect(run_episode: RunEpisode[C], recipe: str, config: C, out_dir: str | Path, backend: Backend, *,
            workers: int = 1, progress: Progress | None = None) -> RunSummary:
    """Check the output, then run every episode of `config` with the recipe's
    `run_episode(config, spec, out_dir, backend)` in `workers` processes."""
    out = Path(out_dir)
    specs = episode_specs(config.seed, config.frames, config.episode_frames)
    check_output(out, [log_path(out, recipe, config, s) for s in specs])
    jobs = [(run_episode, config, spec, out, backend) for spec in specs]
    begin = time.perf_counter()
    results: list[EpisodeResult] = []
    if workers <= 1:
        for job in jobs:
            results.append(_run_job(job))
            if progress:
                progress(results[-1])
    else:
        with _pool_context().Pool(workers) as pool:
            for r in pool.imap(_run_job, jobs):
                results.append(r)
                if progress:
                    progress(r)
    return RunSummary(episodes=results, wall_s=time.perf_counter() - begin, control_period=config.control_period)


def _run_job(job: tuple[RunEpisode, RecipeConfig, EpisodeSpec, Path, Backend]) -> EpisodeResult:
    run_episode, config, spec, out_dir, backend = job
    return run_episode(config, spec, out_dir, backend)


def _pool_context() -> BaseContext:
    # fork where the platform has it: the workers inherit the imported libraries (MuJoCo,
    # Pinocchio, OMPL, the ROS type store) instead of importing them again (~1 s each)
    methods = mp.get_all_start_methods()
    return mp.get_context("fork" if "fork" in methods else "spawn")
