"""sha256 of the logs every recipe writes for fixed seeds, to show that a change kept them
bit for bit.

    python scripts/recipe_digests.py --out digests.json            # at one commit
    python scripts/recipe_digests.py --out after.json --compare digests.json   # at another

Each log has two digests: of the whole file, and of its messages alone (topic, times,
sequence and payload of each, in file order), which stay the same when only the metadata
record changes (a config field renamed or added).

The same seed gives the same bytes only on the same machine with the same library versions
(see README, "Reproducibility"): run both commits here, one after the other. The runs go
through the `ftcollect` command in a subprocess (`python -m ftcollect.cli`), so a checkout
put first on PYTHONPATH is the one measured.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import struct
import subprocess
import sys
import tempfile
from pathlib import Path

from mcap.reader import make_reader

# name -> recipe command line; short runs that still pass every phase of each recipe
RUNS: dict[str, list[str]] = {
    "fsds_s0": ["fsds", "--ik-class", "1", "--duration", "40s", "--episode", "20s", "--seed", "0"],
    "fsds_s5_ik2": ["fsds", "--ik-class", "2", "--duration", "20s", "--episode", "20s", "--seed", "5"],
    "fsds_nopush": ["fsds", "--ik-class", "3", "--duration", "15s", "--seed", "2", "--no-pushes"],
    "csds_s0": ["csds", "--ik-class", "1", "--duration", "40s", "--episode", "40s", "--hold", "5s", "--seed", "0"],
    "csds_s1_ik3": ["csds", "--ik-class", "3", "--duration", "30s", "--hold", "3s", "--seed", "1"],
    "hgds_s0": ["hgds", "--ik-class", "1", "--duration", "20s", "--seed", "0"],
    "hgds_s1_rot": ["hgds", "--ik-class", "1", "--duration", "20s", "--seed", "1", "--orientation"],
    "pids_s0": ["pids", "--ik-class", "1", "--duration", "100s", "--episode", "100s", "--seed", "0"],
    "pids_s3": ["pids", "--ik-class", "1", "--duration", "60s", "--seed", "3"],
}


def message_digest(path: Path) -> str:
    """sha256 over every message (topic, times, sequence, payload) in file order: what stays
    the same when only the metadata record changes (a renamed config field)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for _, channel, m in make_reader(f).iter_messages(log_time_order=False):
            h.update(channel.topic.encode())
            h.update(struct.pack("<QQI", m.log_time, m.publish_time, m.sequence))
            h.update(m.data)
    return h.hexdigest()


def digests(runs: dict[str, list[str]]) -> dict[str, dict[str, str]]:
    out: dict[str, dict[str, str]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, args in runs.items():
            out[name] = {}
            d = Path(tmp) / name
            subprocess.run([sys.executable, "-m", "ftcollect.cli", *args, "--out", str(d)], check=True,
                           stdout=subprocess.DEVNULL)
            for p in sorted(d.glob("*.mcap")):
                out[name][p.name] = hashlib.sha256(p.read_bytes()).hexdigest()
                out[name][p.name + " messages"] = message_digest(p)
            print(f"{name}: {len(out[name]) // 2} log(s)", flush=True)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, help="JSON file to write the digests to")
    ap.add_argument("--compare", default=None, help="digests of another commit to compare with")
    ap.add_argument("--only", default=None, help="comma-separated run names (default: all)")
    args = ap.parse_args()
    runs = RUNS if args.only is None else {k: RUNS[k] for k in args.only.split(",")}
    got = digests(runs)
    Path(args.out).write_text(json.dumps(got, indent=2, sort_keys=True) + "\n")
    if args.compare:
        want = json.loads(Path(args.compare).read_text())
        keys = [(run, key) for run in got for key in sorted(set(got[run]) | set(want.get(run, {})))]
        for kind, pick in (("logs", lambda k: not k.endswith(" messages")), ("message streams", lambda k: k.endswith(" messages"))):
            chosen = [(run, key) for run, key in keys if pick(key)]
            differ = [f"{run}/{key.removesuffix(' messages')}" for run, key in chosen
                      if got[run].get(key) != want.get(run, {}).get(key)]
            print(f"{len(chosen) - len(differ)} of {len(chosen)} {kind} identical"
                  + (f"; differ: {', '.join(differ)}" if differ else ""))
        sys.exit(0 if all(got[run].get(key) == want.get(run, {}).get(key) for run, key in keys) else 1)

if __name__ == "__main__":
    main()
