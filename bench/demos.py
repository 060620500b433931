"""Shared helper of the benchmarks: recorded demonstrations, cached across runs in a temp folder."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

CACHE = Path(os.environ.get("VLMIMIC_BENCH_CACHE", Path(tempfile.gettempdir()) / "vlmimic-bench"))


def demo(task: str = "open_drawer", seed: int = 1, *, fps: float = 15.0, width: int = 320, height: int = 240,
         folder: Path | None = None) -> Path:
    """Path of a recorded demo of ``task``; recorded once (the recorder is deterministic per seed)."""
    from vlmimic_pipeline.sim.recorder import record

    folder = Path(folder) if folder is not None else CACHE / f"{width}x{height}@{fps:g}"
    path = folder / f"{task}_seen_{seed}.mcap"
    if not path.exists():
        record(task, "seen", seed, path, fps=fps, width=width, height=height)
    return path
