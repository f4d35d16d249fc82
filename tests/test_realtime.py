"""Real-time scheduling (hardware/realtime.py) on the real kernel, each case in a process of
its own so that the test process keeps the normal scheduler."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest

pytestmark = pytest.mark.skipif(not hasattr(os, "sched_setscheduler"), reason="Linux scheduling")

MOVES = textwrap.dedent("""
    import os, threading
    from ftcollect.hardware.realtime import RealtimeError, current, set_priority
    ready, done = threading.Event(), threading.Event()
    ids = []
    def wait():
        ids.append(threading.get_native_id()); ready.set(); done.wait()
    before = threading.Thread(target=wait); before.start(); ready.wait()
    try:
        said = set_priority(7)
    except RealtimeError as exc:
        print("REFUSED", exc); raise SystemExit(0)
    ready.clear()
    after = threading.Thread(target=wait); after.start(); ready.wait()
    policies = {tid: (os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority)
                for tid in [threading.get_native_id(), *ids]}
    print(said, current(), sorted(policies.values()))
    assert all(p == (os.SCHED_FIFO, 7) for p in policies.values()), policies
    print(set_priority(0), current())
    assert os.sched_getscheduler(0) == os.SCHED_OTHER
    done.set()
""")


def _python(code: str, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, **kw)


def test_every_thread_moves_to_sched_fifo_and_later_threads_inherit_it():
    r = _python(MOVES)
    assert r.returncode == 0, r.stdout + r.stderr
    if r.stdout.startswith("REFUSED"):
        pytest.skip(f"this machine does not permit SCHED_FIFO: {r.stdout.strip()}")
    first, second = r.stdout.splitlines()
    assert first.startswith("SCHED_FIFO 7 (2 threads) SCHED_FIFO 7 [")          # the main thread and the one before
    assert second == "SCHED_OTHER (3 threads) SCHED_OTHER"


@pytest.mark.skipif(os.geteuid() != 0, reason="dropping to an unprivileged user needs root")
def test_a_refusal_says_how_to_get_the_permission():
    # imported as root, then an unprivileged user without a real-time limit asks
    r = _python(textwrap.dedent("""
        import os, resource
        from ftcollect.hardware.realtime import set_priority
        resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))
        os.setgid(65534)
        os.setuid(65534)
        set_priority(50)
    """))
    assert r.returncode == 1
    assert "RealtimeError: SCHED_FIFO 50 was refused" in r.stderr and "limits.conf" in r.stderr


def test_priority_out_of_range_is_refused():
    from ftcollect.hardware.realtime import RealtimeError, set_priority

    with pytest.raises(RealtimeError, match="give 1 to 99"):
        set_priority(100)


def test_serve_sim_runs_its_emulators_real_time_and_a_simulated_recipe_refuses_the_option():
    exe = os.path.join(os.path.dirname(sys.executable), "ftcollect")
    r = subprocess.run([exe, "serve-sim", "--protocol", "netft", "--port", "0", "--seconds", "0.3",
                        "--rt-priority", "5"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "serve-sim: scheduling SCHED_FIFO 5 (" in r.stdout or "SCHED_FIFO 5 was refused" in r.stderr
    r = subprocess.run([exe, "fsds", "--ik-class", "1", "--rt-priority", "5", "--out", "x"], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2 and "--rt-priority is for a real arm" in r.stderr


def test_the_heap_frozen_for_a_run_is_out_of_the_collectors_reach_until_thawed():
    import gc

    from ftcollect.hardware.realtime import freeze_heap, thaw_heap

    before = gc.get_freeze_count()
    freeze_heap()
    try:
        assert gc.get_freeze_count() > max(before, 1000)      # the libraries' objects, all of them
    finally:
        thaw_heap()
    assert gc.get_freeze_count() == 0
