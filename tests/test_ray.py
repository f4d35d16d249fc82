"""--executor ray: the recipes' episodes and convert's inputs as tasks on a real local Ray
cluster started by the tests (ray.init(num_cpus=2)), against local runs of the same seed:
the same log and release bytes, every episode once when a worker is killed mid-episode, a
stop request ending the open episodes "interrupted" with their logs whole."""

from __future__ import annotations

import os
import signal
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from click.testing import CliRunner

ray = pytest.importorskip("ray")

from ftcollect.cli import main  # noqa: E402
from ftcollect.collect.fsds import FsdsConfig, collect_fsds  # noqa: E402
from ftcollect.datasets.release import convert  # noqa: E402
from ftcollect.distributed import parse_executor  # noqa: E402
from ftcollect.distributed.executor import RayExecutor  # noqa: E402
from ftcollect.distributed.storage import Destination  # noqa: E402
from ftcollect.errors import ExecutorError  # noqa: E402
from ftcollect.logfile import read_log  # noqa: E402
from ftcollect.sim.backend import sim_backend  # noqa: E402

from test_bags import MAPPING, _write  # noqa: E402


@pytest.fixture(scope="module")
def s3_endpoint():
    """An S3 server on loopback (moto's, the S3 REST protocol over HTTP), named to every
    process by the environment (botocore's AWS_ENDPOINT_URL) before the cluster starts, so
    that its workers reach it too; None where moto or s3fs is missing."""
    import importlib.util

    if importlib.util.find_spec("moto") is None or importlib.util.find_spec("s3fs") is None:
        yield None
        return
    from moto.server import ThreadedMotoServer

    server = ThreadedMotoServer(ip_address="127.0.0.1", port=0, verbose=False)
    server.start()
    host, port = server.get_host_and_port()
    env = {"AWS_ENDPOINT_URL": f"http://{host}:{port}", "AWS_ACCESS_KEY_ID": "test", "AWS_SECRET_ACCESS_KEY": "test",
           "AWS_DEFAULT_REGION": "us-east-1"}
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        yield env["AWS_ENDPOINT_URL"]
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        server.stop()


@pytest.fixture(scope="module")
def cluster(s3_endpoint):
    """A local Ray cluster of two CPUs for the module; the executor joins it (and leaves it
    running: it did not start it)."""
    ray.init(address="local", num_cpus=2, include_dashboard=False, logging_level="warning")   # never a running one
    try:
        yield
    finally:
        ray.shutdown()


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


CONFIG = FsdsConfig(ik_class=1, frames=1800, episode_frames=600, seed=5)   # a log of more than one chunk


@pytest.fixture(scope="module")
def local_logs(tmp_path_factory) -> Path:
    """The reference: CONFIG's episodes in this process (no fork beside a running Ray)."""
    out = tmp_path_factory.mktemp("local")
    collect_fsds(CONFIG, out, sim_backend)
    return out


def test_a_recipe_on_ray_writes_the_bytes_of_a_local_run_and_its_progress_adds_up(cluster, local_logs, tmp_path):
    seen: list[int] = []
    with RayExecutor() as executor:
        summary = collect_fsds(CONFIG, f"file://{tmp_path}/ray", sim_backend, executor=executor, progress=seen.append)
    assert [e.index for e in summary.episodes] == [0, 1, 2] and summary.interrupted is None
    assert all(isinstance(e.path, Path) and e.path.parent == tmp_path / "ray" for e in summary.episodes)
    assert _files(tmp_path / "ray") == _files(local_logs)      # nothing else beside them: no staging, no .part
    assert seen[-1] == CONFIG.frames and seen == sorted(seen)


def test_the_cli_runs_a_recipe_on_ray_and_refuses_what_does_not_fit(cluster, local_logs, tmp_path):
    out = tmp_path / "cli"
    r = CliRunner().invoke(main, ["fsds", "--ik-class", "1", "--frames", "1800", "--episode", "6s", "--seed", "5",
                                  "--executor", "ray", "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "on Ray " in r.output and "2 CPU(s)" in r.output and "episodes 3, frames 1800" in r.output
    assert _files(out) == _files(local_logs)
    for extra, said in ((["--workers", "2"], "--workers is the local process pool's"),
                        (["--robot", "bcap://127.0.0.1", "--ft", "netft://127.0.0.1"], "a real arm runs from this"),
                        (["--live"], "--live shows the episodes of this machine")):
        r = CliRunner().invoke(main, ["fsds", "--ik-class", "1", "--frames", "10", "--executor", "ray", "--out",
                                      str(tmp_path / "no"), *extra])
        assert r.exit_code == 2 and said in r.output, r.output
    r = CliRunner().invoke(main, ["fsds", "--ik-class", "1", "--frames", "10", "--executor", "dask", "--out",
                                  str(tmp_path / "no")])
    assert r.exit_code != 0 and "use local, ray" in r.output and "Traceback" not in r.output, r.output
    assert not (tmp_path / "no").exists()


def test_an_address_where_no_cluster_answers_is_said_at_once(tmp_path):
    import socket

    with socket.socket() as s:                   # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    begin = time.perf_counter()
    r = CliRunner().invoke(main, ["convert", str(tmp_path), "--name", "x", "--version", "1.0.0", "--out",
                                  str(tmp_path / "reg"), "--executor", f"ray:127.0.0.1:{port}"])
    assert r.exit_code == 1 and f"no Ray cluster answers at 127.0.0.1:{port}" in r.output, r.output
    assert "Traceback" not in r.output and time.perf_counter() - begin < 10


def test_logs_go_to_an_object_store_whole_under_their_final_names(cluster, s3_endpoint, local_logs):
    if s3_endpoint is None:
        pytest.skip("needs moto and s3fs (ftcollect's dev extra)")
    import s3fs

    fs = s3fs.S3FileSystem()
    fs.mkdir("lab-bucket")
    with RayExecutor() as executor:
        summary = collect_fsds(CONFIG, "s3://lab-bucket/logs", sim_backend, executor=executor)
    assert [e.path for e in summary.episodes] == [f"s3://lab-bucket/logs/{n}" for n in sorted(_files(local_logs))]
    assert {p.rsplit("/", 1)[-1]: fs.cat_file(p) for p in fs.ls("lab-bucket/logs", refresh=True)} == _files(local_logs)
    with pytest.raises(Exception, match=r"s3://lab-bucket/logs/fsds_ik1_s5_e0000.mcap exists"):
        with RayExecutor() as executor:
            collect_fsds(CONFIG, "s3://lab-bucket/logs", sim_backend, executor=executor)


def _worker_writing(suffix: str) -> int | None:
    """The pid of a process with a file ending in `suffix` open (a Ray worker's episode)."""
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            for fd in os.listdir(f"/proc/{pid}/fd"):
                if os.readlink(f"/proc/{pid}/fd/{fd}").endswith(suffix):
                    return int(pid)
        except OSError:
            continue
    return None


def _collect_acting_once(config: FsdsConfig, out: Path, act: Callable[[], bool]) -> tuple[object, bool]:
    """collect_fsds on Ray while a thread polls act() until it says it acted (True); the
    summary, and whether it acted."""
    acted, done = threading.Event(), threading.Event()

    def poll() -> None:
        while not done.is_set() and not acted.is_set():
            if act():
                acted.set()
            time.sleep(0.005)
    watcher = threading.Thread(target=poll, daemon=True)
    watcher.start()
    try:
        with RayExecutor() as executor:
            summary = collect_fsds(config, out, sim_backend, executor=executor)
    finally:
        done.set()
        watcher.join()
    return summary, acted.is_set()


@pytest.mark.skipif(not Path("/proc/self/fd").is_dir(), reason="finds the worker through /proc")
def test_a_worker_killed_mid_episode_is_run_again_and_every_episode_is_there_once(cluster, local_logs, tmp_path):
    def kill_the_second_episodes_worker() -> bool:      # once it has written part of its log
        pid = _worker_writing("fsds_ik1_s5_e0001.mcap.active")
        if pid is None or pid == os.getpid():
            return False
        os.kill(pid, signal.SIGKILL)
        return True
    summary, killed = _collect_acting_once(CONFIG, tmp_path / "ray", kill_the_second_episodes_worker)
    assert killed, "the episode's worker was never seen writing its log"
    assert [e.index for e in summary.episodes] == [0, 1, 2]
    assert _files(tmp_path / "ray") == _files(local_logs)      # once each, whole, nothing half-written beside


def test_a_stop_request_ends_the_open_episodes_interrupted_with_their_logs_whole(cluster, tmp_path):
    config = FsdsConfig(ik_class=1, frames=18000, episode_frames=3000, seed=6)
    staging = tmp_path / "ray" / ".ftcollect-staging"

    def interrupt_with_two_recording() -> bool:       # Ctrl-C on the driver while two episodes record
        if len(list(staging.glob("*/*.mcap.active"))) < 2:
            return False
        os.kill(os.getpid(), signal.SIGINT)
        return True
    summary, sent = _collect_acting_once(config, tmp_path / "ray", interrupt_with_two_recording)
    assert sent, "two episodes were never seen recording at once"
    assert summary.interrupted == "SIGINT"
    assert len(summary.episodes) < 6                          # the episodes not begun never began
    cut = [e for e in summary.episodes if e.stop_reason == "interrupted"]
    assert cut, [e.stop_reason for e in summary.episodes]
    for e in summary.written:
        log = read_log(e.path)                                 # whole: read without salvage
        assert len(log.topics["/joint_states"].time) == e.frames
        assert [ev["stop"] for _, ev in log.events if ev.get("event") == "fsds_end"] == [e.stop_reason]
    assert sorted(p.name for p in (tmp_path / "ray").iterdir()) == sorted(Path(e.path).name for e in summary.written)


def test_convert_on_ray_writes_the_release_a_local_convert_writes(cluster, local_logs, tmp_path):
    inputs = tmp_path / "in"
    inputs.mkdir()
    for p in local_logs.iterdir():
        (inputs / p.name).write_bytes(p.read_bytes())
    data = (local_logs / "fsds_ik1_s5_e0002.mcap").read_bytes()        # one log cut short: salvaged, said
    (inputs / "fsds_ik1_s5_e0002.mcap").unlink()
    (inputs / "fsds_ik1_s5_e0002.mcap.active").write_bytes(data[: len(data) * 2 // 3])
    staged = inputs / ".ftcollect-staging" / "fsds_ik1_s5_e0001.mcap"        # what a killed run left: never read
    staged.mkdir(parents=True)
    (staged / "fsds_ik1_s5_e0001.mcap.active").write_bytes(data[: len(data) // 2])
    (tmp_path / "bags").mkdir()
    _write(tmp_path / "bags" / "robot.bag", ros1=True, seed=2)        # and another lab's bag
    (tmp_path / "mapping.toml").write_text(MAPPING)
    from ftcollect.datasets.bags import TopicMapping

    mapping = [TopicMapping.load(tmp_path / "mapping.toml")] * 2
    local_said: list[str] = []
    ray_said: list[str] = []
    steps: list[tuple[int, int]] = []
    here = convert([inputs, tmp_path / "bags"], "r", "1.0.0", tmp_path / "local", mapping=mapping,
                   warn=local_said.append)
    with RayExecutor() as executor:
        there = convert([inputs, tmp_path / "bags"], "r", "1.0.0", tmp_path / "ray", mapping=mapping,
                        warn=ray_said.append, executor=executor, progress=lambda d, t: steps.append((d, t)))
    assert any("was cut short" in s for s in local_said) and ray_said == local_said, local_said
    assert any(s.startswith(f"left out: {inputs / '.ftcollect-staging'}: the episodes a distributed run")
               for s in local_said)
    assert here.episodes == there.episodes and here.frames == there.frames
    assert _files(there.path) == _files(here.path)
    assert steps[0] == (0, 4) and steps[-1] == (4, 4)


def test_executor_and_destination_errors_say_what_to_do(tmp_path):
    assert parse_executor(None) is None and parse_executor("local") is None
    assert parse_executor("ray") == "" and parse_executor("ray:10.0.0.5:6379") == "10.0.0.5:6379"
    with pytest.raises(ExecutorError, match="use local, ray"):
        parse_executor("ray:")
    with pytest.raises(ExecutorError, match="fsspec cannot open nosuchfs://"):
        Destination("nosuchfs://bucket/logs")
    (tmp_path / "fsds_ik1_s5_e0000.mcap.active").write_bytes(b"")
    with pytest.raises(Exception, match="exists; logs are never overwritten"):
        Destination(tmp_path).check(["fsds_ik1_s5_e0000.mcap"])
