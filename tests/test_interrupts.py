"""Ctrl-C, SIGTERM and SIGKILL at many instants of a real `ftcollect fsds` run, with 1 and 2
workers: no traceback, one line saying what was written, every log closed whole with its end
event (complete, or "interrupted" after at least one frame), no episode with no frame left as
a file, nothing begun after the signal; a SIGKILL loses at most each open log's unfinished
chunk."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import pytest
from mcap.records import Chunk
from mcap.stream_reader import StreamReader

from ftcollect.errors import FtcollectError
from ftcollect.logfile import read_log, recover

EXE = str(Path(sys.executable).parent / "ftcollect")
EPISODE_FRAMES = 1000
RUN = ["fsds", "--ik-class", "1", "--duration", "10m", "--episode", "10s"]


@dataclass(frozen=True)
class Instant:
    """When to send the signal: `delay` s after the `nth` file matching `what` appears
    ("header": the command's first line; "active": a log opened; "final": a log closed, i.e.
    an episode boundary); to the process group (as Ctrl-C in a terminal) or the parent only."""
    what: str
    nth: int
    delay: float
    sig: signal.Signals
    group: bool = True
    again: bool = False          # a second signal right after the first (to the parent)

    def __str__(self) -> str:
        return f"{self.sig.name}-{self.what}{self.nth}+{self.delay}s-{'group' if self.group else 'parent'}"


INSTANTS = [
    Instant("header", 1, 0.0, signal.SIGINT),         # before any episode: while checking the run
    Instant("active", 1, 0.0, signal.SIGINT),         # the first log just opened: no frame yet
    Instant("active", 1, 0.4, signal.SIGINT),
    Instant("active", 1, 0.8, signal.SIGTERM, group=False),
    Instant("final", 1, 0.0, signal.SIGINT),          # an episode boundary
    Instant("final", 2, 0.0, signal.SIGTERM, group=False),
    Instant("final", 2, 0.02, signal.SIGINT),
    Instant("final", 3, 0.2, signal.SIGTERM),
    Instant("active", 2, 0.0, signal.SIGINT, group=False),
    Instant("final", 1, 0.5, signal.SIGINT),
]


def _default_sigint() -> None:
    # a run started ignoring SIGINT (a background job of a script) keeps ignoring it, as it
    # should; the tests' own runs take it as a terminal's foreground would
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _ftcollect(args: list[str], act) -> tuple[int, str, object]:
    """Run `ftcollect ARGS` in its own process group, its output read as it comes, and
    act(proc, lines) meanwhile: (exit status, output, what act returned)."""
    lines: list[str] = []
    with subprocess.Popen([EXE, *args], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                          start_new_session=True, preexec_fn=_default_sigint) as proc:
        def read() -> None:
            assert proc.stdout is not None
            for line in proc.stdout:
                lines.append(line)
        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        acted = act(proc, lines)
        rc = proc.wait(timeout=120)
        reader.join(timeout=10)
    return rc, "".join(lines), acted


def _signal_at(proc: subprocess.Popen, out: Path, at: Instant, lines: list[str]) -> bool:
    """Wait for the instant and send the signal; False if the run ended first."""
    deadline = time.monotonic() + 120
    seen: set[str] = set()              # the files of the kind, ever seen
    while time.monotonic() < deadline and proc.poll() is None:
        if at.what == "header":
            found = len(lines)
        elif at.what == "grown":     # an open log with at least `nth` bytes on disk: a full chunk
            found = at.nth if any(p.stat().st_size >= at.nth for p in out.glob("*.mcap.active")) else 0
        else:
            pattern = "*.mcap.active" if at.what == "active" else "*.mcap"
            seen.update(p.name for p in out.glob(pattern)) if out.exists() else None
            found = len(seen)
        if found >= at.nth:
            time.sleep(at.delay)
            if at.group:
                os.killpg(proc.pid, at.sig)
            else:
                os.kill(proc.pid, at.sig)
            if at.again:
                time.sleep(0.001)
                os.kill(proc.pid, at.sig)
            return True
        time.sleep(0.002)
    return False


def _run(out: Path, workers: int, at: Instant, run: list[str] = RUN) -> tuple[int, str, bool]:
    """Run fsds, send the signal at the instant: (exit status, output, whether it was sent)."""
    rc, text, sent = _ftcollect([*run, "--workers", str(workers), "--out", str(out)],
                                lambda proc, lines: _signal_at(proc, out, at, lines))
    return rc, text, bool(sent)


@pytest.mark.parametrize("workers", [1, 2])
@pytest.mark.parametrize("at", INSTANTS, ids=str)
def test_a_signal_at_any_instant_leaves_only_whole_logs_and_says_what_was_written(tmp_path, at, workers):
    out = tmp_path / "logs"
    rc, text, sent = _run(out, workers, at)
    assert sent, f"the run ended before the instant {at}:\n{text}"
    assert "Traceback" not in text and "KeyboardInterrupt" not in text, text
    assert rc == 128 + at.sig, f"exit {rc}:\n{text}"
    assert not list(out.glob("*.active")), f"left open: {list(out.glob('*.active'))}\n{text}"

    logs = sorted(out.glob("*.mcap")) if out.exists() else []
    indices = [int(re.search(r"_e(\d+)\.mcap$", p.name).group(1)) for p in logs]
    interrupted, frames = 0, 0
    for p in logs:
        log = read_log(p)
        _, end = log.events[-1]
        assert end["event"] == "fsds_end", (p, end)
        n = len(log.topics["/joint_states"].time)
        assert end["frames"] == n
        frames += n
        if end["stop"] == "interrupted":
            interrupted += 1
            assert 1 <= n < EPISODE_FRAMES, (p, n)
        else:
            assert end["stop"] is None and n == EPISODE_FRAMES, (p, end)
    # no episode began after the signal: those open then (at most one a worker) ended
    # "interrupted", or left no file if they had no frame yet; every earlier one is whole
    missing = set(range(max(indices) + 1)) - set(indices) if indices else set()
    assert interrupted + len(missing) <= workers, (indices, interrupted)
    said = re.search(r"fsds interrupted by (SIG\w+): wrote (\d+) of (\d+) logs, (\d+) frames", text)
    assert said, text
    assert said.group(1) == at.sig.name
    assert (int(said.group(2)), int(said.group(4))) == (len(logs), frames), text
    if len(logs) <= 10:
        for p in logs:
            assert f"wrote {p}" in text
    else:
        assert f"wrote {len(logs)} logs to {out}: {logs[0].name}" in text and logs[-1].name in text


def _whole_records(path: Path) -> tuple[int, bool]:
    """(complete chunks, whether the file ends exactly after a whole record)."""
    chunks, end = 0, 0
    with open(path, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        try:
            for record in StreamReader(f, skip_magic=False, emit_chunks=True).records:
                chunks += isinstance(record, Chunk)
                end = f.tell()
        except Exception:
            pass                     # the end of a file without a footer
    return chunks, end == size


@pytest.mark.parametrize("workers", [1, 2])
def test_sigkill_loses_at_most_the_unfinished_chunk_of_each_open_log(tmp_path, workers):
    out = tmp_path / "logs"
    # once an open log has a full chunk on disk (episodes of 60 s: it is still open)
    _, text, sent = _run(out, workers, Instant("grown", 200_000, 0.0, signal.SIGKILL),
                         ["fsds", "--ik-class", "1", "--duration", "10m", "--episode", "60s"])
    assert sent, text
    open_logs = sorted(out.glob("*.mcap.active"))
    assert 1 <= len(open_logs) <= workers, open_logs
    for p in open_logs:
        chunks, whole = _whole_records(p)
        # every full chunk reached the file with its message indexes: what is lost is only
        # the chunk that was still in memory
        assert whole, f"{p} ends inside a record"
        if chunks == 0:      # killed before its first chunk was full: nothing to salvage, and said so
            with pytest.raises(FtcollectError, match="no frame"):
                recover(p, tmp_path / (p.name + ".recovered.mcap"))
            continue
        r = recover(p, tmp_path / (p.name + ".recovered.mcap"))
        assert len(read_log(r.output).topics["/joint_states"].time) > 0


@pytest.fixture(scope="module")
def many_logs(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("many") / "logs"
    subprocess.run([EXE, "fsds", "--ik-class", "1", "--duration", "6m", "--episode", "20s", "--workers", "2",
                    "--out", str(out)], check=True, capture_output=True)
    return out


def _interrupt_when(args: list[str], ready, sig: signal.Signals) -> tuple[int, str]:
    """Run `ftcollect ARGS`, send `sig` once ready(output so far) holds."""
    def act(proc: subprocess.Popen, lines: list[str]) -> None:
        deadline = time.monotonic() + 120
        while proc.poll() is None and time.monotonic() < deadline and not ready("".join(lines)):
            time.sleep(0.01)
        assert proc.poll() is None, "".join(lines)
        os.killpg(proc.pid, sig)
    rc, text, _ = _ftcollect(args, act)
    return rc, text


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=lambda s: s.name)
def test_an_interrupted_convert_or_train_leaves_nothing_half_written(tmp_path, many_logs, sig):
    reg = tmp_path / "reg"
    # while it writes the release (into a hidden temporary directory)
    rc, text = _interrupt_when(["convert", str(many_logs), "--name", "x", "--version", "1.0.0", "--out", str(reg)],
                               lambda out: reg.exists() and any(p.is_file() for p in reg.rglob("*")), sig)
    assert "Traceback" not in text and rc == 128 + sig, (rc, text)
    assert f"convert interrupted by {sig.name}" in text
    assert not (reg / "x" / "1.0.0").exists() and not [p for p in reg.rglob("*") if p.is_file()], text

    done = subprocess.run([EXE, "convert", str(many_logs), "--name", "x", "--version", "1.0.0", "--out", str(reg)],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    run = tmp_path / "runs" / "mlp"
    rc, text = _interrupt_when(["train", "--data", str(reg / "x" / "1.0.0"), "--configs", "fsds_ik1", "--model", "mlp",
                                "--hidden", "64", "--epochs", "200", "--patience", "200", "--batch-size", "64",
                                "--out", str(run)], lambda out: "epoch   2/" in out, sig)
    assert "Traceback" not in text and rc == 128 + sig, (rc, text)
    assert f"train interrupted by {sig.name}" in text
    assert not run.exists() and not list(run.parent.glob(".*")), list(run.parent.iterdir())


ESCALATE = """
import os, signal, sys
from pathlib import Path
from ftcollect.collect import interrupt

with interrupt.handle_signals():
    interrupt.on_abort(lambda: Path(sys.argv[1]).write_text("workers killed"))
    os.kill(os.getpid(), signal.SIGINT)
    for _ in range(100):
        pass                              # the handler runs between these
    assert interrupt.requested() == "SIGINT"
    print("first: recorded", flush=True)
    os.kill(os.getpid(), signal.SIGINT)
    for _ in range(100):
        pass
    print("second: not acted on", flush=True)
"""


def test_a_second_signal_stops_at_once(tmp_path):
    """The first signal is recorded (the run stops at the next period); a second one runs
    the abort hook (the pool's: kill the workers) and exits 130 at once, as the user asked."""
    hook = tmp_path / "hook"
    r = subprocess.run([sys.executable, "-c", ESCALATE, str(hook)], capture_output=True, text=True, timeout=60,
                       preexec_fn=_default_sigint)
    assert r.returncode == 130, (r.returncode, r.stdout, r.stderr)
    assert r.stdout == "first: recorded\n", r.stdout
    assert "SIGINT: stopping at the next control period (again: stop at once)" in r.stderr
    assert "SIGINT again: stopped now" in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert hook.read_text() == "workers killed"


def _episode_1_fails(config, spec, out_dir, backend):
    """fsds, except that episode 1 fails as a bug would."""
    from ftcollect.collect.fsds import run_episode

    if spec.index == 1:
        time.sleep(0.3)                          # episode 0 is recording meanwhile
        raise ArithmeticError("a bug in episode 1")
    return run_episode(config, spec, out_dir, backend)


def test_an_error_in_one_worker_stops_the_others_under_control_and_is_raised(tmp_path):
    from ftcollect.collect.fsds import FsdsConfig
    from ftcollect.collect.pool import collect
    from ftcollect.sim.backend import sim_backend

    def too_long(signum, frame):
        raise AssertionError("the run hung after the error")
    previous = signal.signal(signal.SIGALRM, too_long)
    signal.alarm(120)
    try:
        with pytest.raises(ArithmeticError, match="a bug in episode 1"):
            collect(_episode_1_fails, "fsds", FsdsConfig(ik_class=1, frames=60_000, episode_frames=6000), tmp_path,
                    sim_backend, workers=2)
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
    assert not list(tmp_path.glob("*.active"))
    logs = sorted(tmp_path.glob("*.mcap"))
    assert len(logs) <= 2 and "e0001" not in " ".join(p.name for p in logs)
    for p in logs:                               # whole, their end event saying why they ended
        _, end = read_log(p).events[-1]
        assert end["event"] == "fsds_end" and end["stop"] in (None, "interrupted"), end
