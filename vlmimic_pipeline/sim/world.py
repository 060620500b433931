"""One PyBullet world: a table plane, objects with instance labels, an RGB-D camera renderer."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pybullet as p

from vlmimic_pipeline.sim.camera import Camera
from vlmimic_pipeline.sim.objects import pybullet_data_path

TIME_STEP_S = 1.0 / 240.0
TABLE_RGBA = (0.72, 0.58, 0.42, 1.0)
_BODY_MASK = (1 << 24) - 1


class World:
    """Owns one DIRECT PyBullet client. Evaluation and sim code may read simulator state through it."""

    def __init__(self, gui: bool = False):
        if gui:
            raise ValueError("World is headless: the GUI is not supported on this machine")
        self.client = p.connect(p.DIRECT)
        p.setGravity(0.0, 0.0, -9.81, physicsClientId=self.client)
        p.setTimeStep(TIME_STEP_S, physicsClientId=self.client)
        self.table = p.loadURDF(str(pybullet_data_path("plane.urdf")), [0, 0, 0],
                                useFixedBase=True, physicsClientId=self.client)
        # Plain table colour: drop the checker texture so only our objects carry visual structure.
        p.changeVisualShape(self.table, -1, rgbaColor=TABLE_RGBA, textureUniqueId=-1,
                            physicsClientId=self.client)
        p.changeDynamics(self.table, -1, lateralFriction=0.8, physicsClientId=self.client)
        self._labels: dict[int, str] = {}
        self._link_instances: dict[tuple[int, int], int] = {}
        self._body_instances: dict[int, int] = {}
        self._names: dict[int, tuple[dict[str, int], dict[str, int]]] = {}
        # Every call that shaped the scene, in order: replaying it rebuilds the scene exactly.
        self.build_log: list[dict] = []

    # -- lifecycle ---------------------------------------------------------------------------
    def close(self) -> None:
        if self.client is not None and p.isConnected(self.client):
            p.disconnect(self.client)
        self.client = None

    def __enter__(self) -> "World":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- objects -----------------------------------------------------------------------------
    def load_object(self, label: str, urdf_path, pose7, *, fixed: bool = False, scale: float = 1.0,
                    rgba=None) -> int:
        """Load a URDF at ``pose7``; ``label`` names it in error messages (register it with set_instance)."""
        path = Path(urdf_path)
        if not path.exists():
            raise FileNotFoundError(f"{label}: URDF {path} does not exist")
        pose7 = np.asarray(pose7, dtype=float)
        body = p.loadURDF(str(path), pose7[:3].tolist(), pose7[3:7].tolist(), useFixedBase=fixed,
                          globalScaling=scale, flags=p.URDF_USE_INERTIA_FROM_FILE,
                          physicsClientId=self.client)
        self.build_log.append({"op": "load", "body": int(body), "label": label, "urdf": str(path),
                               "pose": pose7.tolist(), "fixed": bool(fixed), "scale": float(scale),
                               "rgba": None if rgba is None else [float(v) for v in rgba]})
        if rgba is not None:
            for link in range(-1, p.getNumJoints(body, physicsClientId=self.client)):
                p.changeVisualShape(body, link, rgbaColor=list(rgba), physicsClientId=self.client)
        # PyBullet motorises every joint by default; replace that with the URDF's joint friction.
        for joint in range(p.getNumJoints(body, physicsClientId=self.client)):
            info = p.getJointInfo(body, joint, physicsClientId=self.client)
            if info[2] in (p.JOINT_PRISMATIC, p.JOINT_REVOLUTE):
                p.setJointMotorControl2(body, joint, p.VELOCITY_CONTROL, targetVelocity=0.0,
                                        force=float(info[7]), physicsClientId=self.client)
        return body

    def replay(self, build_log: list[dict]) -> dict[int, int]:
        """Rebuild a scene from another world's ``build_log``; returns old body id -> new body id."""
        bodies: dict[int, int] = {}
        for op in build_log:
            if op["op"] == "load":
                bodies[op["body"]] = self.load_object(op["label"], op["urdf"], op["pose"], fixed=op["fixed"],
                                                      scale=op["scale"], rgba=op["rgba"])
            elif op["op"] == "instance":
                self.set_instance(bodies[op["body"]], op["label"], op["links"])
            elif op["op"] == "joint":
                self.set_joint_position(bodies[op["body"]], op["joint"], op["position"], initial=True)
            else:
                raise ValueError(f"unknown scene operation {op['op']!r}")
        return bodies

    def remove_object(self, body: int) -> None:
        p.removeBody(body, physicsClientId=self.client)
        self._body_instances.pop(body, None)
        for key in [k for k in self._link_instances if k[0] == body]:
            del self._link_instances[key]
        self._names.pop(body, None)

    # -- instance segmentation -----------------------------------------------------------------
    def set_instance(self, body: int, label: str, links=None) -> int:
        """Register a new instance (id 1, 2, ... in registration order) covering ``links`` of ``body``.

        ``links=None`` covers every link not registered separately; links may be indices or names.
        """
        self.build_log.append({"op": "instance", "body": int(body), "label": label,
                               "links": None if links is None else [l if isinstance(l, str) else int(l) for l in links]})
        instance = len(self._labels) + 1
        if instance > np.iinfo(np.uint16).max:
            raise ValueError("too many instances for a uint16 mask")
        self._labels[instance] = label
        if links is None:
            self._body_instances[body] = instance
        else:
            for link in links:
                self._link_instances[(body, self.link_index(body, link))] = instance
        return instance

    def instance_labels(self) -> dict[int, str]:
        return dict(self._labels)

    def instance_of(self, body: int, link: int = -1) -> int:
        return self._link_instances.get((body, link), self._body_instances.get(body, 0))

    # -- rendering -----------------------------------------------------------------------------
    def render(self, camera: Camera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """RGB uint8 HxWx3, depth float32 HxW in metres (0 = beyond the far plane), instances uint16 HxW."""
        _, _, rgba, zbuffer, seg = p.getCameraImage(
            camera.width, camera.height, camera.view_matrix, camera.projection_matrix,
            renderer=p.ER_TINY_RENDERER, flags=p.ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX,
            physicsClientId=self.client)
        shape = (camera.height, camera.width)
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(*shape, 4)[..., :3].copy()
        zbuffer = np.asarray(zbuffer, dtype=np.float32).reshape(shape)
        depth = camera.depth_to_metres(zbuffer)
        depth[zbuffer >= 1.0 - 1e-6] = 0.0
        seg = np.asarray(seg, dtype=np.int64).reshape(shape)
        return rgb, depth, self._instances_from_segmentation(seg)

    def _instances_from_segmentation(self, seg: np.ndarray) -> np.ndarray:
        values, inverse = np.unique(seg, return_inverse=True)
        mapped = np.zeros(len(values), dtype=np.uint16)
        for i, value in enumerate(values):
            if value < 0:
                continue
            body, link = int(value) & _BODY_MASK, (int(value) >> 24) - 1
            mapped[i] = self.instance_of(body, link)
        return mapped[inverse].reshape(seg.shape)

    # -- state ---------------------------------------------------------------------------------
    def _name_maps(self, body: int) -> tuple[dict[str, int], dict[str, int]]:
        if body not in self._names:
            links, joints = {}, {}
            links[p.getBodyInfo(body, physicsClientId=self.client)[0].decode()] = -1
            for joint in range(p.getNumJoints(body, physicsClientId=self.client)):
                info = p.getJointInfo(body, joint, physicsClientId=self.client)
                joints[info[1].decode()] = joint
                links[info[12].decode()] = joint
            self._names[body] = (links, joints)
        return self._names[body]

    def link_index(self, body: int, link) -> int:
        if isinstance(link, (int, np.integer)):
            return int(link)
        links = self._name_maps(body)[0]
        if link not in links:
            raise KeyError(f"body {body} has no link {link!r}; links: {', '.join(links)}")
        return links[link]

    def joint_index(self, body: int, joint) -> int:
        if isinstance(joint, (int, np.integer)):
            return int(joint)
        joints = self._name_maps(body)[1]
        if joint not in joints:
            raise KeyError(f"body {body} has no joint {joint!r}; joints: {', '.join(joints)}")
        return joints[joint]

    def body_pose(self, body: int) -> np.ndarray:
        position, orientation = p.getBasePositionAndOrientation(body, physicsClientId=self.client)
        return np.array([*position, *orientation])

    def set_body_pose(self, body: int, pose7) -> None:
        pose7 = np.asarray(pose7, dtype=float)
        p.resetBasePositionAndOrientation(body, pose7[:3].tolist(), pose7[3:7].tolist(),
                                          physicsClientId=self.client)

    def body_velocity(self, body: int) -> tuple[np.ndarray, np.ndarray]:
        linear, angular = p.getBaseVelocity(body, physicsClientId=self.client)
        return np.array(linear), np.array(angular)

    def set_body_velocity(self, body: int, linear=(0, 0, 0), angular=(0, 0, 0)) -> None:
        p.resetBaseVelocity(body, list(linear), list(angular), physicsClientId=self.client)

    def aabb(self, body: int) -> tuple[np.ndarray, np.ndarray]:
        """World axis-aligned bounds over all links of a body (PyBullet's collision AABB, with margin)."""
        lo, hi = (np.array(v) for v in p.getAABB(body, -1, physicsClientId=self.client))
        for link in range(p.getNumJoints(body, physicsClientId=self.client)):
            link_lo, link_hi = p.getAABB(body, link, physicsClientId=self.client)
            lo, hi = np.minimum(lo, link_lo), np.maximum(hi, link_hi)
        return lo, hi

    def link_pose(self, body: int, link) -> np.ndarray:
        """World pose of a link's URDF frame (not its centre of mass); link -1 is the base."""
        index = self.link_index(body, link)
        if index == -1:
            return self.body_pose(body)
        state = p.getLinkState(body, index, computeForwardKinematics=True, physicsClientId=self.client)
        return np.array([*state[4], *state[5]])

    def joint_position(self, body: int, joint) -> float:
        return float(p.getJointState(body, self.joint_index(body, joint), physicsClientId=self.client)[0])

    def set_joint_position(self, body: int, joint, position: float, velocity: float = 0.0, *,
                           initial: bool = False) -> None:
        """Reset a joint; ``initial=True`` marks it part of the scene's set-up (kept in ``build_log``)."""
        if initial:
            self.build_log.append({"op": "joint", "body": int(body), "joint": joint if isinstance(joint, str) else int(joint),
                                   "position": float(position)})
        p.resetJointState(body, self.joint_index(body, joint), position, velocity,
                          physicsClientId=self.client)

    def joint_limits(self, body: int, joint) -> tuple[float, float]:
        info = p.getJointInfo(body, self.joint_index(body, joint), physicsClientId=self.client)
        return float(info[8]), float(info[9])

    def joint_fraction(self, body: int, joint) -> float:
        """0 at the lower joint limit (closed) .. 1 at the upper limit (fully open)."""
        lower, upper = self.joint_limits(body, joint)
        return (self.joint_position(body, joint) - lower) / (upper - lower)

    def step(self, n: int = 1) -> None:
        for _ in range(n):
            p.stepSimulation(physicsClientId=self.client)
