"""What checking a release's checksums on read costs `train`: the same command with and
without verification, side by side in one process, on a release of `--frames` frames.

The release is built quickly: a minute of simulated fsds (three episodes) converted by
`convert`, then its episodes replicated under new ids through the release's own Parquet
writer (datasets/parquet.py: one file per split, zstd, 100 000-row groups) into train,
validation and test (80/10/10), with a manifest listing the files' sha256 as `convert`
writes it. Then, rounds interleaved so that the machine's noise falls on both: `train` of
the linear model (closed form: the cheapest command, so the worst case for the ratio) and
one epoch of an MLP 256, each with verify on and off; and sha256 alone over the files read.

    python benchmarks/bench_verify.py [--frames 1000000] [--rounds 3]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from ftcollect.collect.fsds import FsdsConfig, collect_fsds
from ftcollect.datasets.parquet import write_split
from ftcollect.datasets.release import convert, sha256_of
from ftcollect.schemas.frames import FLOAT_COLUMNS, SCHEMA
from ftcollect.sim.backend import sim_backend
from ftcollect.train.data import load
from ftcollect.train.models import ModelConfig
from ftcollect.train.trainer import TrainConfig, train

from results import Report

CONFIG = "fsds_ik1"


def _copy(episode: pa.Table, k: int) -> pa.Table:
    """Episode copy k: a new id, every float shifted by k * 1e-9 (its low bits differ from
    the other copies', so the files compress as distinct data does, not as repeats)."""
    columns = {}
    for name in episode.schema.names:
        column = episode.column(name)
        if name == "episode":
            columns[name] = pa.array([f"copy{k:05d}"] * len(episode), pa.string())
        elif name in FLOAT_COLUMNS and column.null_count == 0:
            columns[name] = pa.array(column.to_numpy() + k * 1e-9)
        else:
            columns[name] = column
    return pa.table(columns, schema=SCHEMA)


def big_release(small: Path, out: Path, frames: int) -> dict[str, int]:
    """`small`'s episodes replicated into a release of `frames` frames at `out`."""
    episodes = []
    for f in sorted((small / "data" / CONFIG).glob("*.parquet")):
        table = pq.read_table(f)
        ids = table.column("episode").to_pylist()
        for e in dict.fromkeys(ids):
            start, n = ids.index(e), ids.count(e)
            episodes.append(table.slice(start, n))
    counts = {"train": int(0.8 * frames), "validation": int(0.1 * frames)}
    counts["test"] = frames - counts["train"] - counts["validation"]
    written, k = {}, 0
    for split, want in counts.items():
        parts, n = [], 0
        while n < want:
            src = episodes[k % len(episodes)]
            src = src.slice(0, min(len(src), want - n))
            parts.append(_copy(src, k))
            n += len(src)
            k += 1
        written[split] = write_split(parts, out / "data" / CONFIG, split)
    manifest = json.loads((small / "manifest.json").read_text())
    manifest["frames"] = {CONFIG: written}
    manifest["files"] = {str(f.relative_to(out)): sha256_of(f) for f in sorted(out.rglob("*.parquet"))}
    (out / "manifest.json").write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n")
    return written


def main() -> None:
    report = Report("bench_verify")
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1_000_000)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        collect_fsds(FsdsConfig(ik_class=1, frames=6000, episode_frames=2000, seed=0), root / "logs",
                     sim_backend, workers=2)
        small = convert([root / "logs"], "small", "1.0.0", root / "reg").path
        release = root / "reg" / "big" / "1.0.0"
        begin = time.perf_counter()
        counts = big_release(small, release, args.frames)
        read = [release / "data" / CONFIG / f"{s}-00000-of-00001.parquet" for s in ("train", "validation")]
        size = sum(f.stat().st_size for f in read)
        per_frame = sum(f.stat().st_size for f in (small / "data" / CONFIG).glob("*.parquet")) / 6000
        report.print(f"release: {sum(counts.values()):,} frames ({', '.join(f'{s} {n:,}' for s, n in counts.items())}), "
                     f"built in {time.perf_counter() - begin:.1f} s; train reads train + validation, "
                     f"{size / 1e6:.0f} MB ({size / (counts['train'] + counts['validation']):.0f} bytes a frame; "
                     f"the converted minute: {per_frame:.0f})")
        commands = {
            "train --model linear": TrainConfig(ModelConfig.of("linear"), device="cpu"),
            "train --model mlp --hidden 256 --epochs 1": TrainConfig(ModelConfig.of("mlp", 256), epochs=1,
                                                                     batch_size=1024, device="cpu"),
        }
        times: dict[tuple[str, bool], list[float]] = {(c, v): [] for c in commands for v in (True, False)}
        hashing: list[float] = []
        loading: dict[bool, list[float]] = {True: [], False: []}
        for k, config in enumerate(commands.values()):                              # page cache, imports
            train(release, CONFIG, config, root / f"warmup{k}")
        for r in range(args.rounds):
            begin = time.perf_counter()
            for f in read:
                hashlib.sha256(f.read_bytes()).hexdigest()
            hashing.append(time.perf_counter() - begin)
            for verify in ((True, False) if r % 2 == 0 else (False, True)):
                begin = time.perf_counter()
                load(release, (CONFIG,), "train", verify=verify)
                load(release, (CONFIG,), "validation", verify=verify)
                loading[verify].append(time.perf_counter() - begin)
            for name, config in commands.items():
                order = (True, False) if r % 2 == 0 else (False, True)
                for verify in order:
                    out = root / "runs" / f"r{r}"
                    begin = time.perf_counter()
                    train(release, CONFIG, config, out, verify=verify)
                    times[(name, verify)].append(time.perf_counter() - begin)
                    shutil.rmtree(out)
        for (name, verify), ts in times.items():
            report.print(f"  rounds, {name}, verify {'on' if verify else 'off'}: "
                         + ", ".join(f"{t:.2f}" for t in ts) + " s")
        report.print(f"median of {args.rounds} rounds, interleaved:")
        report.print(f"  {'command':<44s} {'verify':>9s} {'--no-verify':>12s} {'cost':>8s}")
        for name in commands:
            on, off = (statistics.median(times[(name, v)]) for v in (True, False))
            report.print(f"  {name:<44s} {on:8.2f}s {off:11.2f}s {100 * (on - off) / off:+7.1f} %")
        on, off = (statistics.median(loading[v]) for v in (True, False))
        report.print(f"  {'reading train + validation (train/data.load)':<44s} {on:8.2f}s {off:11.2f}s "
                     f"{100 * (on - off) / off:+7.1f} %")
        h = statistics.median(hashing)
        report.print(f"  sha256 alone of the {size / 1e6:.0f} MB read: {h:.2f} s ({size / 1e6 / h:,.0f} MB/s)")
    report.save()


if __name__ == "__main__":
    main()
