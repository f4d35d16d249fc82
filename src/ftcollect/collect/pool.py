"""Running a recipe's episodes: the output checks, then every episode in this process or in
`workers` forked ones, in order, with progress; and what the run did (RunSummary). Ctrl-C
and SIGTERM stop the run under control (interrupt.py).

Episodes are independent and seeded from (run seed, index) only, so the logs are the same
bytes with any number of workers, and on a Ray cluster (`executor`, distributed/): there
each episode is a task that writes its log on its own node and publishes it once closed to
the run's destination, a shared directory or an object store URL.
"""

from __future__ import annotations

import multiprocessing as mp
import shutil
import signal
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from multiprocessing.context import BaseContext
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

from ftcollect.collect import interrupt, tick_loop
from ftcollect.collect.config import RecipeConfig
from ftcollect.collect.episode import EpisodeResult, EpisodeSpec, episode_specs, log_path
from ftcollect.errors import LogError
from ftcollect.logfile import tap as live_tap
from ftcollect.robot import Backend

if TYPE_CHECKING:
    from ftcollect.distributed.executor import Count, RayExecutor
    from ftcollect.distributed.storage import Destination

C = TypeVar("C", bound=RecipeConfig)
# a recipe's episode: a module-level function (worker processes receive it by name)
RunEpisode = Callable[[C, EpisodeSpec, Path, Backend], EpisodeResult]
Progress = Callable[[int], None]       # called with the frames recorded so far


@dataclass(frozen=True)
class RunSummary:
    episodes: list[EpisodeResult]     # those that ran, in order (an interrupted run: fewer than planned)
    wall_s: float
    control_period: float
    interrupted: str | None = None    # the signal that stopped the run ("SIGINT", "SIGTERM"), or None
    planned: int = 0                  # the episodes of the run

    @property
    def written(self) -> list[EpisodeResult]:
        """The episodes that left a log."""
        return [e for e in self.episodes if e.written]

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
            workers: int = 1, progress: Progress | None = None, executor: RayExecutor | None = None) -> RunSummary:
    """Check the output, then run every episode of `config` with the recipe's
    `run_episode(config, spec, out_dir, backend)` in `workers` processes, or with
    `executor` one Ray task each (`out_dir` then a shared directory or an fsspec URL).
    `progress` is called now and then with the frames recorded so far.

    Ctrl-C or SIGTERM (in this process or sent to the workers) stops the run under control
    (interrupt.py): the open episodes end "interrupted" with their logs whole, the others
    are not begun, and the summary says which signal stopped it."""
    if executor is not None:
        return _collect_ray(run_episode, recipe, config, out_dir, backend, executor, progress)
    out = Path(out_dir)
    specs = episode_specs(config.seed, config.frames, config.episode_frames)
    check_output(out, [log_path(out, recipe, config, s) for s in specs])
    jobs = [(run_episode, config, spec, out, backend) for spec in specs]
    begin = time.perf_counter()
    results: list[EpisodeResult] = []
    counter = _pool_context().Value("q", 0)
    workers = min(workers, len(jobs))          # a process per episode at most
    with interrupt.handle_signals(), _Poller(counter, progress):
        if workers <= 1:
            tick_loop.recorded = counter
            try:
                for job in jobs:
                    r = _run_job(job)
                    if r is None:
                        break
                    results.append(r)
            finally:
                tick_loop.recorded = None
        else:
            _run_pool(jobs, workers, counter, results)
        stopped_by = interrupt.requested()
    return RunSummary(episodes=results, wall_s=time.perf_counter() - begin, control_period=config.control_period,
                      interrupted=stopped_by, planned=len(specs))


def _collect_ray(run_episode: RunEpisode[C], recipe: str, config: C, out_dir: str | Path, backend: Backend,
                 executor: RayExecutor, progress: Progress | None) -> RunSummary:
    """collect() on a Ray cluster: one task per episode (_ray_episode), the logs published to
    `out_dir` once closed; what a killed publish left removed at the end."""
    from ftcollect.distributed.storage import Destination

    dest = Destination(out_dir)
    specs = episode_specs(config.seed, config.frames, config.episode_frames)
    names = [log_path(Path(), recipe, config, s).name for s in specs]
    dest.check(names)
    begin = time.perf_counter()
    with interrupt.handle_signals():
        results = executor.map(_ray_episode, [(run_episode, recipe, config, spec, dest, backend) for spec in specs],
                               progress=progress, stop=interrupt.requested)
        stopped_by = interrupt.requested()
    dest.sweep(names)
    return RunSummary(episodes=[r for r in results if r is not None], wall_s=time.perf_counter() - begin,
                      control_period=config.control_period, interrupted=stopped_by, planned=len(specs))


def _ray_episode(job: tuple[RunEpisode, str, RecipeConfig, EpisodeSpec, Destination, Backend],
                 count: Count | None) -> EpisodeResult:
    """One episode in a Ray worker: written in a staging directory of this node, published
    once closed. Ray's cancel (the driver's Ctrl-C or SIGTERM) arrives as SIGINT, which ends
    the episode "interrupted" at a period boundary, its log whole, as in a local run."""
    run_episode, recipe, config, spec, dest, backend = job
    staging = dest.staging(log_path(Path(), recipe, config, spec).name)
    tick_loop.recorded = count
    try:
        with interrupt.handle_signals(escalate=False):
            r = run_episode(config, spec, staging, backend)
        if r.written:
            r = replace(r, path=dest.publish(Path(r.path), Path(r.path).name))
        return r
    finally:
        tick_loop.recorded = None
        shutil.rmtree(staging, ignore_errors=True)


def _run_pool(jobs: list, workers: int, counter: Any, results: list[EpisodeResult]) -> None:
    """The jobs in a pool of forked workers, results in order. A stop request (a signal to
    this process, or an error in an episode) is passed on to the workers every turn: their
    open episodes end "interrupted" with their logs whole and they begin no other; then they
    exit, and the first error is raised. Results are taken as they finish, not in order, so
    that an episode's error stops the others at once rather than after the episodes before
    it have ended (while the freed workers begin more)."""
    # the live viewer's tap (logfile/tap.py), handed on where the workers would not inherit it
    pool = _pool_context().Pool(workers, initializer=_init_worker, initargs=(counter, live_tap.current()))
    processes = list(getattr(pool, "_pool", ()))        # the pool's workers (they are never replaced here)

    def abort() -> None:                                # a second signal: kill them now
        for p in processes:
            p.kill()
    interrupt.on_abort(abort)
    error: BaseException | None = None
    try:
        pending = pool.imap_unordered(_run_job, jobs)
        while True:
            try:
                r = pending.next(timeout=0.2)
            except mp.TimeoutError:
                r = None
            except StopIteration:
                break
            except Exception as exc:       # an episode failed: the others stop under control first
                error = error or exc
                r = None
            if r is not None:
                results.append(r)
            stop = interrupt.requested() or ("SIGTERM" if error is not None else None)
            if stop:
                interrupt.forward((p.pid for p in processes), signal.Signals[stop])
    except BaseException as exc:
        error = exc
        interrupt.forward((p.pid for p in processes), signal.SIGTERM)
    finally:
        pool.close()                       # the workers exit once their episodes have ended
        pool.join()
        interrupt.on_abort(None)
        results.sort(key=lambda r: r.index)
    if error is not None:
        raise error


class _Poller:
    """Calls progress(frames so far) every 0.25 s from a thread while the run goes on."""

    def __init__(self, counter: Any, progress: Progress | None) -> None:
        self.counter, self.progress = counter, progress
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._poll, daemon=True)

    def _poll(self) -> None:
        assert self.progress is not None
        while not self._done.wait(0.25):
            self.progress(self.counter.value)
        self.progress(self.counter.value)

    def __enter__(self) -> _Poller:
        if self.progress is not None:
            self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._done.set()
        if self.progress is not None:
            self._thread.join()


def _init_worker(counter: Any, tap: live_tap.Tap | None = None) -> None:
    interrupt.install(escalate=False)
    tick_loop.recorded = counter
    live_tap.install(tap)


def _run_job(job: tuple[RunEpisode, RecipeConfig, EpisodeSpec, Path, Backend]) -> EpisodeResult | None:
    """One episode, or None when a stop was asked for before it began."""
    if interrupt.requested():
        return None
    run_episode, config, spec, out_dir, backend = job
    return run_episode(config, spec, out_dir, backend)


def _pool_context() -> BaseContext:
    # fork where the platform has it: the workers inherit the imported libraries (MuJoCo,
    # Pinocchio, OMPL, the ROS type store) instead of importing them again (~1 s each)
    methods = mp.get_all_start_methods()
    return mp.get_context("fork" if "fork" in methods else "spawn")
