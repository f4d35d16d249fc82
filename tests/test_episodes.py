"""What every recipe's episode shares (collect/episode.py): the first and last events and
their fields, the result that agrees with the log, and an episode that cannot start ending
with its reason logged instead of an exception."""

from __future__ import annotations

import json

import pytest
from mcap.reader import make_reader

from ftcollect.collect.csds import CsdsConfig, collect_csds
from ftcollect.collect.fsds import FsdsConfig, collect_fsds
from ftcollect.collect.hgds import HgdsConfig, collect_hgds
from ftcollect.collect.pids import PidsConfig, collect_pids
from ftcollect.logfile import read_log
from ftcollect.robots.scene import data_path
from ftcollect.schemas import typestore
from ftcollect.sim.backend import sim_backend

RUNS = {
    "fsds": (collect_fsds, FsdsConfig, ()),
    "csds": (collect_csds, CsdsConfig, ("contacts", "no_contact", "references")),
    "hgds": (collect_hgds, HgdsConfig, ()),
    "pids": (collect_pids, PidsConfig, ("trials", "inserted", "failed", "unreachable", "unfinished")),
}


@pytest.mark.parametrize("recipe", sorted(RUNS))
def test_every_episode_starts_and_ends_with_the_same_events_and_its_result_is_its_log(recipe, tmp_path,
                                                                                     seed_offset):
    run, config_type, counts = RUNS[recipe]
    summary = run(config_type(ik_class=1, frames=1200, episode_frames=1200, seed=10 + seed_offset), tmp_path,
                  sim_backend)
    (result,) = summary.episodes
    log = read_log(result.path)
    names = [e["event"] for _, e in log.events]
    assert names[0] == f"{recipe}_start" and names[1] == "still_start" and names[-1] == f"{recipe}_end"
    end = log.events[-1][1]
    assert set(end) == {"event", "frames", "stop", "segments", "plan_failures", *counts}
    assert end["frames"] == result.frames == len(log.topics["/joint_states"].time) == 1200
    assert end["stop"] is None and result.stop_reason is None
    assert (end["segments"], end["plan_failures"]) == (result.segments, result.plan_failures)
    assert end["segments"] >= 1                                   # the approach is a planned move
    assert {k: end[k] for k in counts} == {k: result.counts[k] for k in counts}
    assert log.event_times(f"{recipe}_start")[0] <= log.topics["/joint_states"].time[0]


@pytest.mark.parametrize("recipe", sorted(RUNS))
def test_the_same_seed_gives_the_same_log_bytes(recipe, tmp_path, seed_offset):
    """On one machine with one set of library versions (README, "Reproducibility")."""
    run, config_type, _ = RUNS[recipe]
    config = config_type(ik_class=1, frames=800, episode_frames=800, seed=20 + seed_offset)
    a = run(config, tmp_path / "a", sim_backend).episodes[0].path
    b = run(config, tmp_path / "b", sim_backend).episodes[0].path
    assert a.name == b.name and a.read_bytes() == b.read_bytes()


def test_an_episode_that_cannot_reach_its_start_ends_with_the_reason_logged(tmp_path):
    # IK class 1 with its nominal posture folded into the table: no path reaches it
    text = data_path("vs060", "ik_classes.toml").read_text()
    start = text.index("nominal", text.index("id = 1"))
    end = text.index("\n", start)
    classes = tmp_path / "folded.toml"
    classes.write_text(text[:start] + "nominal = [0.0, 1.9, 2.3, 0.0, 1.5, 0.0]" + text[end:])
    summary = collect_hgds(HgdsConfig(ik_class=1, frames=300, episode_frames=300, classes_file=str(classes)),
                           tmp_path / "logs", sim_backend)
    (result,) = summary.episodes
    assert result.frames == 0 and result.plan_failures == 1 and result.segments == 0
    assert result.stop_reason == "cannot plan from the start to the nominal posture of IK class 1"
    with open(result.path, "rb") as f:                       # a log of no frames: its events only
        events = [json.loads(typestore().deserialize_cdr(m.data, "std_msgs/msg/String").data)
                  for _, _, m in make_reader(f).iter_messages(topics=["/events"])]
    assert [e["event"] for e in events] == ["hgds_end"] and events[0]["stop"] == result.stop_reason
