"""Human-hand detection and retargeting over any video, for a person to inspect (`vlmimic hands`).

Reads an RGB video (mp4 or anything OpenCV decodes) or a demonstration MCAP (with or without
depth). Frames with depth get the full 3-D gripper (lifting, ICP, retargeting); frames without get a
"2d" gripper whose frame comes from the pixels and the model's relative depth (no metric position).
Writes ``hands.json`` (the summary plus per-frame landmarks) and ``contact_sheet.png``.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np

from vlmimic_pipeline.io.artifacts import atomic_write_bytes
from vlmimic_pipeline.perception.hand_retarget import (
    BONES, INDEX_TIP, THUMB_TIP, GraspSmoother, HandGeometryError, RetargetConfig, grasp_from_landmarks,
    landmark_jitter_px)

SHEET_TILES = 12
TILE_WIDTH = 480
MCAP_SUFFIXES = (".mcap",)


class HandReportError(ValueError):
    """A video the hand report cannot read."""

    def __init__(self, path, reason: str):
        super().__init__(f"{path}: {reason}")


def _video_frames(path: Path) -> tuple[Iterator, int, float]:
    """(frames with .index .color .depth_m .K .T_world_camera, frame count, fps)."""
    if path.suffix.lower() in MCAP_SUFFIXES:
        from vlmimic_pipeline.io.mcap_video import DemoVideo

        video = DemoVideo(path)
        return video.frames(), len(video), float(video.info.fps)
    capture = cv2.VideoCapture(str(path))
    if not capture.isOpened():
        raise HandReportError(path, "not a video OpenCV can decode")
    count = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
    fps = float(capture.get(cv2.CAP_PROP_FPS) or 0.0)

    def frames():
        index = 0
        try:
            while True:
                ok, bgr = capture.read()
                if not ok:
                    return
                yield SimpleNamespace(index=index, color=cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), depth_m=None,
                                      K=None, T_world_camera=None)
                index += 1
        finally:
            capture.release()

    return frames(), count, fps


def _grasp_2d(hand) -> tuple[np.ndarray, float]:
    """Grasp frame from (u, v, relative z) in pixel units: image-aligned axes, aperture in pixels."""
    points = np.column_stack([hand.uv, hand.rel_z_px])
    return grasp_from_landmarks(points, hand.handedness, RetargetConfig(finger_thickness_m=0.0,
                                                                        max_aperture_m=np.inf))


def _project_axes(record: dict, K: np.ndarray | None, length_px: float) -> tuple[np.ndarray, list[np.ndarray]]:
    """The TCP pixel and the pixel ends of its x, y, z axes."""
    pose = np.asarray(record["tcp"])
    if record["mode"] == "3d":
        length_m = 0.05
        ends = [pose[:3, 3]] + [pose[:3, 3] + length_m * pose[:3, i] for i in range(3)]
        pixels = [K[:2, :2] @ (p[:2] / p[2]) + K[:2, 2] for p in ends]
        return pixels[0], pixels[1:]
    centre = pose[:2, 3]        # orthographic: drop the relative-depth component
    return centre, [centre + length_px * pose[:2, i] for i in range(3)]


def _draw(rgb: np.ndarray, record: dict | None, K) -> np.ndarray:
    image = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    scale = TILE_WIDTH / image.shape[1]
    image = cv2.resize(image, (TILE_WIDTH, round(image.shape[0] * scale)), interpolation=cv2.INTER_AREA)
    label = f"#{record['index'] if record else '?'}"
    if record is None or record.get("landmarks_px") is None:
        cv2.putText(image, label + " no hand", (5, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 255), 1)
        return image
    uv = np.asarray(record["landmarks_px"]) * scale
    for a, b in BONES:
        cv2.line(image, tuple(np.round(uv[a]).astype(int)), tuple(np.round(uv[b]).astype(int)), (255, 255, 255), 1)
    for i, p in enumerate(uv):
        colour = (0, 200, 255) if i in (THUMB_TIP, INDEX_TIP) else (0, 255, 0)
        cv2.circle(image, tuple(np.round(p).astype(int)), 3, colour, -1)
    if record.get("tcp") is not None:
        centre, ends = _project_axes(record, K, 0.6 * float(np.linalg.norm(uv[9] - uv[0])) / scale)
        centre = np.round(centre * scale).astype(int)
        for end, colour in zip(ends, ((0, 0, 255), (0, 255, 0), (255, 0, 0))):       # x red, y green, z blue
            cv2.arrowedLine(image, tuple(centre), tuple(np.round(end * scale).astype(int)), colour, 2, tipLength=0.25)
        opening = (f"{record['aperture']*1000:.0f} mm" if record["mode"] == "3d" else f"{record['aperture']:.0f} px")
        label += f" {record['mode']} {opening}"
    cv2.putText(image, label, (5, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 255, 255), 1)
    return image


def contact_sheet(tiles: list[np.ndarray], columns: int = 4) -> np.ndarray:
    height = max(t.shape[0] for t in tiles)
    padded = [np.pad(t, ((0, height - t.shape[0]), (0, 0), (0, 0))) for t in tiles]
    padded += [np.zeros_like(padded[0])] * (-len(padded) % columns)
    rows = [np.concatenate(padded[i:i + columns], axis=1) for i in range(0, len(padded), columns)]
    return np.concatenate(rows, axis=0)


def hand_report(video_path, out_dir, *, max_width: int = 640, progress: Callable[[str], None] | None = None,
                tiles: int = SHEET_TILES) -> dict:
    """Detect and retarget the hand in every frame; write hands.json and contact_sheet.png under out_dir.

    Returns the DESIGN §8 ``hands`` document (video, frames, detected, jitter_px, gripper) plus
    detection rate, residual jitter, detection frames/s and the written paths.
    """
    from vlmimic_pipeline.geometry import matrix_to_pose
    from vlmimic_pipeline.perception.human_hand import HumanHandTracker, MediapipeHandDetector

    video_path, out_dir = Path(video_path), Path(out_dir)
    if not video_path.exists():
        raise HandReportError(video_path, "no such file")
    frames, count, fps = _video_frames(video_path)
    tracker = HumanHandTracker(max_width=max_width)
    smoother = GraspSmoother(tracker.smoothing)
    records, tracks, keep = [], [], {}
    sheet_every = max(1, count // tiles) if count else 1
    detect_s = 0.0
    with MediapipeHandDetector(max_width=max_width) as detector:
        for frame in frames:
            started = time.perf_counter()
            hand = detector.detect(frame.color)
            detect_s += time.perf_counter() - started
            record = {"index": frame.index, "landmarks_px": None, "tcp": None, "mode": None, "aperture": None}
            tracks.append(None if hand is None else hand.uv)
            if hand is not None:
                record.update(landmarks_px=hand.uv.tolist(), handedness=hand.handedness, score=hand.score)
                estimate = None
                has_depth = frame.depth_m is not None and np.any(frame.depth_m > 0)
                if has_depth:
                    estimate, details = tracker.estimate(hand, frame)
                try:
                    if estimate is not None:
                        smoothed = smoother.update(details["tcp_camera"], estimate.aperture_m)
                        world = smoothed[0] if frame.T_world_camera is None else frame.T_world_camera @ smoothed[0]
                        record.update(mode="3d", tcp=smoothed[0].tolist(), aperture=smoothed[1],
                                      pose7=matrix_to_pose(world).tolist(),
                                      depth_landmarks=int(details["from_depth"].sum()),
                                      icp_applied=bool(details["icp"].get("applied", False)))
                    else:
                        smoothed = smoother.update(*_grasp_2d(hand))
                        record.update(mode="2d", tcp=smoothed[0].tolist(), aperture=smoothed[1])
                except HandGeometryError as error:        # e.g. tips that coincide: no frame, still detected
                    record["reason"] = str(error)
            else:
                smoother.update(None, None)
            records.append(record)
            if frame.index % sheet_every == 0 and len(keep) < tiles:
                keep[frame.index] = _draw(frame.color, record, frame.K)
            if progress and frame.index % 100 == 0:
                progress(f"{video_path.name}: frame {frame.index}/{count}")
    if not records:
        raise HandReportError(video_path, "no frames could be decoded")

    detected = sum(r["landmarks_px"] is not None for r in records)
    steps = landmark_jitter_px(tracks)
    residual = [float(np.linalg.norm(b - (a + c) / 2, axis=1).mean())      # off the neighbours' midpoint:
                for a, b, c in zip(tracks, tracks[1:], tracks[2:])         # noise, not steady motion
                if a is not None and b is not None and c is not None]
    modes = [r["mode"] for r in records if r["mode"]]
    summary = {
        "video": str(video_path), "frames": len(records), "detected": detected,
        "jitter_px": {"median": float(np.median(steps)) if len(steps) else None,
                      "p95": float(np.percentile(steps, 95)) if len(steps) else None},
        "gripper": "3d" if modes and modes.count("3d") >= len(modes) / 2 else "2d",
        "detection_rate": detected / len(records),
        "jitter_residual_px": {"median": float(np.median(residual)) if residual else None,
                               "p95": float(np.percentile(residual, 95)) if residual else None},
        "detection_fps": len(records) / detect_s if detect_s else None,
        "fps": fps,
    }
    out_dir.mkdir(parents=True, exist_ok=True)
    sheet_path = out_dir / "contact_sheet.png"
    ok, png = cv2.imencode(".png", contact_sheet(list(keep.values())))
    if not ok:
        raise HandReportError(sheet_path, "could not encode the contact sheet")
    atomic_write_bytes(sheet_path, png.tobytes())
    summary["contact_sheet"] = str(sheet_path)
    summary["report"] = str(out_dir / "hands.json")
    atomic_write_bytes(out_dir / "hands.json", json.dumps({**summary, "per_frame": records}).encode())
    return summary
