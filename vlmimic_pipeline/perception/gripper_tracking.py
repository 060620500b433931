"""The demonstrator's gripper from RGB-D pixels: the "gripper_icp" hand tracker.

The gripper's model is sampled from the visual primitives of its URDF (palm box, wrist cylinder,
two finger boxes on their prismatic joints), in the TCP frame (+z approach, +y closing axis). It
is found once by a global search (ICP from many orientations on each neutral-coloured cluster
standing off the support plane, each start placing the model's camera-facing side on the cluster,
keeping the best fit) and then followed frame by frame: point-to-plane ICP from a constant-velocity
prediction (and, when that fit is poor, from the last pose and from shifts along the approach axis
and the vertical, keeping the fit the depth image does not see through), against the
neutral-coloured points near it, so a coloured object held between the fingers does not pull the
fit. Pixels no nearer the camera than the scene was where the gripper was first seen are static
scene (a plate's grey centre) and are never fitted. The opening is the finger position that best
explains the points around the fingers, reported as observed only when enough of them are in view
(``details["opening_observed"]``; seen from behind, the palm hides them). A frame whose fit is poor gives None and the next frame
searches again.

The model is symmetric under a half turn about the approach axis (the fingers are alike), so the
pose is known up to that turn; evaluation compares modulo it.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from vlmimic_pipeline.geometry import invert, make_matrix, matrix_to_pose, pose_to_matrix, transform_points
from vlmimic_pipeline.paths import PROJECT_ROOT
from vlmimic_pipeline.perception.hand import HandEstimate, register_hand_tracker
from vlmimic_pipeline.perception.pixel_segmentation import (
    camera_points, colour_classes, depth_edges, fit_support_plane, foreground_mask, is_neutral)
from vlmimic_pipeline.perception.pointcloud import backproject, project

GRIPPER_URDF = PROJECT_ROOT / "assets" / "urdf" / "floating_gripper.urdf"
MAX_OPENING_M = 0.08
SAMPLE_SPACING_M = 0.004


# -- the model ------------------------------------------------------------------------------------

def _box_surface(size, spacing: float) -> np.ndarray:
    size = np.asarray(size, float)
    faces = []
    for axis in range(3):
        others = [a for a in range(3) if a != axis]
        u = np.linspace(-size[others[0]] / 2, size[others[0]] / 2, max(int(size[others[0]] / spacing), 2))
        v = np.linspace(-size[others[1]] / 2, size[others[1]] / 2, max(int(size[others[1]] / spacing), 2))
        uu, vv = np.meshgrid(u, v)
        for side in (-1, 1):
            face = np.zeros((uu.size, 3))
            face[:, others[0]], face[:, others[1]] = uu.ravel(), vv.ravel()
            face[:, axis] = side * size[axis] / 2
            faces.append(face)
    return np.concatenate(faces)


def _cylinder_surface(radius: float, length: float, spacing: float) -> np.ndarray:
    angles = np.linspace(0, 2 * np.pi, max(int(2 * np.pi * radius / spacing), 8), endpoint=False)
    zs = np.linspace(-length / 2, length / 2, max(int(length / spacing), 2))
    a, z = np.meshgrid(angles, zs)
    side = np.stack([radius * np.cos(a).ravel(), radius * np.sin(a).ravel(), z.ravel()], axis=1)
    rings = [side]
    for r in np.arange(spacing, radius, spacing):
        ang = np.linspace(0, 2 * np.pi, max(int(2 * np.pi * r / spacing), 6), endpoint=False)
        for zc in (-length / 2, length / 2):
            rings.append(np.stack([r * np.cos(ang), r * np.sin(ang), np.full_like(ang, zc)], axis=1))
    return np.concatenate(rings)


def _origin(element) -> np.ndarray:
    origin = element.find("origin") if element is not None else None
    xyz = [0.0, 0.0, 0.0] if origin is None else [float(v) for v in origin.get("xyz", "0 0 0").split()]
    rpy = [0.0, 0.0, 0.0] if origin is None else [float(v) for v in origin.get("rpy", "0 0 0").split()]
    return make_matrix(Rotation.from_euler("xyz", rpy).as_matrix(), xyz)


def _visual_points(link, spacing: float) -> np.ndarray:
    out = []
    for visual in link.findall("visual"):
        geometry = visual.find("geometry")
        box, cylinder = geometry.find("box"), geometry.find("cylinder")
        if box is not None:
            local = _box_surface([float(v) for v in box.get("size").split()], spacing)
        elif cylinder is not None:
            local = _cylinder_surface(float(cylinder.get("radius")), float(cylinder.get("length")), spacing)
        else:
            continue
        out.append(transform_points(_origin(visual), local))
    return np.concatenate(out) if out else np.zeros((0, 3))


@dataclass(frozen=True)
class GripperModel:
    """Surface samples of the gripper in its TCP frame: fixed body, and each finger at opening 0."""

    body: np.ndarray
    fingers: tuple[tuple[np.ndarray, np.ndarray], ...]     # (points at opening 0, unit joint axis)

    def points(self, opening_m: float) -> np.ndarray:
        half = float(np.clip(opening_m, 0.0, MAX_OPENING_M)) / 2
        return np.concatenate([self.body] + [p + half * axis for p, axis in self.fingers])

    def tree(self, opening_m: float) -> cKDTree:
        """KD-tree of the model at an opening rounded to OPENING_STEP_M (cached per model)."""
        key = int(round(float(np.clip(opening_m, 0.0, MAX_OPENING_M)) / OPENING_STEP_M))
        trees = _TREES.setdefault(id(self), {})
        if key not in trees:
            trees[key] = cKDTree(self.points(key * OPENING_STEP_M))
        return trees[key]


# how far the extra starts of frame-to-frame tracking lie from the prediction
FOLLOW_SHIFT_M = 0.02
FOLLOW_GOOD = 0.9          # fitness x depth agreement above which a fit is kept as is
FOLLOW_MARGIN = 0.03
FOLLOW_KEEP = 0.02         # a first fit scoring at most this much below the last frame's is kept
# frames apart (a video's keyframes), a followed fit scoring below this is checked by a search: the last
# pose can be centimetres off, and a fit of one face from it passed (scores 0.0-0.36 against ~0.9)
GAP_MIN_SCORE = 0.5
# a pixel this much nearer the camera than the static scene's depth has something new in front
BACKGROUND_MARGIN_M = 0.01
_TREES: dict[int, dict[int, cKDTree]] = {}
OPENING_STEP_M = 0.002
# finger points in view below which the opening is not measured this frame: on six of the suite's demos
# the estimate's mean error was 6-15 mm with fewer, 1.7-3 mm with more (seen from behind, the palm hides them)
OPENING_MIN_POINTS = 6


@lru_cache(maxsize=4)
def load_gripper_model(urdf_path: str = str(GRIPPER_URDF), spacing: float = SAMPLE_SPACING_M) -> GripperModel:
    """Parse the gripper URDF's visual boxes and cylinders (no mesh files needed) into a GripperModel."""
    try:
        root = ET.parse(urdf_path).getroot()
    except (OSError, ET.ParseError) as error:
        raise ValueError(f"{urdf_path}: cannot read the gripper URDF ({error})") from None
    links = {link.get("name"): link for link in root.findall("link")}
    joints = root.findall("joint")
    tcp = next((j for j in joints if j.find("child").get("link") == "tcp"), None)
    if tcp is None or "palm" not in links:
        raise ValueError(f"{urdf_path}: the gripper URDF needs links 'palm' and 'tcp'")
    T_tcp_palm = invert(_origin(tcp))
    body = transform_points(T_tcp_palm, _visual_points(links["palm"], spacing))
    fingers = []
    for joint in joints:
        if joint.get("type") != "prismatic":
            continue
        T_palm_finger = _origin(joint)
        axis = np.array([float(v) for v in joint.find("axis").get("xyz").split()])
        points = transform_points(T_tcp_palm @ T_palm_finger, _visual_points(links[joint.find("child").get("link")],
                                                                              spacing))
        fingers.append((points, (T_tcp_palm @ T_palm_finger)[:3, :3] @ axis))
    if len(fingers) != 2:
        raise ValueError(f"{urdf_path}: expected two prismatic finger joints, found {len(fingers)}")
    return GripperModel(body, tuple(fingers))


# -- registration ---------------------------------------------------------------------------------

def model_normals(tree: cKDTree, neighbours: int = 8) -> np.ndarray:
    """Unit surface normals of a model's points (sign arbitrary), from their neighbours' spread; cached per tree."""
    key = id(tree)
    if key not in _NORMALS:
        _, index = tree.query(tree.data, k=neighbours)
        local = tree.data[index] - tree.data[index].mean(axis=1, keepdims=True)
        _NORMALS[key] = np.linalg.eigh(np.einsum("nki,nkj->nij", local, local))[1][:, :, 0]
    return _NORMALS[key]


_NORMALS: dict[int, np.ndarray] = {}


def _point_to_plane_step(moved: np.ndarray, target: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, float, float]:
    """The small rigid motion that best moves ``moved`` onto the planes through ``target`` (linearised),
    with its rotation angle and translation length."""
    # written out rather than np.cross / lstsq / scipy Rotation: ICP takes ~20,000 of these steps per
    # video on a few hundred points, where those functions' call overhead was a third of tracking time
    A = np.empty((len(moved), 6))
    A[:, 0] = moved[:, 1] * normals[:, 2] - moved[:, 2] * normals[:, 1]
    A[:, 1] = moved[:, 2] * normals[:, 0] - moved[:, 0] * normals[:, 2]
    A[:, 2] = moved[:, 0] * normals[:, 1] - moved[:, 1] * normals[:, 0]
    A[:, 3:] = normals
    b = ((target - moved) * normals).sum(axis=1)
    x = np.linalg.solve(A.T @ A + _DAMPING, A.T @ b)
    return make_matrix(_rotvec_matrix(x[:3]), x[3:]), float(np.sqrt(x[:3] @ x[:3])), float(np.sqrt(x[3:] @ x[3:]))


_DAMPING = 1e-9 * np.eye(6)


def _rotvec_matrix(rotvec: np.ndarray) -> np.ndarray:
    """Rodrigues' formula: the rotation by |rotvec| radians about rotvec."""
    angle = float(np.sqrt(rotvec @ rotvec))
    if angle < 1e-12:
        return np.eye(3)
    x, y, z = rotvec / angle
    K = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * (K @ K)


def icp(observed: np.ndarray, model_tree: cKDTree, T_model_observed: np.ndarray,
        distances=(0.02, 0.01, 0.005), iterations: int = 15) -> tuple[np.ndarray, float, float]:
    """Point-to-plane ICP of observed points onto a model (its KD-tree), coarse to fine.

    Returns (T, fitness, rmse) at the finest scale: fitness is the share of observed points within
    that distance of the model. Point-to-plane because the camera sees the gripper's flat faces
    side on: point-to-point pairs slide along them a fraction of the way per iteration and stop
    millimetres short. Written on scipy rather than Open3D because the model's tree (and normals)
    is built once per opening and reused by every frame, which is what makes tracking cheap.
    """
    T = np.asarray(T_model_observed, float).copy()
    model = model_tree.data
    normals = model_normals(model_tree)
    fitness, rmse = 0.0, float("nan")
    for distance in distances:
        for _ in range(iterations):
            moved = observed @ T[:3, :3].T + T[:3, 3]
            d, index = model_tree.query(moved, k=1, distance_upper_bound=distance)
            inliers = np.isfinite(d)
            if np.count_nonzero(inliers) < 6:
                return T, 0.0, float("nan")
            step, angle, shift = _point_to_plane_step(moved[inliers], model[index[inliers]], normals[index[inliers]])
            T = step @ T
            if shift < 1e-5 and angle < 1e-4:
                break
        moved = observed @ T[:3, :3].T + T[:3, 3]
        d, _ = model_tree.query(moved, k=1, distance_upper_bound=distance)
        inliers = np.isfinite(d)
        fitness = float(np.mean(inliers))
        rmse = float(np.sqrt(np.mean(d[inliers] ** 2))) if inliers.any() else float("nan")
    return T, fitness, rmse


def _search_rotations(points: np.ndarray, turns: int = 12) -> list[np.ndarray]:
    """Starting orientations of the global search, from the cluster's principal axes.

    The palm is long along the closing axis (+y), so +y is tried along each principal axis (both
    senses), turned in ``turns`` steps about it: 72 starts, each within 15 degrees of the truth
    about that axis, from which ICP converges.
    """
    centred = points - points.mean(axis=0)
    axes = np.linalg.svd(centred, full_matrices=False)[2]
    out = []
    for axis in axes:
        for sign in (1.0, -1.0):
            y = sign * axis
            helper = np.array([1.0, 0.0, 0.0]) if abs(y[0]) < 0.9 else np.array([0.0, 0.0, 1.0])
            x = np.cross(y, helper)
            x /= np.linalg.norm(x)
            base = np.stack([x, y, np.cross(x, y)], axis=1)
            for angle in np.arange(turns) * 2 * np.pi / turns:
                out.append(base @ Rotation.from_euler("y", angle).as_matrix())
    return out


def visible_points(points_world: np.ndarray, T_world_camera: np.ndarray | None, K: np.ndarray,
                   shape: tuple[int, int], cell: int = 2, depth_margin_m: float = 0.01) -> np.ndarray:
    """Indices of the points a camera sees: those within ``depth_margin_m`` of the nearest point
    projected into their image cell (a coarse z-buffer; ``cell`` pixels square)."""
    T = np.eye(4) if T_world_camera is None else T_world_camera
    camera = transform_points(invert(T), points_world)
    z = camera[:, 2]
    u, v = np.floor(project(np.column_stack([camera[:, :2], np.maximum(z, 1e-3)]), K) / cell).astype(int).T
    height, width = shape[0] // cell + 1, shape[1] // cell + 1
    index = np.nonzero((z > 1e-3) & (u >= 0) & (u < width) & (v >= 0) & (v < height))[0]
    key = v[index] * width + u[index]
    nearest = np.full(height * width, np.inf)
    np.minimum.at(nearest, key, z[index])
    return index[z[index] <= nearest[key] + depth_margin_m]


def gripper_mask(frame, pose7, opening_m: float | None, distance_m: float = 0.008,
                 model: GripperModel | None = None) -> np.ndarray:
    """Pixels of ``frame`` whose points lie within ``distance_m`` of the gripper model posed at ``pose7``
    (in the frame's reference: world, or camera without a camera pose)."""
    model = model or load_gripper_model()
    opening = 0.08 if opening_m is None or not np.isfinite(opening_m) else opening_m
    points = camera_points(frame.depth_m, frame.K)
    T_world_camera = frame.T_world_camera if frame.T_world_camera is not None else np.eye(4)
    T_tcp_camera = invert(pose_to_matrix(pose7)) @ T_world_camera
    rows, cols = np.nonzero(frame.depth_m > 0)
    local = transform_points(T_tcp_camera, points[rows, cols])
    d, _ = model.tree(opening).query(local, k=1, distance_upper_bound=distance_m)
    mask = np.zeros(frame.depth_m.shape, bool)
    hit = np.isfinite(d)
    mask[rows[hit], cols[hit]] = True
    return mask


@dataclass
class _Fit:
    T_world_tcp: np.ndarray
    opening_m: float
    fitness: float
    rmse: float
    opening_observed: bool = False      # enough finger pixels in view to measure the opening this frame


@register_hand_tracker("gripper_icp")
class GripperICPTracker:
    """Gripper pose and opening per frame by ICP of the URDF model (see the module doc).

    ``min_fitness``: share of the observed points near the gripper that the fitted model must explain
    within the finest ICP distance; below it the frame is lost. ``mask_distance_m``: pixels whose
    points lie this close to the fitted model are the gripper's mask.
    """

    privileged = False
    kind = "gripper"

    def __init__(self, urdf: str = str(GRIPPER_URDF), min_fitness: float = 0.6, min_search_fitness: float = 0.9,
                 crop_radius_m: float = 0.17, mask_distance_m: float = 0.008, min_cluster_pixels: int = 80,
                 max_points: int = 500, max_rmse_m: float = 0.003, search_every: int = 4,
                 initial_pose7=None):
        self.model = load_gripper_model(urdf)
        self.min_fitness = min_fitness
        self.min_search_fitness = min_search_fitness
        self.max_points = max_points
        self.max_rmse_m = max_rmse_m
        self.search_every = search_every
        self.max_clusters = 3
        self.crop_radius_m = crop_radius_m
        self.mask_distance_m = mask_distance_m
        self.min_cluster_pixels = min_cluster_pixels
        # a known starting pose (a user's click, a test) skips the first global search
        self.initial_pose7 = None if initial_pose7 is None else np.asarray(initial_pose7, float)
        self.reset()

    def reset(self) -> None:
        self._plane = None
        self._history: list[np.ndarray] = []       # the last fitted poses (for the velocity prior)
        if getattr(self, "initial_pose7", None) is not None:
            self._history = [pose_to_matrix(self.initial_pose7)]
        self._opening = 0.06
        self._last_score = None      # the last followed frame's fit score (fitness x depth agreement)
        self._cooldown = 0
        self._background = None      # depth of the scene behind the gripper, from its first sighting
        self._last_index = None      # the last frame's index: frames apart break the motion prior

    def track(self, frames) -> list[HandEstimate | None]:
        self.reset()
        return [self.step(frame) for frame in frames]

    def track_back(self, frames, start: HandEstimate, start_index: int | None = None) -> list[HandEstimate]:
        """Follow the gripper back in time from a pose found later (in frame ``start_index``):
        ``frames`` newest first, up to the first frame it is lost in (not searched for). The global
        search can miss the gripper for a while (seen from above over a grey pan, no start orientation
        is near enough), while following from a pose a frame away does not; the forward state is left
        as it was. Frames that are not consecutive end it: there is no motion to follow across them."""
        saved = self._history, self._last_score, self._last_index, self._opening, self._cooldown
        self._history, self._last_score, self._last_index = [pose_to_matrix(start.pose7)], None, None
        self._opening = start.aperture_m
        found, later = [], start_index
        try:
            for frame in frames:
                index = getattr(frame, "index", None)
                if later is not None and index is not None and later - index != 1:
                    break
                later = index
                estimate = self.step(frame, search=False)
                if estimate is None:
                    break
                found.append(estimate)
        finally:
            self._history, self._last_score, self._last_index, self._opening, self._cooldown = saved
        return found

    # -- one frame
    def step(self, frame, search: bool = True) -> HandEstimate | None:
        depth = frame.depth_m
        if self._plane is None:
            self._plane = fit_support_plane(backproject(depth, frame.K, stride=2))
        points = camera_points(depth, frame.K)
        neutral = is_neutral(colour_classes(frame.color))
        standing = foreground_mask(depth, points, self._plane) & neutral
        moving = standing
        if self._background is not None:
            # what is where it was when the gripper was first seen is the static scene (a plate's grey
            # centre, a pan's body), never the gripper: near contact it would pull the fit onto itself
            moving = standing & ~(depth >= self._background - BACKGROUND_MARGIN_M)
        candidates = moving & ~depth_edges(depth)      # the pose fit skips the mixed pixels at depth steps
        T_world_camera = frame.T_world_camera if frame.T_world_camera is not None else np.eye(4)
        world = transform_points(T_world_camera, points.reshape(-1, 3)).reshape(points.shape)
        # ... but the opening needs them: the fingers are a few pixels wide, nearly all at a depth step
        self._opening_points = world[moving]
        index = getattr(frame, "index", None)
        gap = self._last_index is not None and index is not None and index - self._last_index > 1
        self._last_index = index
        if gap:
            self._history = self._history[-1:]     # no velocity over skipped frames
        fit = None
        if self._history:
            fit = self._follow(world, candidates, frame)
            if fit is not None and gap and self._last_score < GAP_MIN_SCORE:
                # the last orientation on each cluster first (it changes less than the position between
                # keyframes, and costs one fit per cluster), then all the search's
                searched = (self._search(world, candidates, frame, rotations=[fit.T_world_tcp[:3, :3]])
                            or self._search(world, candidates, frame))
                if searched is not None:
                    fit, self._history, self._last_score = searched, [], None
        if fit is None and not search:
            return None
        if fit is None:
            self._history, self._last_score = [], None
            # searching is costly: after a failed search, wait a few frames before the next
            if self._cooldown > 0:
                self._cooldown -= 1
                return None
            fit = self._search(world, candidates, frame)
        if fit is None:
            self._cooldown = self.search_every
            return None
        self._history = (self._history + [fit.T_world_tcp])[-2:]
        self._opening = fit.opening_m
        mask = self._mask(world, standing, fit)
        if self._background is None:
            self._background = np.where(depth > 0, depth, np.inf)
            self._background[cv2.dilate(mask.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)] = np.inf
        return HandEstimate(matrix_to_pose(fit.T_world_tcp), fit.opening_m, mask,
                            {"fitness": fit.fitness, "rmse_m": fit.rmse, "tracker": "gripper_icp",
                             "opening_observed": fit.opening_observed})

    def _predict(self) -> np.ndarray:
        if len(self._history) < 2:
            return self._history[-1]
        previous, last = self._history
        return last @ (invert(previous) @ last)       # constant velocity, in the body frame

    def _near(self, points: np.ndarray, T_world_tcp: np.ndarray) -> np.ndarray:
        """The points within ``crop_radius_m`` of the palm's centre at a pose."""
        palm_centre = transform_points(T_world_tcp, np.array([[0.0, 0.0, -0.07]]))[0]
        return points[np.linalg.norm(points - palm_centre, axis=1) < self.crop_radius_m]

    def _follow(self, world: np.ndarray, candidates: np.ndarray, frame) -> _Fit | None:
        predicted = self._predict()
        near = self._near(world[candidates], predicted)
        # Seen from one side the gripper slides along its own faces with every point still an inlier,
        # so ICP from one start stalls where the motion changes (a lift after the grasp, a pull):
        # start from the last pose, the constant-velocity prediction and shifts of it along the
        # approach axis and the vertical, and keep the fit whose model the depth image does not see
        # through. The last pose comes first: on four of the suite's demos it won 84 % of frames (the
        # prediction 10 %), and a first fit that scores as well as the last frame's is kept as it is,
        # which there left another start better by FOLLOW_MARGIN in 1.4 % of such frames.
        starts = [self._history[-1]] + ([predicted] if len(self._history) > 1 else [])
        for axis in (predicted[:3, 2], np.array([0.0, 0.0, 1.0])):
            for sign in (1.0, -1.0):
                shifted = predicted.copy()
                shifted[:3, 3] += sign * FOLLOW_SHIFT_M * axis
                starts.append(shifted)
        good_enough = FOLLOW_GOOD if self._last_score is None else min(FOLLOW_GOOD, self._last_score - FOLLOW_KEEP)
        # starts are compared at the last opening (it changes little between frames); only the
        # winner's opening is refined, which is most of a fit's cost
        best, best_score = None, -1.0
        for start in starts:
            fit = self._fit(near, start, refine_opening=False, distances=(0.01, 0.005))
            if fit is None:
                continue
            score = fit.fitness * self._depth_agreement(frame, fit)
            # another start must win clearly: near ties are the same fit
            if score > best_score + (FOLLOW_MARGIN if best is not None else 0.0):
                best, best_score = fit, score
            if best_score >= good_enough:      # the other starts would cost without helping
                break
        if best is None:
            return None
        self._last_score = best_score
        return self._fit(near, best.T_world_tcp, distances=(0.005,),
                         opening_points=self._near(self._opening_points, best.T_world_tcp))

    def _depth_agreement(self, frame, fit: _Fit, margin_m: float = 0.01) -> float:
        """Share of the fitted model's camera-facing points the depth image does not see through
        (something nearer, such as a held object, is fine; the table behind is not)."""
        model = transform_points(fit.T_world_tcp, self.model.tree(fit.opening_m).data)
        seen = visible_points(model, frame.T_world_camera, frame.K, frame.depth_m.shape)
        T = np.eye(4) if frame.T_world_camera is None else frame.T_world_camera
        camera = transform_points(invert(T), model[seen])
        z = camera[:, 2]
        u, v = np.round(project(camera, frame.K)).astype(int).T
        inside = (u >= 0) & (u < frame.depth_m.shape[1]) & (v >= 0) & (v < frame.depth_m.shape[0])
        if not inside.any():
            return 0.0
        observed = frame.depth_m[v[inside], u[inside]]
        through = (observed <= 0) | (observed > z[inside] + margin_m)
        return float(1.0 - np.mean(through)) * float(np.mean(inside))

    def _search(self, world: np.ndarray, candidates: np.ndarray, frame, rotations=None) -> _Fit | None:
        count, labels = cv2.connectedComponents(candidates.astype(np.uint8), connectivity=8)
        best, best_score, clusters = None, -np.inf, []
        for k in range(1, count):
            mask = labels == k
            if np.count_nonzero(mask) < self.min_cluster_pixels:
                continue
            observed = world[mask]
            extent = np.linalg.norm(np.percentile(observed, 98, axis=0) - np.percentile(observed, 2, axis=0))
            if not 0.06 < extent < 0.35:        # the gripper's visible size, whatever its pose
                continue
            clusters.append(mask)
        for mask in sorted(clusters, key=lambda m: -np.count_nonzero(m))[: self.max_clusters]:
            observed = world[mask]
            sample = observed[:: max(len(observed) // 120, 1)]
            centre = sample.mean(axis=0)
            model = self.model.points(self._opening)
            for R in _search_rotations(sample) if rotations is None else rotations:
                guess = make_matrix(R, centre - R @ model.mean(axis=0))
                # the camera sees one side of the gripper: put that side, not the model's centre, on
                # the observed points, else ICP starts centimetres deep and slides off
                seen = visible_points(transform_points(guess, model), frame.T_world_camera, frame.K,
                                      frame.depth_m.shape)
                guess[:3, 3] += centre - transform_points(guess, model[seen]).mean(axis=0)
                fit = self._fit(sample, guess, refine_opening=False, distances=(0.03, 0.01, 0.005))
                # the most points explained wins: a dark handle fits one finger well, but is small
                score = None if fit is None else fit.fitness * len(observed) * (1 - 100 * fit.rmse)
                if score is not None and score > best_score:
                    best, best_sample, best_score = fit, sample, score
        if best is None:
            return None
        best = self._fit(best_sample, best.T_world_tcp, refine_opening=False, distances=(0.01, 0.005))
        # a fresh start must be convincing: a flat white object can pass for one face of the palm
        if best is None or best.fitness < self.min_search_fitness:
            return None
        # refine on all the points near the winner, with the opening
        return self._fit(self._near(world[candidates], best.T_world_tcp), best.T_world_tcp,
                         opening_points=self._near(self._opening_points, best.T_world_tcp))

    def _fit(self, observed: np.ndarray, T_world_tcp: np.ndarray, refine_opening: bool = True,
             distances=(0.02, 0.01, 0.005), opening_points: np.ndarray | None = None) -> _Fit | None:
        """ICP from a pose; with ``refine_opening``, then the opening that best explains
        ``opening_points`` (default: ``observed``) and ICP again at it."""
        if len(observed) < 30:
            return None
        if len(observed) > self.max_points:
            observed = observed[:: len(observed) // self.max_points + 1]
        opening, opening_observed = self._opening, False
        T = invert(T_world_tcp)
        T, fitness, rmse = icp(observed, self.model.tree(opening), T, distances)
        if refine_opening:
            opening, opening_observed = self._best_opening(
                transform_points(T, observed if opening_points is None else opening_points))
            T, fitness, rmse = icp(observed, self.model.tree(opening), T, distances=(0.005,))
        # clutter near the gripper (what it holds, what it stands over) lowers the fitness without
        # spoiling the fit, so a fit also passes on a small residual over a fair share of inliers
        if fitness < self.min_fitness and not (fitness >= 0.4 and rmse <= self.max_rmse_m):
            return None
        return _Fit(invert(T), opening, fitness, rmse, opening_observed)

    def _best_opening(self, local: np.ndarray) -> tuple[float, bool]:
        """(opening, observed): the opening whose fingers lie closest to the observed points around the
        fingers (TCP frame), observed when at least `OPENING_MIN_POINTS` of them are in view; with
        (almost) none, the last one: seen from behind, the palm hides the fingers at any opening (the
        depth image then cannot tell one from another)."""
        region = local[(local[:, 2] > -0.044) & (local[:, 2] < 0.012) & (np.abs(local[:, 0]) < 0.02)]
        observed = len(region) >= OPENING_MIN_POINTS
        if len(region) < 4:         # seen from above, a closed hand shows only a few finger pixels
            return self._opening, False
        region = region[:: len(region) // 200 + 1]

        def score(opening: float) -> float:
            d, _ = self.model.tree(opening).query(region, k=1, distance_upper_bound=0.006)
            return float(np.minimum(d, 0.006).mean())

        coarse = np.arange(0.0, MAX_OPENING_M + 1e-9, 2 * OPENING_STEP_M)
        best = float(coarse[int(np.argmin([score(o) for o in coarse]))])
        fine = [o for o in (best - OPENING_STEP_M, best, best + OPENING_STEP_M) if 0 <= o <= MAX_OPENING_M]
        return float(fine[int(np.argmin([score(o) for o in fine]))]), observed

    def _mask(self, world: np.ndarray, candidates: np.ndarray, fit: _Fit) -> np.ndarray:
        rows, cols = np.nonzero(candidates)
        local = transform_points(invert(fit.T_world_tcp), world[rows, cols])
        d, _ = self.model.tree(fit.opening_m).query(local, k=1, distance_upper_bound=self.mask_distance_m)
        mask = np.zeros(candidates.shape, bool)
        hit = np.isfinite(d)
        mask[rows[hit], cols[hit]] = True
        return mask


