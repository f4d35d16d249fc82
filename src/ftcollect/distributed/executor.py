"""Independent pieces of a run as Ray tasks: `RayExecutor`.

One task per piece: a module-level function of ftcollect and picklable arguments (Ray's
cloudpickle sends a function by its module and name, so every node needs the same
ftcollect installed: README, "Past one machine"). The results come back in the pieces'
order, whatever order they finish in.

Faults. A task whose worker process dies (killed, out of memory, its node lost) is run
again by Ray, up to RETRIES times (`max_retries`; the worker's death is said by Ray on the
driver's stderr): what a task leaves behind must therefore be whole or nothing, and the
callers see to it (a log is published under its final name only once it is closed:
collect/pool.py, storage.py). An exception a task raises is not retried: it is the piece's
error, raised here once the other tasks have stopped, as a local run raises it.

Stopping. When `stop()` says so (Ctrl-C or SIGTERM on the driver, collect/interrupt.py)
or a task has failed, every task is cancelled (`ray.cancel`, not forced): those not begun
never begin (their result is None), and a running one gets SIGINT in its worker, which a
recipe's episode records (interrupt.py) and ends "interrupted" at a period boundary, its log
whole, as in a local run.

Progress. A task is handed a `Count` (`value` under `get_lock()`, as the tick loop's
multiprocessing counter); what it counted comes back beside its result, and the driver
sums it as the tasks end.
"""

from __future__ import annotations

import logging
import threading
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any

from ftcollect.errors import ExecutorError

RETRIES = 3            # runs of a task after the first, when its worker dies
POLL_S = 0.25          # how often the driver looks at the tasks and the stop request


def _ray() -> Any:
    try:
        import ray
    except ImportError as exc:
        raise ExecutorError("--executor ray needs Ray: pip install 'ftcollect[ray]'") from exc
    return ray


class Count:
    """A task's count for the driver's progress: `value` (under `get_lock()`, as the tick
    loop's multiprocessing counter), returned beside the task's result. The driver's
    progress therefore moves as pieces end: sending it while an episode ran (to a counter
    actor, once a second or every two) slowed the episodes by 8-13 % on 2 cores, and the
    actor is a process of its own to start."""

    def __init__(self) -> None:
        self.value = 0
        self._lock = threading.Lock()

    def get_lock(self) -> threading.Lock:
        return self._lock


def _preload(modules: tuple[str, ...]) -> None:
    """Import `modules` in a worker (MuJoCo, Pinocchio, OMPL, SciPy's signal package: ~1-2 s)
    before its first piece; "module:function" also calls function() (what a piece's first
    call would otherwise pay: pyarrow's lazy imports, a type store)."""
    import importlib

    for entry in modules:
        module, _, function = entry.partition(":")
        loaded = importlib.import_module(module)
        if function:
            getattr(loaded, function)()


def _task(fn: Callable[..., Any], item: Any) -> tuple[Any, int]:
    """A piece in its worker: fn(item, count), and what it counted."""
    count = Count()
    return fn(item, count), count.value


def _check_reachable(address: str, timeout_s: float = 5.0) -> None:
    """A HOST:PORT address answers on TCP within timeout_s, or ExecutorError at once (Ray
    itself retries an address that does not answer for minutes)."""
    import socket

    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit() or "://" in address:
        return                        # "", auto, ray://: Ray's own connection
    try:
        socket.create_connection((host, int(port)), timeout=timeout_s).close()
    except OSError as exc:
        raise ExecutorError(f"no Ray cluster answers at {address} ({exc.strerror or exc}): start one there with "
                            f"`ray start --head --port {port}`, or check the address (ray status on the head node "
                            "prints it)") from exc


class RayExecutor:
    """A Ray cluster for the duration of a `with`: the one at `address` (HOST:PORT of a
    running cluster's head, `auto`, or ray://HOST:PORT for Ray Client), the one this process
    is already connected to, or ("") the one RAY_ADDRESS names or else a local one started
    with this machine's cores and stopped after. `preload`: modules every worker imports as
    soon as the cluster is joined, while this process prepares the run (a worker of the
    process pool inherits them by fork; a Ray worker is a fresh interpreter), and
    "module:function" entries' function() called after; join before this process's own
    heavy imports, so that the two overlap."""

    def __init__(self, address: str = "", *, preload: Sequence[str] = ()) -> None:
        self.address = address
        self.preload = tuple(preload)
        self._connected_here = False
        self._preloading: list[Any] = []

    def __enter__(self) -> RayExecutor:
        ray = _ray()
        _check_reachable(self.address)
        if not ray.is_initialized():
            try:
                ray.init(address=self.address or None, include_dashboard=False, logging_level=logging.WARNING)
            except (ConnectionError, RuntimeError, ValueError) as exc:
                where = f"at {self.address}" if self.address else "(RAY_ADDRESS, or a local one)"
                raise ExecutorError(f"cannot start or reach a Ray cluster {where}: {exc}; start one with "
                                    "`ray start --head` on its head node and pass --executor ray:HEAD:6379, or "
                                    "--executor ray for a local one") from exc
            self._connected_here = True
        if self.preload:             # not waited for: the pieces queue behind them
            task = ray.remote(num_cpus=1)(_preload)
            self._preloading = [task.remote(self.preload) for _ in range(self.cpus)]
        return self

    def __exit__(self, *exc: object) -> None:
        if self._connected_here:
            _ray().shutdown()
            self._connected_here = False

    @property
    def cpus(self) -> int:
        """The cluster's CPUs: the tasks that run at once (one CPU each)."""
        return max(1, int(_ray().cluster_resources().get("CPU", 1)))

    def describe(self) -> str:
        ray = _ray()
        nodes = [n for n in ray.nodes() if n.get("Alive")]
        return f"Ray {ray.__version__}, {len(nodes)} node(s), {self.cpus} CPU(s)"

    def map(self, fn: Callable[[Any, Count], Any], items: Sequence[Any], *,
            progress: Callable[[int], None] | None = None, done: Callable[[int, Any], None] | None = None,
            stop: Callable[[], str | None] = lambda: None, here: bool = False) -> list[Any]:
        """fn(item, count) for every item as a Ray task; the results in the items' order (None
        for a task cancelled before it began). `progress(total counted)` as they finish
        (what the finished ones counted), `done(index, result)` too; `stop()` not None (a signal's name)
        cancels them all, as does a task's error, which is then raised.

        `here`: until the first task has come back (the workers still starting and importing,
        ~2-3 s), this process runs pieces itself, from the last one down, while the tasks
        queue for the first ones: for pieces that are quick and pure (convert's reads), so
        the driver's idle start-up is used. The tasks are then submitted a few per CPU at a
        time, so that the pieces this process takes were never sent."""
        ray = _ray()
        from ray.exceptions import RayTaskError, TaskCancelledError

        remote = ray.remote(num_cpus=1, max_retries=RETRIES, retry_exceptions=False)(_task)
        results: list[Any] = [None] * len(items)
        queue = deque(range(len(items)))         # not yet submitted
        window = 2 * self.cpus if here else len(items)
        running: dict[Any, int] = {}             # submitted: ref -> index
        warming = here
        error: BaseException | None = None
        cancelled = False
        counted = 0

        def finished(k: int, result: Any, n: int) -> None:
            nonlocal counted
            results[k] = result
            counted += n
            if done is not None:
                done(k, result)
            if progress is not None:
                progress(counted)

        try:
            while running or queue:
                if not cancelled:
                    while queue and len(running) < window:
                        k = queue.popleft()
                        running[remote.remote(fn, items[k])] = k
                idle = warming and bool(queue) and not cancelled
                ready: list[Any] = []
                if running:                          # the first to end, then all that have
                    ready, rest = ray.wait(list(running), num_returns=1, timeout=0 if idle else POLL_S)
                    if ready and rest:
                        ready += ray.wait(rest, num_returns=len(rest), timeout=0)[0]
                for ref in ready:
                    k = running.pop(ref)
                    warming = False
                    try:
                        result, n = ray.get(ref)
                    except TaskCancelledError:
                        continue
                    except RayTaskError as exc:      # the task's own exception, as a local run raises it
                        error = error or (exc.cause if isinstance(exc.cause, BaseException) else exc)
                        continue
                    finished(k, result, n)
                if idle and not ready:
                    k = queue.pop()
                    try:
                        finished(k, *_task(fn, items[k]))
                    except Exception as exc:         # as a task's error
                        error = error or exc
                if not cancelled and (stop() is not None or error is not None):
                    queue.clear()                    # never begun: None
                    for ref in running:
                        ray.cancel(ref, force=False)
                    cancelled = True
        except BaseException:
            for ref in running:
                ray.cancel(ref, force=True)
            raise
        if error is not None:
            raise error
        return results
