"""The Parquet writer of releases: one episode's frames as an Arrow table in the frame schema
(schemas/frames.py), a split's file, and the per-column statistics of stats.json.

A split of a config is one file, data/<config>/<split>-00000-of-00001.parquet (the Hugging
Face layout), its episodes whole and in order, zstd-compressed, the string columns
dictionary-encoded; the same tables give the same bytes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ftcollect.logfile.format import EFFORT_UNITS
from ftcollect.schemas.frames import FLOAT_COLUMNS, Q_CMD, SCHEMA, TRUE_WRENCH

ROW_GROUP = 100_000          # rows per row group


def episode_table(episode_id: str, recipe: str, ik_class: int, time: np.ndarray, q: np.ndarray,
                   qd: np.ndarray, qdd: np.ndarray, current: np.ndarray, wrench: np.ndarray,
                   true_w: np.ndarray | None, command: np.ndarray | None = None) -> tuple[pa.Table, np.ndarray]:
    """The frame table of one episode (schemas/frames.py) and its float columns as (n, k).
    `true_w` (the simulator's truth) and `command` (the joint position setpoints) are None
    where the source has none: their columns are null."""
    n = len(time)
    cols: dict[str, object] = {
        "episode": pa.array([episode_id] * n, pa.string()),
        "frame": pa.array(np.arange(n, dtype=np.int32)),
        "time": pa.array(np.asarray(time, dtype=float)),
        "recipe": pa.array([recipe] * n, pa.string()),
        "ik_class": pa.array(np.full(n, ik_class, dtype=np.int16)),
    }
    floats = np.empty((n, len(FLOAT_COLUMNS)))
    absent = np.full((n, 6), np.nan)
    blocks = (q, qd, qdd, current, wrench, true_w if true_w is not None else absent,
              command if command is not None else absent)
    for k, values in enumerate(blocks):
        floats[:, 6 * k: 6 * k + 6] = values
    columns = np.asfortranarray(floats)                    # one contiguous column each
    null = set(TRUE_WRENCH if true_w is None else ()) | set(Q_CMD if command is None else ())
    for k, c in enumerate(FLOAT_COLUMNS):
        cols[c] = pa.nulls(n, pa.float64()) if c in null else pa.array(columns[:, k])
    return pa.table(cols, schema=SCHEMA), floats


def write_split(tables: list[pa.Table], directory: Path, split: str, effort: str | None = None) -> int:
    """Write the episode tables of one split of a config, in order; returns the rows written.
    `effort` (current or torque: what i1..i6 hold) goes into the file's schema metadata
    (ftcollect_effort, ftcollect_effort_unit), so a file read on its own says it."""
    table = pa.concat_tables(tables)
    if effort is not None:
        table = table.replace_schema_metadata({**(table.schema.metadata or {}), b"ftcollect_effort": effort,
                                               b"ftcollect_effort_unit": EFFORT_UNITS[effort]})
    directory.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, directory / f"{split}-00000-of-00001.parquet", compression="zstd", compression_level=1,
                   use_dictionary=["episode", "recipe"], row_group_size=ROW_GROUP)
    return int(table.num_rows)


def moments(floats: np.ndarray) -> tuple:
    """Per column of (n, columns), nulls (NaN) left out: count, mean, M2 = sum of squared
    deviations, min, max; combined across episodes by split_stats (Chan et al.)."""
    finite = np.isfinite(floats)
    count = finite.sum(axis=0).astype(float)
    with np.errstate(invalid="ignore", divide="ignore"):
        x = np.where(finite, floats, 0.0)
        mean = np.where(count > 0, x.sum(axis=0) / count, 0.0)
        m2 = np.where(finite, (floats - mean) ** 2, 0.0).sum(axis=0)
    lo = np.where(finite, floats, np.inf).min(axis=0)
    hi = np.where(finite, floats, -np.inf).max(axis=0)
    return count, mean, m2, lo, hi


def split_stats(parts: list[tuple]) -> dict:
    """count, mean, std, min, max per float column over the episodes' moments."""
    count, mean, m2, lo, hi = (np.array(v, dtype=float) for v in parts[0])
    for c2, mean2, m22, lo2, hi2 in parts[1:]:
        total = count + c2
        with np.errstate(invalid="ignore", divide="ignore"):
            delta = mean2 - mean
            mean = np.where(total > 0, mean + delta * c2 / total, 0.0)
            m2 = m2 + m22 + np.where(total > 0, delta ** 2 * count * c2 / total, 0.0)
        count, lo, hi = total, np.minimum(lo, lo2), np.maximum(hi, hi2)
    out = {}
    for k, c in enumerate(FLOAT_COLUMNS):
        out[c] = ({"count": int(count[k]), "mean": float(mean[k]), "std": float(np.sqrt(m2[k] / count[k])),
                   "min": float(lo[k]), "max": float(hi[k])} if count[k] else {"count": 0})
    return out
