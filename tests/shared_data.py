"""Where the shared read-only data lives (YCB models, the real hand video): never copied into the repo.

It sits beside the project (`../shared`); a clone elsewhere finds it through $VLMIMIC_SHARED or the
workspace's /work/shared. Tests that need it fail (never skip) when it is missing.
"""

from __future__ import annotations

import os
from pathlib import Path

_CANDIDATES = [os.environ.get("VLMIMIC_SHARED"), Path(__file__).resolve().parents[2] / "shared", "/work/shared"]
SHARED = next((Path(c) for c in _CANDIDATES if c and Path(c).is_dir()), Path(__file__).resolve().parents[2] / "shared")
YCB = SHARED / "objects" / "ycb"
HAND_VIDEO = SHARED / "videos" / "human_hand_video.mp4"
