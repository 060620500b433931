"""Pictures of interactions as a reasoner (and a person) sees them: two orthographic views.

Grasp poses are drawn on the object's box with index labels; trajectories on the master's box with
keypoint labels. The PNGs are stored with the constraints they explain.
"""

from __future__ import annotations

import cv2
import numpy as np

PANEL = 260
VIEWS = (("top (x right, y up)", 0, 1), ("side (x right, z up)", 0, 2))


def _panel(extents_list, points_list, title: str):
    span = max(0.05, float(np.max(np.abs(np.concatenate([
        np.concatenate([np.asarray(e) / 2 for e in extents_list]),
        np.concatenate([np.abs(np.asarray(p)).ravel() for p in points_list]) if points_list else np.zeros(1)])))))
    scale = (PANEL / 2 - 24) / span
    image = np.full((PANEL, PANEL, 3), 255, np.uint8)
    cv2.putText(image, title, (6, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (60, 60, 60), 1, cv2.LINE_AA)
    return image, scale


def _to_pixel(point, a: int, b: int, scale: float):
    return int(PANEL / 2 + point[a] * scale), int(PANEL / 2 - point[b] * scale)


def _png(panels) -> bytes:
    ok, data = cv2.imencode(".png", np.concatenate(panels, axis=1))
    return data.tobytes()


def render_grasps(extents, T_object_tcps: list[np.ndarray], label: str = "") -> bytes:
    """The object's box and each grasp: a dot at the TCP, a line back along the approach, its index."""
    panels = []
    for name, a, b in VIEWS:
        image, scale = _panel([extents], [T[:3, 3] for T in T_object_tcps] or [np.zeros(3)], f"{label} {name}")
        half = np.asarray(extents) / 2
        cv2.rectangle(image, _to_pixel(-half, a, b, scale), _to_pixel(half, a, b, scale), (120, 120, 120), 2)
        for i, T in enumerate(T_object_tcps):
            tip = T[:3, 3]
            tail = tip - T[:3, 2] * 0.6 * max(half)
            cv2.line(image, _to_pixel(tail, a, b, scale), _to_pixel(tip, a, b, scale), (40, 90, 220), 2)
            cv2.circle(image, _to_pixel(tip, a, b, scale), 4, (30, 30, 200), -1)
            x, y = _to_pixel(tail, a, b, scale)
            cv2.putText(image, str(i), (x + 3, y - 3), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
        panels.append(image)
    return _png(panels)


def render_trajectory(master_extents, keypoint_sets: list[np.ndarray], label: str = "") -> bytes:
    """The master's box and each trajectory of the slave in the master frame, keypoints numbered."""
    colours = [(200, 80, 30), (30, 150, 30), (160, 40, 160), (20, 120, 200), (90, 90, 90)]
    panels = []
    for name, a, b in VIEWS:
        points = [np.asarray(k)[:, :3] for k in keypoint_sets]
        image, scale = _panel([master_extents], points, f"{label} {name}")
        half = np.asarray(master_extents) / 2
        cv2.rectangle(image, _to_pixel(-half, a, b, scale), _to_pixel(half, a, b, scale), (120, 120, 120), 2)
        for n, path in enumerate(points):
            colour = colours[n % len(colours)]
            pixels = [_to_pixel(p, a, b, scale) for p in path]
            cv2.polylines(image, [np.array(pixels, np.int32)], False, colour, 1, cv2.LINE_AA)
            for i, pixel in enumerate(pixels):
                cv2.circle(image, pixel, 3, colour, -1)
                if n == 0:
                    cv2.putText(image, str(i), (pixel[0] + 3, pixel[1] - 3), cv2.FONT_HERSHEY_SIMPLEX, 0.35,
                                (0, 0, 0), 1, cv2.LINE_AA)
        panels.append(image)
    return _png(panels)
