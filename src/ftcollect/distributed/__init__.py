"""Runs past one machine: `--executor ray[:ADDRESS]` on the recipes and `convert`.

A recipe's episodes and convert's inputs are independent pieces, each seeded or determined
by its own data alone, so they can run anywhere in any order and the result is the same
bytes. `executor.py` runs such pieces as Ray tasks (`RayExecutor`); `storage.py` is where a
run's logs go, a directory or an fsspec URL (`Destination`: a log appears under its final
name whole, or not at all). Without `--executor` (or with `--executor local`) nothing here
is imported: the recipes use their process pool and convert this process.
"""

from __future__ import annotations

from ftcollect.errors import ExecutorError


def parse_executor(spec: str | None) -> str | None:
    """--executor's value → the Ray address it names: "" for `ray` (the cluster RAY_ADDRESS
    names, or a local one started for the run), "HOST:PORT" or "ray://HOST:PORT" for
    `ray:ADDRESS`; None for `local` (or no option)."""
    if spec is None or spec == "local":
        return None
    if spec == "ray":
        return ""
    if spec.startswith("ray:") and len(spec) > 4:
        return spec[4:]
    raise ExecutorError(f"--executor {spec!r}: use local, ray (a local Ray cluster, or RAY_ADDRESS's) or "
                        "ray:ADDRESS (a running cluster: ray:10.0.0.5:6379 or ray:ray://head:10001)")
