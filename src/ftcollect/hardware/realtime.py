"""Real-time scheduling for a real arm's control loop and for the emulated controller.

On a stock Linux kernel a CPU-bound process beside the loop (a compile, a training run, the
browser) can hold the loop's core for a whole time slice, several of the RC8's 8 ms
cycles. ros2_control's controller manager therefore puts its main thread in `SCHED_FIFO` at
priority 50 when it is permitted (controller_manager/doc/userdoc.rst, "Determinism": "the
main thread of Controller Manager attempts to configure SCHED_FIFO with a priority of 50";
permission through `rtprio` in /etc/security/limits.conf, or CAP_SYS_NICE). `--rt-priority
50` does the same for ftcollect's loop on a real arm and for `serve-sim`'s controller (a real
RC8 has a real-time CPU of its own; the emulator is a process on the lab PC).

A scheduler does not stop the interpreter itself: Python's cyclic garbage collector
traverses every tracked object when it collects the oldest generation, all threads held
meanwhile, and with MuJoCo, Pinocchio and a network loaded that is tens of milliseconds
(27 ms measured in serve-sim, several controller cycles). `freeze_heap` collects once and
moves every object then alive out of the collector's reach (gc.freeze, Python 3.7+: what
the run allocates is still collected, and young collections stay short); the drivers call
it as they connect, before slave mode or the stream starts, and `thaw_heap` as they close.

Linux schedules threads, not processes: `set_priority` changes every thread the process has
now, and the threads it starts afterwards inherit the policy. Priority 0 is the normal
scheduler (`SCHED_OTHER`). The kernel's real-time throttling (95 % of each second by
default, /proc/sys/kernel/sched_rt_runtime_us) keeps a runaway real-time thread from
locking the machine; ftcollect's real-time threads block on their sockets between cycles.
"""

from __future__ import annotations

import gc
import os
from pathlib import Path

from ftcollect.errors import RealtimeError

MAX_PRIORITY = 99


def _threads(pid: int) -> list[int]:
    try:
        return sorted(int(t.name) for t in Path(f"/proc/{pid}/task").iterdir())
    except OSError:
        return [pid]


def set_priority(priority: int, pid: int = 0) -> str:
    """Every thread of process `pid` (0: this one) to SCHED_FIFO at `priority` (1-99), or back
    to the normal scheduler (0). Returns what was set, e.g. "SCHED_FIFO 50 (3 threads)";
    raises RealtimeError saying how to get the permission when the kernel refuses."""
    if not 0 <= priority <= MAX_PRIORITY:
        raise RealtimeError(f"real-time priority {priority}: give 1 to {MAX_PRIORITY} (SCHED_FIFO), or 0 for the "
                            "normal scheduler")
    if not hasattr(os, "sched_setscheduler"):
        raise RealtimeError("real-time scheduling is Linux's (sched_setscheduler); this system has none: leave "
                            "--rt-priority at 0")
    policy = os.SCHED_FIFO if priority else os.SCHED_OTHER
    threads = _threads(pid or os.getpid())
    done = 0
    for tid in threads:
        try:
            os.sched_setscheduler(tid, policy, os.sched_param(priority))
            done += 1
        except ProcessLookupError:          # the thread ended meanwhile
            continue
        except PermissionError as exc:
            raise RealtimeError(f"SCHED_FIFO {priority} was refused ({exc.strerror}): give the user a real-time "
                                "limit (a line '@realtime - rtprio 99' in /etc/security/limits.conf and the user in "
                                "group realtime, then log in again) or CAP_SYS_NICE, or leave --rt-priority at "
                                "0") from None
    name = f"SCHED_FIFO {priority}" if priority else "SCHED_OTHER"
    return f"{name} ({done} thread{'s' if done != 1 else ''})"


def current(pid: int = 0) -> str:
    """The calling thread's (or process `pid`'s main thread's) policy and priority, e.g.
    "SCHED_FIFO 50" or "SCHED_OTHER"."""
    policy = os.sched_getscheduler(pid)
    if policy in (os.SCHED_FIFO, os.SCHED_RR):
        return f"{'SCHED_FIFO' if policy == os.SCHED_FIFO else 'SCHED_RR'} {os.sched_getparam(pid).sched_priority}"
    return "SCHED_OTHER"


def freeze_heap() -> None:
    """Collect, then keep every object now alive out of later collections (gc.freeze), so
    that no collection during the real-time run traverses the libraries' heaps."""
    gc.collect()
    gc.freeze()


def thaw_heap() -> None:
    """Undo freeze_heap (gc.unfreeze): the frozen objects are collected again as usual."""
    gc.unfreeze()
