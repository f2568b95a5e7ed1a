"""The arm as a recording shows it: joint names, link poses (frame transforms) and its shape (a 3-D scene).

:class:`ArmFrames` holds one arm's MuJoCo model. Its link poses at the logged ``q`` come from MuJoCo
forward kinematics (``mj_kinematics``): every body's ``xpos`` and ``xquat``, as transforms from the
world frame ``world`` to a frame named after the body, so a reader needs no kinematic tree to place
a link. Its shape is one ``foxglove.SceneUpdate``: an entity per body, locked to the body's frame,
holding the body's geoms as Foxglove primitives (a capsule as a cylinder with a sphere at each end),
so that Foxglove's 3-D panel draws the arm moving with the transforms.
"""

from __future__ import annotations

import mujoco
import numpy as np

from linn_bench.core.assets import mjcf_path

WORLD = "world"
SCENE_SCHEMA = "foxglove.SceneUpdate"
_SPHERE, _ELLIPSOID, _BOX, _CYLINDER, _CAPSULE = (int(k) for k in (
    mujoco.mjtGeom.mjGEOM_SPHERE, mujoco.mjtGeom.mjGEOM_ELLIPSOID, mujoco.mjtGeom.mjGEOM_BOX,
    mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_CAPSULE))


class ArmFrames:
    """Kinematics and shape of one arm.

    Args:
        model: the arm's ``mujoco.MjModel`` (the simulated plant's, or one read from its MJCF).
    """

    def __init__(self, model: mujoco.MjModel) -> None:
        self.model = model
        self.data = mujoco.MjData(model)
        self.nq = int(model.nq)
        self.joint_names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) or f"joint{j + 1}"
                            for j in range(model.njnt)]
        self.body_names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or f"body{b}"
                           for b in range(1, model.nbody)]

    @classmethod
    def for_task(cls, task: object) -> ArmFrames | None:
        """The arm of the MJCF named ``task`` (``assets/mjcf/<task>.xml``), or None when there is none."""
        if not isinstance(task, str) or not task:
            return None
        try:
            return cls(mujoco.MjModel.from_xml_path(str(mjcf_path(task))))
        except (FileNotFoundError, ValueError):
            return None

    def poses(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Every body's pose in the world frame at each row of ``q``.

        Args:
            q: (T, nq) joint positions.

        Returns:
            (T, bodies, 3) positions (``xpos``) and (T, bodies, 4) orientations as quaternions in
            x, y, z, w order (MuJoCo's ``xquat`` is w, x, y, z).
        """
        q = np.asarray(q, dtype=float).reshape(-1, self.nq)
        model, data = self.model, self.data
        rows = q.shape[0]
        pos = np.empty((rows, model.nbody, 3))
        wxyz = np.empty((rows, model.nbody, 4))
        qpos, xpos, xquat, kinematics = data.qpos, data.xpos, data.xquat, mujoco.mj_kinematics
        for k in range(rows):
            qpos[:] = q[k]
            kinematics(model, data)
            pos[k] = xpos
            wxyz[k] = xquat
        return pos[:, 1:], wxyz[:, 1:, [1, 2, 3, 0]]

    def scene(self) -> dict:
        """A ``foxglove.SceneUpdate`` (as JSON-ready data) that draws every geom in its body's frame."""
        model = self.model
        entities = []
        for b in range(model.nbody):
            geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] == b]
            primitives: dict[str, list] = {"cubes": [], "spheres": [], "cylinders": []}
            for g in geoms:
                for kind, primitive in _primitives(model, g):
                    primitives[kind].append(primitive)
            if not any(primitives.values()):
                continue
            frame = WORLD if b == 0 else self.body_names[b - 1]
            entities.append({
                "timestamp": {"sec": 0, "nsec": 0}, "frame_id": frame, "id": f"arm/{frame}",
                "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": True, "metadata": [],
                "arrows": [], "lines": [], "triangles": [], "texts": [], "models": [], **primitives,
            })
        return {"deletions": [], "entities": entities}


def _pose(position: np.ndarray, wxyz: np.ndarray) -> dict:
    return {"position": dict(zip("xyz", map(float, position))),
            "orientation": dict(zip("xyzw", map(float, (wxyz[1], wxyz[2], wxyz[3], wxyz[0]))))}


def _primitives(model: mujoco.MjModel, g: int) -> list[tuple[str, dict]]:
    """Geom ``g`` as Foxglove primitives in its body's frame (planes, meshes and others: none)."""
    size = model.geom_size[g]
    mat = model.geom_matid[g]
    r, gr, b, a = (float(c) for c in (model.mat_rgba[mat] if mat >= 0 else model.geom_rgba[g]))
    color = {"r": r, "g": gr, "b": b, "a": a}
    pos, quat = model.geom_pos[g], model.geom_quat[g]
    kind = int(model.geom_type[g])
    if kind == _SPHERE:
        return [("spheres", {"pose": _pose(pos, quat), "size": dict.fromkeys("xyz", 2 * float(size[0])),
                             "color": color})]
    if kind == _ELLIPSOID:
        return [("spheres", {"pose": _pose(pos, quat), "size": dict(zip("xyz", map(float, 2 * size))),
                             "color": color})]
    if kind == _BOX:
        return [("cubes", {"pose": _pose(pos, quat), "size": dict(zip("xyz", map(float, 2 * size))), "color": color})]
    if kind not in (_CYLINDER, _CAPSULE):
        return []
    radius, half = float(size[0]), float(size[1])
    out = [("cylinders", {"pose": _pose(pos, quat), "size": {"x": 2 * radius, "y": 2 * radius, "z": 2 * half},
                          "bottom_scale": 1.0, "top_scale": 1.0, "color": color})]
    if kind == _CAPSULE:
        axis = np.empty(9)
        mujoco.mju_quat2Mat(axis, quat)
        z = axis.reshape(3, 3)[:, 2]  # the geom's long axis in the body frame
        for end in (-1.0, 1.0):
            out.append(("spheres", {"pose": _pose(pos + end * half * z, quat),
                                    "size": dict.fromkeys("xyz", 2 * radius), "color": color}))
    return out


def scene_schema() -> dict:
    """A JSON Schema of the ``foxglove.SceneUpdate`` messages :meth:`ArmFrames.scene` writes.

    The properties and types are Foxglove's (``foxglove/schemas``, ``SceneUpdate.json``) for the
    parts used here.
    """
    number = {"type": "number"}
    vector = {"type": "object", "properties": dict.fromkeys("xyz", number), "required": list("xyz")}
    quaternion = {"type": "object", "properties": dict.fromkeys("xyzw", number), "required": list("xyzw")}
    pose = {"type": "object", "properties": {"position": vector, "orientation": quaternion},
            "required": ["position", "orientation"]}
    color = {"type": "object", "properties": dict.fromkeys("rgba", number), "required": list("rgba")}
    time = {"type": "object", "properties": {"sec": {"type": "integer", "minimum": 0},
                                             "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}},
            "required": ["sec", "nsec"]}
    shape = {"type": "object", "properties": {"pose": pose, "size": vector, "color": color},
             "required": ["pose", "size", "color"]}
    cylinder = {**shape, "properties": {**shape["properties"], "bottom_scale": number, "top_scale": number}}
    listed = {"type": "array"}
    entity = {"type": "object", "properties": {
        "timestamp": time, "frame_id": {"type": "string"}, "id": {"type": "string"}, "lifetime": time,
        "frame_locked": {"type": "boolean"}, "metadata": listed, "arrows": listed, "lines": listed,
        "triangles": listed, "texts": listed, "models": listed,
        "cubes": {"type": "array", "items": shape}, "spheres": {"type": "array", "items": shape},
        "cylinders": {"type": "array", "items": cylinder}},
        "required": ["timestamp", "frame_id", "id", "lifetime", "frame_locked", "cubes", "spheres", "cylinders"]}
    return {"title": SCENE_SCHEMA, "type": "object",
            "properties": {"deletions": listed, "entities": {"type": "array", "items": entity}},
            "required": ["deletions", "entities"]}
