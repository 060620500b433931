"""Keyframe selection: frames spread evenly over the video's accumulated visual change."""

from __future__ import annotations

import cv2
import numpy as np
import pandas as pd
from pydantic import BaseModel


class KeyframeConfig(BaseModel):
    count: int = 8                 # keyframes besides the first and last frame
    jpeg_quality: int = 85


def change_scores(grays: list[np.ndarray]) -> np.ndarray:
    """Mean absolute grey-level change to the previous frame (0 for the first)."""
    scores = [0.0]
    for previous, current in zip(grays, grays[1:]):
        scores.append(float(np.mean(cv2.absdiff(previous, current))))
    return np.asarray(scores)


def choose_keyframes(scores: np.ndarray, count: int) -> list[tuple[int, str]]:
    """First, last, and ``count`` frames at equal steps of cumulative change."""
    n = len(scores)
    chosen = {0: "first", n - 1: "last"}
    total = np.cumsum(scores)
    if total[-1] > 0:
        for level in np.linspace(0, total[-1], count + 2)[1:-1]:
            index = int(np.searchsorted(total, level))
            chosen.setdefault(min(index, n - 1), "motion")
    return sorted(chosen.items())


def select_keyframes(video, config: KeyframeConfig) -> pd.DataFrame:
    """Keyframe table: frame, stamp_ns, score, reason, jpeg."""
    grays, colours, stamps = [], [], []
    for frame in video.frames():
        grays.append(cv2.cvtColor(frame.color, cv2.COLOR_RGB2GRAY))
        colours.append(frame.color)
        stamps.append(frame.stamp_ns)
    scores = change_scores(grays)
    rows = []
    for index, reason in choose_keyframes(scores, config.count):
        ok, jpeg = cv2.imencode(".jpg", cv2.cvtColor(colours[index], cv2.COLOR_RGB2BGR),
                                [cv2.IMWRITE_JPEG_QUALITY, config.jpeg_quality])
        rows.append({"frame": index, "stamp_ns": int(stamps[index]), "score": float(scores[index]),
                     "reason": reason, "jpeg": jpeg.tobytes()})
    return pd.DataFrame(rows)
