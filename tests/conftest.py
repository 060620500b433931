"""Shared fixtures: tiny demonstration videos recorded by the simulator (a few seconds each)."""

from __future__ import annotations

from pathlib import Path

import pytest

TINY_FPS = 8.0          # half the default frame rate: ~40 frames per demo, still several per contact


@pytest.fixture(scope="session")
def tiny_demos(tmp_path_factory) -> dict[str, Path]:
    """One short demonstration per task of the skeleton, recorded at a low frame rate."""
    from vlmimic_pipeline.sim.recorder import record

    folder = tmp_path_factory.mktemp("demos")
    return {task: record(task, "seen", seed, folder / task / f"{task}_tiny.mcap", fps=TINY_FPS).path
            for task, seed in (("put_block_on_plate", 11), ("open_drawer", 12))}
