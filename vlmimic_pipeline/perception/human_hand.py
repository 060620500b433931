"""The "human" hand tracker: MediaPipe Hands on the colour image, lifted with depth, as a gripper.

MediaPipe 0.10.14 is the last release whose wheels carry the palm-detection and landmark models
inside the package, so it runs offline. It is an optional extra (``pip install -e '.[hands]'``) and
imported only when a detector is built; the rest of the package loads without it.
"""

from __future__ import annotations

import numpy as np

from vlmimic_pipeline.perception.hand import HandEstimate, register_hand_tracker
from vlmimic_pipeline.perception.hand_retarget import (
    GraspSmoother, HandLandmarks2D, LiftConfig, RetargetConfig, grasp_from_landmarks, hand_mask,
    lift_landmarks, refine_with_icp)
from vlmimic_pipeline.perception.pointcloud import backproject

INSTALL_HINT = "pip install --no-deps mediapipe==0.10.14 absl-py attrs flatbuffers (the 'hands' extra)"


class HandModelUnavailable(ImportError):
    """MediaPipe (the hand landmark model) is not installed or does not load."""


def _import_mediapipe():
    """MediaPipe, after one compatibility fix for protobuf >= 5.

    The project's foxglove schemas need protobuf >= 5.29, which dropped
    ``SymbolDatabase.GetPrototype`` and ``MessageFactory.GetPrototype``; MediaPipe 0.10.14 still
    calls them to decode its landmark lists. ``message_factory.GetMessageClass`` is their documented
    replacement, so the missing methods are added as thin aliases (nothing else changes).
    """
    from google.protobuf import message_factory, symbol_database

    def get_prototype(_self, descriptor):
        return message_factory.GetMessageClass(descriptor)

    for cls in (symbol_database.SymbolDatabase, message_factory.MessageFactory):
        if not hasattr(cls, "GetPrototype"):
            cls.GetPrototype = get_prototype
    try:
        import mediapipe
        from mediapipe.python.solutions import hands
    except ImportError as error:
        raise HandModelUnavailable(f"the human hand tracker needs MediaPipe 0.10.14: {INSTALL_HINT} "
                                   f"({error})") from error
    return mediapipe, hands


class MediapipeHandDetector:
    """2-D landmarks of the most confident hand per image, in video mode (tracking between frames).

    Images wider than ``max_width`` are downscaled for the model (landmarks are normalised, so the
    pixels come back at full resolution). ``mirrored`` says the video is a selfie view: MediaPipe
    labels handedness as if it were, so for an ordinary camera its label is swapped.
    """

    def __init__(self, *, max_width: int = 640, model_complexity: int = 1, min_detection_confidence: float = 0.5,
                 min_tracking_confidence: float = 0.5, mirrored: bool = False, static_images: bool = False):
        import warnings

        _, hands = _import_mediapipe()
        self.max_width, self.mirrored = max_width, mirrored
        with warnings.catch_warnings():    # protobuf 6 deprecates a call MediaPipe makes building its graph
            warnings.simplefilter("ignore", DeprecationWarning)
            self._model = hands.Hands(static_image_mode=static_images, max_num_hands=1,
                                      model_complexity=model_complexity,
                                      min_detection_confidence=min_detection_confidence,
                                      min_tracking_confidence=min_tracking_confidence)

    def detect(self, rgb: np.ndarray) -> HandLandmarks2D | None:
        import cv2

        rgb = np.ascontiguousarray(rgb, dtype=np.uint8)
        height, width = rgb.shape[:2]
        if width > self.max_width:
            small = cv2.resize(rgb, (self.max_width, round(height * self.max_width / width)),
                               interpolation=cv2.INTER_AREA)
        else:
            small = rgb
        result = self._model.process(small)
        if not result.multi_hand_landmarks:
            return None
        landmarks = result.multi_hand_landmarks[0].landmark
        normalised = np.array([[p.x, p.y, p.z] for p in landmarks])
        label, score = None, 1.0
        if result.multi_handedness:
            category = result.multi_handedness[0].classification[0]
            score = float(category.score)
            said = category.label.lower()
            label = said if self.mirrored else {"left": "right", "right": "left"}.get(said)
        return HandLandmarks2D(normalised[:, :2] * [width, height], normalised[:, 2] * width, label, score)

    def close(self) -> None:
        self._model.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


@register_hand_tracker("human")
class HumanHandTracker:
    """A human hand from pixels and depth, retargeted to a parallel gripper (not privileged).

    Per frame: MediaPipe landmarks, lifted with the aligned depth (robust to holes and bleeding),
    refined by ICP against the hand's own points, turned into a grasp frame and aperture, smoothed
    over time, and expressed in the world frame (the camera frame if the video has no camera pose).
    The estimate's mask is the hand's pixels, so hand-object distances use its observed points.
    """

    privileged = False
    kind = "human"

    def __init__(self, *, smoothing: float = 0.5, icp: bool = True, max_width: int = 640,
                 model_complexity: int = 1, min_detection_confidence: float = 0.5, mirrored: bool = False,
                 finger_thickness_m: float = RetargetConfig.finger_thickness_m,
                 tolerance_m: float = LiftConfig.tolerance_m):
        self.smoothing, self.icp = smoothing, icp
        self.detector_config = dict(max_width=max_width, model_complexity=model_complexity,
                                    min_detection_confidence=min_detection_confidence, mirrored=mirrored)
        self.retarget = RetargetConfig(finger_thickness_m=finger_thickness_m)
        self.lift = LiftConfig(tolerance_m=tolerance_m)

    def estimate(self, hand: HandLandmarks2D, frame) -> tuple[HandEstimate | None, dict]:
        """One frame's estimate from its landmarks (camera-frame pose before smoothing), or None."""
        depth = np.asarray(frame.depth_m, np.float32)
        lifted = lift_landmarks(hand, depth, frame.K, self.lift)
        details = {"landmarks_px": hand.uv, "handedness": hand.handedness, "score": hand.score}
        if lifted is None:
            return None, {**details, "reason": "no depth at the hand"}
        mask = hand_mask(hand, depth.shape, depth, lifted.points)
        if self.icp:
            lifted = refine_with_icp(lifted, backproject(depth, frame.K, mask), surface_offset_m=self.lift.surface_offset_m)
            mask = hand_mask(hand, depth.shape, depth, lifted.points)
        pose, aperture = grasp_from_landmarks(lifted.points, hand.handedness, self.retarget)
        details.update(landmarks_camera=lifted.points, from_depth=lifted.from_depth, icp=lifted.icp,
                       tcp_camera=pose)
        return HandEstimate(pose7=np.zeros(7), aperture_m=aperture, mask=mask, details=details), details

    def track(self, frames) -> list[HandEstimate | None]:
        from vlmimic_pipeline.geometry import matrix_to_pose

        smoother = GraspSmoother(self.smoothing)
        out: list[HandEstimate | None] = []
        with MediapipeHandDetector(**self.detector_config) as detector:
            for frame in frames:
                hand = detector.detect(frame.color)
                estimate = None if hand is None else self.estimate(hand, frame)[0]
                smoothed = smoother.update(None if estimate is None else estimate.details["tcp_camera"],
                                           None if estimate is None else estimate.aperture_m)
                if estimate is not None:
                    tcp, estimate.aperture_m = smoothed
                    world = tcp if frame.T_world_camera is None else np.asarray(frame.T_world_camera) @ tcp
                    estimate.pose7 = matrix_to_pose(world)
                out.append(estimate)
        return out
