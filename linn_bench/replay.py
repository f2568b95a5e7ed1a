"""Replay a recorded episode in Rerun: the arm in 3-D and the episode's time series.

The arm is the MJCF model named by the episode's ``task`` metadata (``assets/mjcf/<task>.xml``). Each
geom is one entity: its shape is logged once, statically, in the geom's own frame, and its pose at
every logged time comes from MuJoCo forward kinematics (``mj_kinematics``) of the logged ``q``, sent as
one ``Transform3D`` column. The tip's path (and the reference's, when ``/reference`` is there) is
drawn as a static line.

Every number field of every channel becomes scalar series under ``series/<channel>/<field>/<j>``
(``j`` = 1-based index, omitted for a number field), sent whole with ``send_columns`` on the
``time`` timeline (simulation time). A blueprint puts the 3-D view beside a grid of time-series
views pairing what should be compared: q with q_d per joint, e, s, tau, p_hat with p per joint and
the adaptation weights; a second tab holds every other series (qd, qdd, eps, /simulation, ...).
"""

from __future__ import annotations

import os
import shutil
import time
import uuid
import warnings
from collections.abc import Iterable
from pathlib import Path

import mujoco
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from linn_bench.assets import mjcf_path
from linn_bench.errors import UsageError
from linn_bench.fileio import temp_path
from linn_bench.recording import Episode, find_episode, read_episode

TIMELINE = "time"
ACTUAL = (31, 119, 180)
DESIRED = (214, 39, 40)

# (channel, field) pairs compared per joint in one view: (title, actual, desired)
_PAIRS = (
    ("q vs q_d", ("/joint_state", "q"), ("/reference", "q")),
    ("p̂ vs p", ("/model", "p"), ("/model", "p_hat")),
    ("q̇ plant vs simulated", ("/joint_state", "qd"), ("/simulation", "qd")),
)
# (channel, field or None for all fields) shown one view each, all joints together
_GROUPS = (
    ("e", "/sliding", "e"),
    ("s", "/sliding", "s"),
    ("τ", "/command", "tau"),
    ("adaptation", "/adaptation", None),
)


def _entity(topic: str, field: str, j: int | None = None) -> str:
    base = f"series/{topic.strip('/')}/{field}"
    return base if j is None else f"{base}/{j + 1}"


def _columns_of(values: np.ndarray) -> list[tuple[int | None, np.ndarray]]:
    """Split a (T,) or (T, *shape) field into its scalar series: [(index or None, (T,))]."""
    if values.ndim == 1:
        return [(None, values)]
    flat = values.reshape(values.shape[0], -1)
    return [(j, flat[:, j]) for j in range(flat.shape[1])]


def _log_series(rec: rr.RecordingStream, episode: Episode) -> dict[tuple[str, str], list[str]]:
    """Send every field of every channel as scalar columns; returns (topic, field) → entity paths."""
    entities: dict[tuple[str, str], list[str]] = {}
    paired = {p[1] for p in _PAIRS} | {p[2] for p in _PAIRS}
    desired = {p[2] for p in _PAIRS}
    for topic, arrays in episode.channels.items():
        times = rr.TimeColumn(TIMELINE, duration=arrays["t"])
        for field, values in arrays.items():
            if field == "t" or values.size == 0:
                continue
            paths = []
            for j, column in _columns_of(values):
                path = _entity(topic, field, j)
                label = f"{topic.strip('/')}.{field}" + ("" if j is None else f"[{j + 1}]")
                style = {}
                if (topic, field) in paired:
                    style["colors"] = [DESIRED if (topic, field) in desired else ACTUAL]
                rec.log(path, rr.SeriesLines(names=[label], **style), static=True)
                rec.send_columns(path, indexes=[times], columns=rr.Scalars.columns(scalars=column))
                paths.append(path)
            entities[(topic, field)] = paths
    return entities


def _views(entities: dict[tuple[str, str], list[str]], n_joints: int) -> tuple[list[rrb.View], list[rrb.View]]:
    """The main grid's views and the views of every series they leave out."""
    main: list[rrb.View] = []
    used: set[tuple[str, str]] = set()
    for title, actual, desired in _PAIRS[:2]:
        if actual not in entities and desired not in entities:
            continue
        for j in range(n_joints):
            contents = [_entity(*key, j) for key in (actual, desired) if key in entities]
            main.append(rrb.TimeSeriesView(name=f"{title}, joint {j + 1}", origin="/", contents=contents))
        used |= {actual, desired}
    for title, topic, field in _GROUPS:
        keys = [k for k in entities if k[0] == topic and (field is None or k[1] == field)]
        if keys:
            main.append(rrb.TimeSeriesView(name=title, origin="/", contents=[p for k in keys for p in entities[k]]))
            used |= set(keys)
    more: list[rrb.View] = []
    title, actual, desired = _PAIRS[2]
    if actual in entities and desired in entities:
        for j in range(n_joints):
            more.append(rrb.TimeSeriesView(name=f"{title}, joint {j + 1}", origin="/",
                                           contents=[_entity(*actual, j), _entity(*desired, j)]))
        used |= {actual, desired}
    for key, paths in entities.items():
        if key not in used:
            more.append(rrb.TimeSeriesView(name=f"{key[0]} {key[1]}", origin="/", contents=paths))
    return main, more


def _quat_xyzw(xmat: np.ndarray) -> np.ndarray:
    """Rotation matrices (N, 9) → quaternions (N, 4) in Rerun's xyzw order."""
    out = np.empty((xmat.shape[0], 4))
    wxyz = np.empty(4)
    for i, mat in enumerate(xmat):
        mujoco.mju_mat2Quat(wxyz, mat)
        out[i] = wxyz[[1, 2, 3, 0]]
    return out


def _geom_shape(model: mujoco.MjModel, g: int) -> rr.AsComponents | None:
    """The static shape of geom ``g`` in its own frame (MuJoCo's local z is the long axis)."""
    size = model.geom_size[g]
    mat = model.geom_matid[g]
    rgba = model.mat_rgba[mat] if mat >= 0 else model.geom_rgba[g]
    color = [tuple(int(round(255 * c)) for c in rgba)]
    kind = model.geom_type[g]
    if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
        # Rerun's capsule starts at its local origin and runs along +z
        return rr.Capsules3D(lengths=[2 * size[1]], radii=[size[0]], translations=[[0, 0, -size[1]]], colors=color)
    if kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
        return rr.Cylinders3D(lengths=[2 * size[1]], radii=[size[0]], colors=color)
    if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        return rr.Ellipsoids3D(half_sizes=[[size[0]] * 3], colors=color, fill_mode="solid")
    if kind == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
        return rr.Ellipsoids3D(half_sizes=[size], colors=color, fill_mode="solid")
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        return rr.Boxes3D(half_sizes=[size], colors=color, fill_mode="solid")
    return None  # planes, meshes, height fields: not part of these arms


def _log_arm(rec: rr.RecordingStream, episode: Episode) -> rrb.EyeControls3D | None:
    """Log the arm's geoms posed from the logged q and return a camera that frames it.

    None (with a warning) when the arm cannot be shown.
    """
    task = episode.metadata.get("task")
    try:
        model = mujoco.MjModel.from_xml_path(str(mjcf_path(str(task))))
    except (FileNotFoundError, ValueError) as err:
        warnings.warn(f"{episode.path}: no 3-D arm ({err})", stacklevel=3)
        return None
    js = episode.channel("/joint_state")
    q = js["q"]
    if q.ndim != 2 or q.shape[1] != model.nq:
        raise UsageError(f"{episode.path}: /joint_state q has shape {q.shape}, but the {task} model has {model.nq} joints")
    data = mujoco.MjData(model)
    steps = q.shape[0]
    pos = np.empty((steps, model.ngeom, 3))
    mat = np.empty((steps, model.ngeom, 9))
    tip_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "tip")
    tip = np.empty((steps, 3))
    for k in range(steps):
        data.qpos[:] = q[k]
        mujoco.mj_kinematics(model, data)
        pos[k] = data.geom_xpos
        mat[k] = data.geom_xmat
        if tip_id >= 0:
            tip[k] = data.site_xpos[tip_id]

    rec.log("arm", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    times = rr.TimeColumn(TIMELINE, duration=js["t"])
    for g in range(model.ngeom):
        shape = _geom_shape(model, g)
        if shape is None:
            continue
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom{g}"
        path = f"arm/{name}"
        rec.log(path, shape, static=True)
        if model.body_weldid[model.geom_bodyid[g]] == 0:  # welded to the world: it never moves
            rec.log(path, rr.Transform3D(translation=pos[0, g], quaternion=_quat_xyzw(mat[:1, g])[0]), static=True)
        else:
            rec.send_columns(path, indexes=[times], columns=rr.Transform3D.columns(
                translation=pos[:, g], quaternion=_quat_xyzw(mat[:, g])))
    if tip_id >= 0:
        rec.log("arm/tip_path", rr.LineStrips3D([tip], colors=[ACTUAL], radii=[0.004]), static=True)
        ref = episode.channels.get("/reference")
        if ref is not None and "q" in ref and ref["q"].shape[1:] == (model.nq,):
            path = np.empty((ref["q"].shape[0], 3))
            for k, qk in enumerate(ref["q"]):
                data.qpos[:] = qk
                mujoco.mj_kinematics(model, data)
                path[k] = data.site_xpos[tip_id]
            rec.log("arm/reference_tip_path", rr.LineStrips3D([path], colors=[DESIRED], radii=[0.004]), static=True)
    return _camera(model)


def _camera(model: mujoco.MjModel) -> rrb.EyeControls3D:
    """An orbital camera in front of the arm (−y side), framing its extent at the home pose, z up."""
    target = np.asarray(model.stat.center, dtype=float)
    position = target + np.array([0.5, -1.7, 0.5]) * float(model.stat.extent)
    return rrb.EyeControls3D(kind=rrb.Eye3DKind.Orbital, position=position, look_target=target,
                             eye_up=[0.0, 0.0, 1.0])


def build_blueprint(main: Iterable[rrb.View], more: Iterable[rrb.View],
                    camera: rrb.EyeControls3D | None) -> rrb.Blueprint:
    """A 3-D view of the arm (when ``camera`` is given) beside tabs of time-series grids."""
    tabs = [rrb.Grid(*main, name="control", grid_columns=2)]
    more = list(more)
    if more:
        tabs.append(rrb.Grid(*more, name="more series", grid_columns=2))
    right = rrb.Tabs(*tabs)
    if camera is None:
        return rrb.Blueprint(right, collapse_panels=False)
    arm = rrb.Spatial3DView(name="arm", origin="arm", eye_controls=camera)
    return rrb.Blueprint(rrb.Horizontal(arm, right, column_shares=[2, 3]))


def _log_episode(rec: rr.RecordingStream, episode: Episode) -> rrb.Blueprint:
    camera = _log_arm(rec, episode)
    entities = _log_series(rec, episode)
    n_joints = episode.channel("/joint_state")["q"].shape[1]
    main, more = _views(entities, n_joints)
    return build_blueprint(main, more, camera)


def _viewer_available() -> bool:
    if shutil.which("rerun") is None:
        return False
    return os.name != "posix" or bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")) or (
        os.uname().sysname == "Darwin"
    )


def replay(path: Path, save: Path | None = None, web: bool = False) -> Path | None:
    """Build a Rerun recording of one episode and show it, serve it, or save it.

    Args:
        path: an ``episode.mcap`` or a run directory holding one.
        save: write the recording to this ``.rrd`` file (atomically) instead of showing it.
        web: serve the web viewer (gRPC + HTTP) and block until Ctrl-C.

    Returns:
        The ``.rrd`` path with ``save``, otherwise None.

    Raises:
        UsageError: when ``path`` is not an episode, ``save`` does not end in ``.rrd``, both ``save``
            and ``web`` are given, or no viewer can be spawned.
    """
    if save is not None and web:
        raise UsageError("replay: choose one of --save FILE.rrd and --web")
    if save is not None and Path(save).suffix != ".rrd":
        raise UsageError(f"replay --save: {save} must end in .rrd")
    episode_path = find_episode(path)
    if save is None and not web and not _viewer_available():
        raise UsageError("replay: no display or rerun viewer here to spawn; use --save FILE.rrd or --web")
    episode = read_episode(episode_path)
    episode.channel("/joint_state")
    meta = episode.metadata
    rec = rr.RecordingStream("linn_bench", recording_id=str(uuid.uuid4()))
    name = " / ".join(str(meta[k]) for k in ("task", "method", "seed") if k in meta) or episode.path.name
    if save is not None:
        save = Path(save)
        save.parent.mkdir(parents=True, exist_ok=True)
        tmp = temp_path(save)
        try:
            rec.save(tmp)
            rec.send_recording_name(name)
            rec.send_blueprint(_log_episode(rec, episode))
            rec.flush()
            rec.disconnect()
            os.replace(tmp, save)
        finally:
            if tmp.exists():
                tmp.unlink()
        return save
    if web:
        uri = rec.serve_grpc()
        rr.serve_web_viewer(connect_to=uri, open_browser=False)
        rec.send_recording_name(name)
        rec.send_blueprint(_log_episode(rec, episode))
        rec.flush()
        print(f"serving {episode.path} at http://localhost:9090/?url={uri} — Ctrl-C to stop", flush=True)
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass
        return None
    try:
        rec.spawn()
    except Exception as err:  # the viewer binary failed to start
        raise UsageError(f"replay: could not spawn the rerun viewer ({err}); use --save FILE.rrd or --web") from err
    rec.send_recording_name(name)
    rec.send_blueprint(_log_episode(rec, episode))
    rec.flush()
    return None
