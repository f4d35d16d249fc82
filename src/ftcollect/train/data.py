"""Release splits straight into contiguous arrays, with the normalization of the training split.

A release's Parquet columns are read once into one float32 matrix per split; batches are
index slices of it, never a per-sample `__getitem__`. Episodes stay contiguous and their
start offsets are kept, so sequence windows can be cut without crossing an episode. Each
file's checksum is checked against the manifest as it is read (`verify=False` skips it).
"""

from __future__ import annotations

import hashlib
import warnings
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from ftcollect.datasets.registry import read_manifest, read_verified
from ftcollect.datasets.release import EFFORT_UNITS, SPLITS, EffortQuantity, config_effort, describe_effort
from ftcollect.errors import DataError
from ftcollect.schemas.frames import CURRENT, FRAME_FORMAT_VERSION, Q, QD, QDD, SCHEMA, WRENCH

# Named input sets; the paper's is current, q, q̇, q̈ of the 6 joints (24 values per frame).
INPUT_SETS: dict[str, tuple[str, ...]] = {
    "paper": CURRENT + Q + QD + QDD,
    "no-acceleration": CURRENT + Q + QD,
    "current-only": CURRENT,
}
TARGET = WRENCH



@dataclass(frozen=True)
class Frames:
    x: np.ndarray               # (n, n_inputs) float32, raw units
    y: np.ndarray               # (n, 6) float32: fx fy fz N, tx ty tz Nm
    starts: np.ndarray          # (n_episodes + 1,) int64 offsets of each episode, last = n
    episodes: tuple[str, ...]
    period: float | None = None     # s between frames, measured from the time column
    effort: EffortQuantity = "current"     # what the current columns hold (the manifest's effort)

    def __len__(self) -> int:
        return len(self.x)


@dataclass(frozen=True)
class Normalization:
    x_mean: np.ndarray
    x_std: np.ndarray
    y_mean: np.ndarray
    y_std: np.ndarray

    @classmethod
    def of(cls, train: Frames) -> Normalization:
        """Per-feature mean and standard deviation of the training split (float64 sums)."""
        x, y = train.x.astype(np.float64), train.y.astype(np.float64)
        floor = 1e-6   # a constant feature is passed through centred, not divided by zero
        return cls(x.mean(0), np.maximum(x.std(0), floor), y.mean(0), np.maximum(y.std(0), floor))

    def as_dict(self) -> dict:
        return {k: getattr(self, k).tolist() for k in ("x_mean", "x_std", "y_mean", "y_std")}

    @classmethod
    def from_dict(cls, d: dict) -> Normalization:
        return cls(*(np.asarray(d[k], dtype=np.float64) for k in ("x_mean", "x_std", "y_mean", "y_std")))


@dataclass(frozen=True)
class ReleaseRef:
    """What a model was trained on: enough to refuse an incompatible release later."""
    path: str
    name: str
    version: str
    format_version: str
    manifest_sha256: str
    configs: tuple[str, ...]

    def as_dict(self) -> dict:
        return {"path": self.path, "name": self.name, "version": self.version,
                "format_version": self.format_version, "manifest_sha256": self.manifest_sha256,
                "configs": list(self.configs)}


def release_ref(release: str | Path, configs: tuple[str, ...]) -> ReleaseRef:
    manifest = read_manifest(release)
    digest = hashlib.sha256((Path(release) / "manifest.json").read_bytes()).hexdigest()
    return ReleaseRef(str(release), manifest.get("name", "?"), manifest.get("version", "?"),
                      manifest.get("format_version", "?"), digest, configs)


def parse_configs(text: str | tuple[str, ...]) -> tuple[str, ...]:
    items = text if isinstance(text, tuple) else tuple(c.strip() for c in text.split(","))
    items = tuple(c for c in items if c)
    if not items:
        raise DataError("no configs given: name one or more, e.g. --configs fsds_ik1,fsds_ik2")
    return items


def check_inputs(release: str | Path, inputs: tuple[str, ...]) -> None:
    """Refuse a release whose frame format does not carry these inputs with these meanings."""
    manifest = read_manifest(release)
    fmt = str(manifest.get("format_version", "?"))
    if fmt.split(".")[0] != FRAME_FORMAT_VERSION.split(".")[0]:
        raise DataError(f"{release} has frame format {fmt}; this model reads format "
                        f"{FRAME_FORMAT_VERSION.split('.')[0]}.x. Convert the logs again with this "
                        "ftcollect version, or use a model trained on that format")
    missing = [c for c in inputs + TARGET if c not in SCHEMA.names]
    if missing:
        raise DataError(f"inputs {missing} are not columns of frame format {fmt}")


def effort_meaning(manifest: dict, quantity: EffortQuantity = "current") -> str:
    """What the current columns (i1..i6) of a release were made from: ftcollect logs'
    joint-state effort (`quantity`: the motor current, A, or the joint torque, Nm), or the
    field and scale a bag mapping named."""
    mapping = (manifest.get("converter") or {}).get("mapping")
    if not mapping:
        return f"{describe_effort(quantity)}: the effort of ftcollect logs' /joint_states"
    topic = mapping.get("current_topic") or mapping.get("joint_states", "?")
    robot = mapping.get("robot") or "unnamed"
    return (f"{mapping.get('current_field', 'effort')} of {topic} x {mapping.get('current_scale', 1.0):g} "
            f"as {quantity} ({EFFORT_UNITS[quantity]}), robot {robot} (bag mapping)")


def splits_of(release: str | Path, config: str, manifest: dict | None = None) -> tuple[str, ...]:
    """The splits a config of a release has, in SPLITS order."""
    m = manifest if manifest is not None else read_manifest(release)
    have = set(m.get("frames", {}).get(config, {}))
    return tuple(s for s in SPLITS if s in have)


def has_split(release: str | Path, config: str, split: str) -> bool:
    return split in splits_of(release, config)


def _period(time: np.ndarray, episode_change: np.ndarray) -> float | None:
    """The median time step (s) between frames of the same episode; None for one frame."""
    dt = np.diff(time)
    same = np.ones(len(dt), dtype=bool)
    same[episode_change - 1] = False
    dt = dt[same]
    return float(np.median(dt)) if len(dt) else None


def same_period(a: float, b: float) -> bool:
    return abs(a - b) <= 1e-3 * max(abs(a), abs(b))


def load(release: str | Path, configs: tuple[str, ...], split: str,
         inputs: tuple[str, ...] = INPUT_SETS["paper"], *, verify: bool = True) -> Frames:
    """One split of one or more configs as contiguous float32 arrays, episodes kept whole.

    With `verify` (the default) each file's sha256 is checked against the manifest while it
    is parsed, and a damaged file is refused (ReleaseError) before any of it is used. The
    frame period is measured from the time column; configs with different periods, or whose
    current columns hold different efforts (motor current, joint torque: the manifest's
    effort), are refused, since one model cannot take both."""
    root = Path(release)
    check_inputs(root, inputs)
    manifest = read_manifest(root)
    xs: list[np.ndarray] = []
    ys: list[np.ndarray] = []
    starts: list[int] = [0]
    episodes: list[str] = []
    periods: dict[str, float] = {}
    efforts: dict[str, EffortQuantity] = {}
    checks: list[Callable[[], None]] = []
    with ThreadPoolExecutor(max_workers=1) as hasher:      # each file's sha256 while it is parsed
        for config in configs:
            if config not in manifest.get("frames", {}):
                have = ", ".join(sorted(manifest.get("frames", {}))) or "none"
                raise DataError(f"{root} has no config {config!r}; it has: {have}")
            efforts[config] = config_effort(manifest, config)
            files = sorted((root / "data" / config).glob(f"{split}-*.parquet"))
            if split not in manifest["frames"][config] or not files:
                have = ", ".join(splits_of(root, config, manifest)) or "none"
                raise DataError(f"{root} config {config} has no {split!r} split; it has: {have} "
                                "(a config needs 3 or more episodes for all three splits)")
            for f in files:
                columns = ["episode", "time", *inputs, *TARGET]
                source: pa.BufferReader | Path = f
                if verify:
                    buffer, check = read_verified(root, f.relative_to(root).as_posix(), manifest, hasher)
                    checks.append(check)
                    source = pa.BufferReader(buffer)
                try:
                    table = pq.read_table(source, columns=columns)
                except (pa.ArrowInvalid, OSError, KeyError) as exc:
                    for check in checks:          # a damaged file is named as damaged
                        check()
                    raise DataError(f"{f} is not readable as Parquet with the columns {columns} ({exc}); "
                                    "verify the release (ftcollect datasets verify) or convert again") from exc
                try:
                    ep = table.column("episode").combine_chunks()
                    # episodes are written contiguously; find where each begins
                    change = np.flatnonzero(pc.not_equal(ep[1:], ep[:-1]).to_numpy(zero_copy_only=False)) + 1
                    period = _period(table.column("time").to_numpy(), change)
                    if period is not None:
                        periods.setdefault(config, period)
                    base = starts[-1]
                    for c in change:
                        starts.append(base + int(c))
                    starts.append(base + len(table))
                    bounds = [0, *change.tolist()]
                    episodes.extend(f"{config}/{ep[int(b)].as_py()}" for b in bounds if len(table))
                    with np.errstate(over="ignore", invalid="ignore"):   # beyond float32: inf, refused below
                        xs.append(np.column_stack([table.column(c).to_numpy() for c in inputs]).astype(np.float32))
                        ys.append(np.column_stack([table.column(c).to_numpy() for c in TARGET]).astype(np.float32))
                except Exception:
                    for check in checks:          # what a damaged file breaks, named as damaged
                        check()
                    raise
        for check in checks:                      # before anything read is used
            check()
    distinct = sorted(set(round(p, 9) for p in periods.values()))
    if len(distinct) > 1 and not same_period(distinct[0], distinct[-1]):
        listed = ", ".join(f"{c} {p * 1e3:g} ms" for c, p in periods.items())
        raise DataError(f"the configs' frames have different periods ({listed}); one model takes one "
                        "frame period: name configs of one rate in --configs")
    if len(set(efforts.values())) > 1:
        listed = ", ".join(f"{c} {describe_effort(q)}" for c, q in efforts.items())
        raise DataError(f"the configs' current columns hold different efforts ({listed}); one model takes one: "
                        "name configs of one effort in --configs")
    x = np.ascontiguousarray(np.concatenate(xs))
    y = np.ascontiguousarray(np.concatenate(ys))
    if len(x) == 0:
        raise DataError(f"{root} {configs} {split} split holds no frames")
    if not (np.isfinite(x).all() and np.isfinite(y).all()):
        raise DataError(f"{root} {configs} {split} holds non-finite values; verify the release")
    period = next(iter(periods.values()), None)
    effort: EffortQuantity = next(iter(efforts.values()), "current")
    return Frames(x, y, np.unique(np.asarray(starts, dtype=np.int64)), tuple(episodes), period, effort)


def window_ends(frames: Frames, length: int) -> np.ndarray:
    """Indices of frames that end a full window of `length` frames inside one episode."""
    if length <= 1:
        return np.arange(len(frames), dtype=np.int64)
    parts = [np.arange(a + length - 1, b, dtype=np.int64)
             for a, b in zip(frames.starts[:-1], frames.starts[1:]) if b - a >= length]
    if not parts:
        raise DataError(f"no episode is {length} frames long; use shorter windows or longer episodes")
    return np.concatenate(parts)


HOLDOUT = 0.1      # share of each training episode's end held out when a config has no validation split

Notify = Callable[[str], None]


def notify_or_warn(notify: Notify | None, text: str) -> None:
    if notify is not None:
        notify(text)
    else:
        warnings.warn(text, stacklevel=3)


def hold_out_tails(frames: Frames, share: float, select: Callable[[str], bool]) -> tuple[Frames, Frames]:
    """(kept, held out): the last `share` of each selected episode, in time, held out; other
    episodes (and episodes of one frame) stay whole in `kept`. Both keep episodes contiguous."""
    keep_parts: list[np.ndarray] = []
    out_parts: list[np.ndarray] = []
    keep_starts, out_starts = [0], [0]
    keep_eps: list[str] = []
    out_eps: list[str] = []
    for name, a, b in zip(frames.episodes, frames.starts[:-1], frames.starts[1:]):
        a, b = int(a), int(b)
        cut = b - (max(1, round(share * (b - a))) if select(name) and b - a >= 2 else 0)
        keep_parts.append(np.arange(a, cut))
        keep_starts.append(keep_starts[-1] + cut - a)
        keep_eps.append(name)
        if cut < b:
            out_parts.append(np.arange(cut, b))
            out_starts.append(out_starts[-1] + b - cut)
            out_eps.append(name)

    def take(parts: list[np.ndarray], starts: list[int], eps: list[str]) -> Frames:
        idx = np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)
        return Frames(frames.x[idx], frames.y[idx], np.asarray(starts, dtype=np.int64), tuple(eps), frames.period,
                      frames.effort)

    return take(keep_parts, keep_starts, keep_eps), take(out_parts, out_starts, out_eps)


def validation_frames(release: str | Path, names: tuple[str, ...], inputs: tuple[str, ...], train_frames: Frames,
                verify: bool, notify: Notify | None) -> tuple[Frames, Frames, dict]:
    """(training frames, validation frames, what the checkpoint records about validation):
    the configs' validation splits; for a config without one, the last HOLDOUT of each of
    its training episodes, in time, said through `notify`."""
    lacking = tuple(c for c in names if not has_split(release, c, "validation"))
    having = tuple(c for c in names if c not in lacking)
    parts = [load(release, having, "validation", inputs, verify=verify)] if having else []
    record: dict = {"splits": list(having)}
    if lacking:
        train_frames, held = hold_out_tails(train_frames, HOLDOUT, lambda e: e.split("/", 1)[0] in lacking)
        if len(held) == 0:
            raise DataError(f"{', '.join(lacking)} has no validation split and its training episodes are too short "
                            "to hold out a part: collect longer or more episodes")
        parts.append(held)
        record["held_out"] = {"configs": list(lacking), "share": HOLDOUT, "episodes": len(held.episodes),
                              "frames": len(held)}
        notify_or_warn(notify, f"{', '.join(lacking)} {'has' if len(lacking) == 1 else 'have'} no validation split: "
                        f"held out the last {HOLDOUT:.0%} of each of {len(held.episodes)} training episode(s) "
                        f"in time ({len(held):,} frames) as validation")
    val = parts[0] if len(parts) == 1 else concat(*parts)
    return train_frames, val, record


def signal_settings(release: str | Path, frames: Frames) -> dict:
    """What the release's frames were made with, which an online estimator must reproduce
    and later data must match: the frame period (s), the derivative filter of q̇ and q̈ and
    what the current columns hold (effort_quantity: "current", motor current in A, or
    "torque", joint torque in Nm; effort: where they came from, in words)."""
    manifest = read_manifest(release)
    resampling = (manifest.get("converter") or {}).get("resampling")
    rate = resampling.get("rate") if isinstance(resampling, dict) else None
    clock = ("the control period of the robot's logs" if rate is None else
             "native: the joint states' own stamps" if rate == "native" else f"resampled to {rate:g} Hz")
    return {"period": frames.period if frames.period else 0.01,
            "derivative": (manifest.get("converter") or {}).get("derivative", {}),
            "effort": effort_meaning(manifest, frames.effort), "effort_quantity": frames.effort,
            "clock": clock}


def concat(a: Frames, *more: Frames) -> Frames:
    for b in more:
        a = Frames(np.concatenate([a.x, b.x]), np.concatenate([a.y, b.y]),
                   np.concatenate([a.starts, b.starts[1:] + len(a)]), a.episodes + b.episodes, a.period, a.effort)
    return a
