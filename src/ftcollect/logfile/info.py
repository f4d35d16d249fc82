"""`ftcollect info`: what is in a log."""

from __future__ import annotations

import json
from pathlib import Path

from mcap.exceptions import McapError
from mcap.reader import make_reader

from ftcollect.errors import LogError
from ftcollect.logfile.format import ACTIVE_SUFFIX, METADATA_NAME


def summarize(path: str | Path) -> str:
    """A few lines: topics with counts and rates, duration, the ftcollect metadata."""
    p = Path(path)
    if p.name.endswith(ACTIVE_SUFFIX):
        return f"{p}: still being written or cut short by a crash; run `ftcollect recover {p}`"
    try:
        with open(p, "rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    except (McapError, OSError, ValueError) as exc:
        raise LogError(f"{p} is not a readable MCAP ({exc}); if it was cut short, run "
                       f"`ftcollect recover {p}`") from exc
    if summary is None or summary.statistics is None:
        raise LogError(f"{p} has no summary section; run `ftcollect recover {p}`")
    st = summary.statistics
    duration = (st.message_end_time - st.message_start_time) / 1e9 if st.message_count else 0.0
    lines = [f"{p}: {st.message_count} messages, {duration:.2f} s "
             f"({st.message_start_time / 1e9:.3f} .. {st.message_end_time / 1e9:.3f} s)"]
    for cid, channel in sorted(summary.channels.items()):
        n = st.channel_message_counts.get(cid, 0)
        schema = summary.schemas[channel.schema_id].name
        rate = f", {n / duration:.1f} Hz" if duration > 0 and n > 10 else ""
        lines.append(f"  {channel.topic:24s} {schema:34s} {n:8d}{rate}")
    fm = meta.get(METADATA_NAME)
    if fm:
        cfg = json.loads(fm.get("config", "{}"))
        lines.append(f"  recipe {fm.get('recipe')}, IK class {fm.get('ik_class')}, seed {fm.get('seed')} "
                     f"(episode {fm.get('episode')}), robot {fm.get('robot')} {fm.get('model_hash', '')[:12]}, "
                     f"log schema {fm.get('log_schema_version')}, ftcollect {fm.get('software_version')}")
        if cfg:
            lines.append(f"  config: {json.dumps(cfg, sort_keys=True)}")
    return "\n".join(lines)
