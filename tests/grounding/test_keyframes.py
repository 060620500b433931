"""Keyframe selection over accumulated visual change, on tiny synthetic images."""

from __future__ import annotations

from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from vlmimic_pipeline.grounding.keyframes import KeyframeConfig, change_scores, choose_keyframes, select_keyframes


def test_change_scores_are_mean_absolute_grey_differences():
    grays = [np.zeros((4, 4), np.uint8), np.full((4, 4), 10, np.uint8), np.full((4, 4), 10, np.uint8),
             np.zeros((4, 4), np.uint8)]
    grays[2][0, 0] = 26                      # one pixel of 16 changes by 16 -> mean 1
    np.testing.assert_allclose(change_scores(grays), [0.0, 10.0, 1.0, 11.0])


@pytest.mark.parametrize("scores, count, expected", [
    # steady change: levels at thirds of the cumulative total
    ([0, 1, 1, 1, 1, 1, 1, 1, 1, 1], 2, [(0, "first"), (3, "motion"), (6, "motion"), (9, "last")]),
    # all change in one frame: every level lands on it, chosen once
    ([0, 0, 0, 0, 10, 0, 0, 0, 0, 0], 3, [(0, "first"), (4, "motion"), (9, "last")]),
    # change concentrated late: keyframes crowd where the motion is
    ([0, 0, 0, 0, 0, 0, 1, 1, 1, 1], 3, [(0, "first"), (6, "motion"), (7, "motion"), (8, "motion"), (9, "last")]),
    # a still video: only the ends
    ([0, 0, 0, 0, 0], 3, [(0, "first"), (4, "last")]),
    # asking for none
    ([0, 5, 5, 5], 0, [(0, "first"), (3, "last")]),
])
def test_choose_keyframes(scores, count, expected):
    assert choose_keyframes(np.asarray(scores, float), count) == expected


@pytest.mark.parametrize("length, count", [(2, 5), (10, 8), (50, 8), (7, 20)])
def test_choose_keyframes_always_includes_first_and_last_once(length, count):
    scores = np.random.default_rng(length).uniform(0.0, 3.0, length)
    chosen = choose_keyframes(scores, count)
    indices = [index for index, _ in chosen]
    assert chosen[0] == (0, "first")
    assert chosen[-1] == (length - 1, "last")
    assert indices == sorted(set(indices))
    assert len(chosen) <= min(length, count + 2)


def fake_video(count: int = 6):
    """A grey square sliding right on a black 32x24 image, 10 ms apart."""
    frames = []
    for i in range(count):
        color = np.zeros((24, 32, 3), np.uint8)
        color[8:16, 4 * i:4 * i + 8] = (200, 120, 40)
        frames.append(SimpleNamespace(color=color, stamp_ns=1_000 + 10_000_000 * i))
    return SimpleNamespace(frames=lambda: iter(frames))


def test_select_keyframes_table():
    table = select_keyframes(fake_video(), KeyframeConfig(count=2, jpeg_quality=90))
    assert list(table.columns) == ["frame", "stamp_ns", "score", "reason", "jpeg"]
    assert table["frame"].iloc[0] == 0 and table["frame"].iloc[-1] == 5
    assert table["reason"].iloc[0] == "first" and table["reason"].iloc[-1] == "last"
    assert table["stamp_ns"].iloc[-1] == 1_000 + 50_000_000
    assert table["score"].iloc[0] == 0.0
    assert (table["score"].iloc[1:] > 0).all()
    image = cv2.imdecode(np.frombuffer(table["jpeg"].iloc[-1], np.uint8), cv2.IMREAD_COLOR)
    assert image.shape == (24, 32, 3)
    # JPEG stores BGR: the square's red channel (200) is the last one after decoding
    assert image[12, 24, 2] == pytest.approx(200, abs=12)
    assert image[12, 24, 0] == pytest.approx(40, abs=12)
