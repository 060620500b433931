"""Shared helper of the benchmarks: merge one script's figures into bench/results.json atomically.

The document is {script: {figure: value, ...}, "measured_at": ISO time, "machine": {...}}; each script
replaces only its own section, so scripts can run in any order (and concurrently: a lock file
serialises the read-modify-write).
"""

from __future__ import annotations

import datetime
import fcntl
import json
import os
import platform
import tempfile
from pathlib import Path

from vlmimic_pipeline.io.artifacts import atomic_write_bytes

RESULTS = Path(__file__).resolve().parent / "results.json"


def machine() -> dict:
    """What the figures were measured on (they mean little without it)."""
    return {"platform": platform.platform(), "python": platform.python_version(),
            "processor": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
            "load_avg_1m": round(os.getloadavg()[0], 2)}


def merge(script: str, figures: dict, path: Path = RESULTS) -> Path:
    """Replace ``script``'s section of the results document with ``figures`` (temp file, fsync, replace)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # the lock lives outside the repository so it never shows up as an untracked file
    with open(Path(tempfile.gettempdir()) / "vlmimic-bench-results.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)       # two scripts finishing together must not lose a section
        try:
            document = json.loads(path.read_text()) if path.exists() else {}
        except json.JSONDecodeError:
            document = {}                      # a hand-broken file is replaced rather than kept broken
        document[script] = json.loads(json.dumps(figures, default=float))   # numpy scalars -> float
        document["measured_at"] = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
        document["machine"] = machine()
        atomic_write_bytes(path, (json.dumps(document, indent=2, sort_keys=True) + "\n").encode())
    return path


def ratio(numerator: float, denominator: float) -> float | None:
    """numerator / denominator, or None when the floor is zero (a ratio against nothing means nothing)."""
    return None if not denominator else float(numerator) / float(denominator)
