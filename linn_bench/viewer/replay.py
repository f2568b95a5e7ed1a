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
import signal
import time
import uuid
import warnings
from collections.abc import Iterable
from pathlib import Path

import mujoco
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from linn_bench.core.assets import mjcf_path
from linn_bench.core.errors import UsageError
from linn_bench.core.fileio import temp_path
from linn_bench.core.overwrite import refuse_existing
from linn_bench.sim.recording import Episode, find_episode, read_episode
from linn_bench.viewer.webviewer import DEFAULT_BIND, DEFAULT_GRPC_PORT, DEFAULT_WEB_PORT, WebViewer, is_loopback

TIMELINE = "time"
# one colour per joint, the same in every view: the measured (plant) series in the joint's colour,
# its counterpart (reference, model estimate, simulation) in a light tint of it, thinner
JOINT_COLORS = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (148, 103, 189), (140, 86, 75),
                (227, 119, 194), (23, 190, 207))
OTHER_COLORS = ((90, 90, 90), (188, 189, 34), (214, 39, 40), (127, 127, 127), (23, 190, 207))
ACTUAL = (60, 60, 60)  # the tip's path in 3-D
DESIRED = (214, 39, 40)  # the reference tip path in 3-D
LINE_WIDTH = 2.0
COUNTERPART_WIDTH = 1.5
# (channel, field) → (symbol, unit) of the series names; a field not listed is named topic.field
SERIES = {
    ("/joint_state", "q"): ("q", "rad"),
    ("/joint_state", "qd"): ("q̇", "rad/s"),
    ("/reference", "q"): ("q_d", "rad"),
    ("/reference", "qd"): ("q̇_d", "rad/s"),
    ("/reference", "qdd"): ("q̈_d", "rad/s²"),
    ("/command", "tau"): ("τ", "N m"),  # the command; the applied torque is tau_applied
    ("/command", "tau_applied"): ("τ applied", "N m"),
    ("/command", "saturated"): ("saturated", ""),
    ("/sliding", "e"): ("e", "rad"),
    ("/sliding", "s"): ("s", "rad/s"),
    ("/model", "p"): ("p", "N m"),
    ("/model", "p_hat"): ("p̂", "N m"),
    ("/model", "eps"): ("ε = p − p̂", "N m"),
    ("/simulation", "q"): ("q (simulated)", "rad"),
    ("/simulation", "qd"): ("q̇ (simulated)", "rad/s"),
    ("/measured", "q"): ("q (measured)", "rad"),
    ("/measured", "qd"): ("q̇ (measured)", "rad/s"),
    ("/measured", "e"): ("e (measured)", "rad"),
    ("/measured", "s"): ("s (measured)", "rad/s"),
    ("/disturbance", "tau"): ("τ disturbance", "N m"),
    ("/disturbance", "payload_kg"): ("payload", "kg"),
}
# the counterpart series (drawn in the light tint of the joint's colour)
COUNTERPARTS = {("/reference", "q"), ("/reference", "qd"), ("/reference", "qdd"), ("/model", "p_hat"),
                ("/simulation", "q"), ("/simulation", "qd"), ("/measured", "q"), ("/measured", "qd")}
_SUBSCRIPTS = str.maketrans("0123456789", "₀₁₂₃₄₅₆₇₈₉")

# (channel, field) pairs compared per joint in one view: (title, actual, desired)
_PAIRS = (
    ("q vs q_d (rad)", ("/joint_state", "q"), ("/reference", "q")),
    ("p̂ vs p (N m)", ("/model", "p"), ("/model", "p_hat")),
    ("q̇ plant vs simulated (rad/s)", ("/joint_state", "qd"), ("/simulation", "qd")),
)
# (channel, field or None for all fields) shown one view each, all joints together
_GROUPS = (
    ("e = q_d − q (rad)", "/sliding", "e"),
    ("s (rad/s)", "/sliding", "s"),
    ("τ commanded (N m)", "/command", "tau"),
    ("τ applied, after the actuator limits (N m)", "/command", "tau_applied"),
    ("adaptation: weight norms", "/adaptation", None),
)


def _entity(topic: str, field: str, j: int | None = None) -> str:
    base = f"series/{topic.strip('/')}/{field}"
    return base if j is None else f"{base}/{j + 1}"


def tint(color: tuple[int, int, int], amount: float = 0.55) -> tuple[int, int, int]:
    """``color`` mixed with white (``amount`` of white)."""
    return tuple(int(round(c + (255 - c) * amount)) for c in color)


def series_style(topic: str, field: str, j: int | None, other: int = 0) -> tuple[str, tuple[int, int, int], float]:
    """The name (with its unit), colour and width of one scalar series.

    Args:
        topic, field: the channel and field.
        j: 0-based joint index, or None for a number field.
        other: index of a number field among the others of its channel (for its colour).
    """
    if topic == "/adaptation" and field.startswith("norm_"):
        symbol, unit = f"‖{field[len('norm_'):]}‖ (adapted weights)", ""
    else:
        symbol, unit = SERIES.get((topic, field), (f"{topic.strip('/')}.{field}", ""))
    index = "" if j is None else str(j + 1).translate(_SUBSCRIPTS)
    if " " in symbol and index:  # "q (simulated)" → "q₁ (simulated)"
        head, tail = symbol.split(" ", 1)
        name = f"{head}{index} {tail}"
    else:
        name = f"{symbol}{index}"
    if unit:
        name += f" ({unit})"
    if j is None:
        return name, OTHER_COLORS[other % len(OTHER_COLORS)], LINE_WIDTH
    color = JOINT_COLORS[j % len(JOINT_COLORS)]
    if (topic, field) in COUNTERPARTS:
        return name, tint(color), COUNTERPART_WIDTH
    return name, color, LINE_WIDTH


def _columns_of(values: np.ndarray) -> list[tuple[int | None, np.ndarray]]:
    """Split a (T,) or (T, *shape) field into its scalar series: [(index or None, (T,))]."""
    if values.ndim == 1:
        return [(None, values)]
    flat = values.reshape(values.shape[0], -1)
    return [(j, flat[:, j]) for j in range(flat.shape[1])]


def _log_series(rec: rr.RecordingStream, episode: Episode) -> dict[tuple[str, str], list[str]]:
    """Send every field of every channel as scalar columns; returns (topic, field) → entity paths."""
    entities: dict[tuple[str, str], list[str]] = {}
    for topic, arrays in episode.channels.items():
        times = rr.TimeColumn(TIMELINE, duration=arrays["t"])
        other = 0
        for field, values in arrays.items():
            if field == "t" or values.size == 0:
                continue
            paths = []
            for j, column in _columns_of(values):
                path = _entity(topic, field, j)
                name, color, width = series_style(topic, field, j, other)
                rec.log(path, rr.SeriesLines(names=[name], colors=[color], widths=[width]), static=True)
                rec.send_columns(path, indexes=[times], columns=rr.Scalars.columns(scalars=column))
                paths.append(path)
            other += values.ndim == 1
            entities[(topic, field)] = paths
    return entities


LEGEND = rrb.PlotLegend(corner="RightTop", visible=True)


def _views(entities: dict[tuple[str, str], list[str]], n_joints: int) -> tuple[list[rrb.View], list[rrb.View]]:
    """The main grid's views and the views of every series they leave out."""
    main: list[rrb.View] = []
    used: set[tuple[str, str]] = set()
    for title, actual, desired in _PAIRS[:2]:
        if actual not in entities and desired not in entities:
            continue
        for j in range(n_joints):
            contents = [_entity(*key, j) for key in (actual, desired) if key in entities]
            main.append(rrb.TimeSeriesView(plot_legend=LEGEND, name=f"{title}, joint {j + 1}", origin="/",
                                           contents=contents))
        used |= {actual, desired}
    for title, topic, field in _GROUPS:
        keys = [k for k in entities if k[0] == topic and (field is None or k[1] == field)]
        if keys:
            main.append(rrb.TimeSeriesView(plot_legend=LEGEND, name=title, origin="/",
                                           contents=[p for k in keys for p in entities[k]]))
            used |= set(keys)
    more: list[rrb.View] = []
    title, actual, desired = _PAIRS[2]
    if actual in entities and desired in entities:
        for j in range(n_joints):
            more.append(rrb.TimeSeriesView(plot_legend=LEGEND, name=f"{title}, joint {j + 1}", origin="/",
                                           contents=[_entity(*actual, j), _entity(*desired, j)]))
        used |= {actual, desired}
    for key, paths in entities.items():
        if key not in used:
            more.append(rrb.TimeSeriesView(plot_legend=LEGEND, name=f"{key[0]} {key[1]}", origin="/", contents=paths))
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
    # the space the arm sweeps in this episode: every geom's bounding sphere at every logged pose
    radius = model.geom_rbound[None, :, None]
    points = [(pos - radius).reshape(-1, 3), (pos + radius).reshape(-1, 3)]
    if tip_id >= 0:
        rec.log("arm/tip_path", rr.LineStrips3D([tip], colors=[ACTUAL], radii=[0.004]), static=True)
        points.append(tip)
        ref = episode.channels.get("/reference")
        if ref is not None and "q" in ref and ref["q"].shape[1:] == (model.nq,):
            path = np.empty((ref["q"].shape[0], 3))
            for k, qk in enumerate(ref["q"]):
                data.qpos[:] = qk
                mujoco.mj_kinematics(model, data)
                path[k] = data.site_xpos[tip_id]
            rec.log("arm/reference_tip_path", rr.LineStrips3D([path], colors=[DESIRED], radii=[0.004]), static=True)
            points.append(path)
    return camera_for(np.concatenate(points))


CAMERA_ELEVATION_DEG = 30.0  # above the horizontal
CAMERA_AZIMUTH_DEG = 35.0  # from the −y axis (the side the planar arms face) towards +x
CAMERA_DISTANCE = 3.2  # in radii of the swept space's bounding sphere: all of it in the (narrow) 3-D view


def camera_for(points: np.ndarray) -> rrb.EyeControls3D:
    """An orbital camera, z up, looking at the centre of ``points`` from an elevated angle.

    Args:
        points: (N, 3) points the view must hold (the arm's swept space).
    """
    finite = points[np.all(np.isfinite(points), axis=1)]
    if finite.size == 0:
        finite = np.zeros((1, 3))
    lo, hi = finite.min(axis=0), finite.max(axis=0)
    target = (lo + hi) / 2
    radius = max(float(np.linalg.norm(hi - lo)) / 2, 0.1)
    el, az = np.radians(CAMERA_ELEVATION_DEG), np.radians(CAMERA_AZIMUTH_DEG)
    direction = np.array([np.sin(az) * np.cos(el), -np.cos(az) * np.cos(el), np.sin(el)])
    return rrb.EyeControls3D(kind=rrb.Eye3DKind.Orbital, position=target + CAMERA_DISTANCE * radius * direction,
                             look_target=target, eye_up=[0.0, 0.0, 1.0])


def build_blueprint(main: Iterable[rrb.View], more: Iterable[rrb.View],
                    camera: rrb.EyeControls3D | None) -> rrb.Blueprint:
    """A 3-D view of the arm (when ``camera`` is given) beside tabs of time-series grids."""
    tabs = [rrb.Grid(*main, name="control", grid_columns=2)]
    more = list(more)
    if more:
        tabs.append(rrb.Grid(*more, name="more series", grid_columns=2))
    right = rrb.Tabs(*tabs)
    # paused, so the time cursor stays where the viewer puts it first, at the episode's start
    panels = (rrb.TimePanel(timeline=TIMELINE, play_state="paused"), rrb.BlueprintPanel(state="collapsed"),
              rrb.SelectionPanel(state="collapsed"))
    if camera is None:
        return rrb.Blueprint(right, *panels)
    arm = rrb.Spatial3DView(name="arm", origin="arm", eye_controls=camera)
    return rrb.Blueprint(rrb.Horizontal(arm, right, column_shares=[2, 3]), *panels)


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


def _raise_interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def serve_web(rec: rr.RecordingStream, name: str, episode: Episode, viewer: WebViewer) -> None:
    """Start ``viewer``, send it the episode, print the URL and wait for Ctrl-C; then stop it."""
    # Ctrl-C (even where the shell made the process ignore SIGINT) and SIGTERM both stop the viewer
    previous = {sig: signal.signal(sig, _raise_interrupt) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        with viewer:
            rec.connect_grpc(viewer.grpc_url)
            rec.send_recording_name(name)
            rec.send_blueprint(_log_episode(rec, episode))
            rec.flush()
            where = ("this machine only" if is_loopback(viewer.bind) else
                     f"the network (listening on {viewer.bind}: whoever reaches this machine can open it)")
            print(f"serving {episode.path} to {where}\nopen {viewer.url}\nCtrl-C to stop", flush=True)
            while viewer.alive():
                time.sleep(0.5)
            raise UsageError(f"replay --web: the rerun web viewer stopped: {viewer.output()}")
    except KeyboardInterrupt:
        pass
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        rec.disconnect()


def replay(path: Path, save: Path | None = None, web: bool = False, bind: str = DEFAULT_BIND,
           port: int = DEFAULT_WEB_PORT, grpc_port: int = DEFAULT_GRPC_PORT, force: bool = False) -> Path | None:
    """Build a Rerun recording of one episode and show it, serve it, or save it.

    Args:
        path: an ``episode.mcap`` or a run directory holding one.
        save: write the recording to this ``.rrd`` file (atomically) instead of showing it.
        web: serve the web viewer (HTTP on ``port``, gRPC on ``grpc_port``, both on ``bind``), print
            the URL to open and block until Ctrl-C (or SIGTERM).
        bind: the address the web viewer listens on; loopback by default, so that only this
            machine can open the recording. ``0.0.0.0`` shares it with the network.
        port, grpc_port: the web viewer's ports (0 = any free port).
        force: with ``save``, replace a file that is there already (by default that is refused).

    Returns:
        The ``.rrd`` path with ``save``, otherwise None.

    Raises:
        UsageError: when ``path`` is not an episode, ``save`` does not end in ``.rrd``, both ``save``
            and ``web`` are given, ``save`` exists and ``force`` is False, or no viewer can be spawned.
    """
    if save is not None and web:
        raise UsageError("replay: choose one of --save FILE.rrd and --web")
    if save is not None and Path(save).suffix != ".rrd":
        raise UsageError(f"replay --save: {save} must end in .rrd")
    if save is not None:
        if Path(save).is_dir():
            raise UsageError(f"replay --save: {save} is a directory; name a FILE.rrd")
        refuse_existing([Path(save)], force)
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
        serve_web(rec, name, episode, WebViewer(bind, port, grpc_port))
        return None
    try:
        rec.spawn()
    except Exception as err:  # the viewer binary failed to start
        raise UsageError(f"replay: could not spawn the rerun viewer ({err}); use --save FILE.rrd or --web") from err
    rec.send_recording_name(name)
    rec.send_blueprint(_log_episode(rec, episode))
    rec.flush()
    return None
