"""``replay --save`` writes an .rrd that holds the logged series and the arm posed by kinematics."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest
import rerun.chunk as rc

from linn_bench.core.assets import mjcf_path
from linn_bench.core.errors import UsageError
from linn_bench.sim.recording import EpisodeRecorder
from linn_bench.viewer.replay import JOINT_COLORS, build_blueprint, camera_for, replay, tint

STEPS = 150
DT = 0.01


def _episode(run_dir: Path, task: str = "two_joint", n: int = 2) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(STEPS) * DT
    q = np.stack([0.3 * np.sin(t + j) for j in range(n)], axis=1)
    with EpisodeRecorder(run_dir / "episode.mcap", {"task": task, "method": "linn", "seed": 1}) as rec:
        for k in range(STEPS):
            rec.record("/joint_state", t[k], {"q": q[k], "qd": np.cos(t[k]) * np.ones(n)})
            rec.record("/reference", t[k], {"q": 0.9 * q[k], "qd": np.zeros(n), "qdd": np.zeros(n)})
            rec.record("/command", t[k], {"tau": 10 * q[k]})
            rec.record("/sliding", t[k], {"e": -0.1 * q[k], "s": 0.2 * q[k]})
            rec.record("/model", t[k], {"p_hat": q[k], "p": 1.1 * q[k], "eps": 0.1 * q[k]})
            rec.record("/adaptation", t[k], {"norm_H": 1.0 + k, "norm_C": 2.0, "norm_G": 3.0, "norm_F": 4.0})
    return t, q


def _table(rrd: Path):
    return rc.RrdReader(rrd).stream().collect().reader(index="time").to_arrow_table()


def _scalars(table, entity: str) -> np.ndarray:
    rows = table.column(f"{entity}:Scalars:scalars").to_pylist()
    return np.array([np.nan if r is None else r[0] for r in rows])


def test_save_holds_logged_q(tmp_path: Path) -> None:
    t, q = _episode(tmp_path)
    out = replay(tmp_path, save=tmp_path / "replay.rrd")
    assert out == tmp_path / "replay.rrd" and out.is_file()
    assert not list(tmp_path.glob(".*.tmp"))
    table = _table(out)
    times = np.array(table.column("time").cast("int64").to_pylist()) / 1e9
    order = np.argsort(times)
    np.testing.assert_allclose(times[order], t, atol=1e-9)
    for j in range(2):
        np.testing.assert_allclose(_scalars(table, f"/series/joint_state/q/{j + 1}")[order], q[:, j], rtol=0, atol=1e-12)
        np.testing.assert_allclose(_scalars(table, f"/series/reference/q/{j + 1}")[order], 0.9 * q[:, j], atol=1e-12)
    np.testing.assert_allclose(_scalars(table, "/series/adaptation/norm_H")[order], 1.0 + np.arange(STEPS))
    reader = rc.RrdReader(out)
    assert reader.blueprints(), "the blueprint is saved beside the recording"


def test_arm_is_posed_by_kinematics(tmp_path: Path) -> None:
    t, q = _episode(tmp_path)
    table = _table(replay(tmp_path / "episode.mcap", save=tmp_path / "r.rrd"))
    times = np.array(table.column("time").cast("int64").to_pylist())
    model = mujoco.MjModel.from_xml_path(str(mjcf_path("two_joint")))
    data = mujoco.MjData(model)
    g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "link2_geom")
    translations = table.column("/arm/link2_geom:Transform3D:translation").to_pylist()
    quats = table.column("/arm/link2_geom:Transform3D:quaternion").to_pylist()
    for k in (0, STEPS // 2, STEPS - 1):
        row = int(np.flatnonzero(times == int(round(t[k] * 1e9)))[0])
        data.qpos[:] = q[k]
        mujoco.mj_kinematics(model, data)
        np.testing.assert_allclose(translations[row][0], data.geom_xpos[g], atol=1e-6)  # stored as float32
        wxyz = np.empty(4)
        mujoco.mju_mat2Quat(wxyz, data.geom_xmat[g])
        xyzw = np.array(quats[row][0])
        assert min(np.abs(xyzw - wxyz[[1, 2, 3, 0]]).max(), np.abs(xyzw + wxyz[[1, 2, 3, 0]]).max()) < 1e-6
    assert "/arm/link1_geom:Capsules3D:radii" in table.column_names
    assert "/arm/base_geom:Cylinders3D:radii" in table.column_names


def test_three_joint_arm(tmp_path: Path) -> None:
    _episode(tmp_path, task="three_joint", n=3)
    table = _table(replay(tmp_path, save=tmp_path / "r.rrd"))
    assert "/arm/forearm_geom:Transform3D:translation" in table.column_names
    assert "/series/joint_state/q/3:Scalars:scalars" in table.column_names


def test_bad_input(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(UsageError, match="episode.mcap"):
        replay(tmp_path, save=tmp_path / "r.rrd")
    _episode(tmp_path)
    with pytest.raises(UsageError, match=r"\.rrd"):
        replay(tmp_path, save=tmp_path / "r.txt")
    with pytest.raises(UsageError, match="one of"):
        replay(tmp_path, save=tmp_path / "r.rrd", web=True)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(UsageError, match="--save"):
        replay(tmp_path)


def _series_lines(table, entity: str) -> tuple[str, int]:
    """(name, colour as 0xRRGGBBAA) of an entity's static SeriesLines."""
    names = [r for r in table.column(f"{entity}:SeriesLines:names").to_pylist() if r]
    colors = [r for r in table.column(f"{entity}:SeriesLines:colors").to_pylist() if r]
    return names[0][0], colors[0][0]


def test_one_colour_per_joint_and_units(tmp_path: Path) -> None:
    _episode(tmp_path)
    table = _table(replay(tmp_path, save=tmp_path / "r.rrd"))
    measured = ("joint_state/q", "sliding/e", "sliding/s", "command/tau", "model/p")
    counterpart = ("reference/q", "model/p_hat")
    for j in (1, 2):
        colours = {_series_lines(table, f"/series/{k}/{j}")[1] for k in measured}
        assert colours == {int.from_bytes(bytes([*JOINT_COLORS[j - 1], 255]), "big")}, colours
        light = {_series_lines(table, f"/series/{k}/{j}")[1] for k in counterpart}
        assert light == {int.from_bytes(bytes([*tint(JOINT_COLORS[j - 1]), 255]), "big")}
    assert JOINT_COLORS[0] != JOINT_COLORS[1]
    expected = {"joint_state/q/1": "q₁ (rad)", "reference/q/2": "q_d₂ (rad)", "command/tau/1": "τ₁ (N m)",
                "sliding/s/2": "s₂ (rad/s)", "model/p_hat/1": "p̂₁ (N m)", "joint_state/qd/1": "q̇₁ (rad/s)"}
    for entity, name in expected.items():
        assert _series_lines(table, f"/series/{entity}")[0] == name


def test_camera_is_elevated_and_frames_the_swept_space() -> None:
    rng = np.random.default_rng(0)
    points = rng.uniform([-1.0, -0.1, -2.0], [2.0, 0.1, 0.5], size=(500, 3))
    eye = camera_for(points).as_component_batches()
    values = {b.component_descriptor().component.split(":")[-1]: b.as_arrow_array().to_pylist()[0] for b in eye}
    position, target = np.array(values["position"]), np.array(values["look_target"])
    lo, hi = points.min(axis=0), points.max(axis=0)
    np.testing.assert_allclose(target, (lo + hi) / 2, atol=1e-5)
    view = position - target
    elevation = np.degrees(np.arcsin(view[2] / np.linalg.norm(view)))
    assert 20 <= elevation <= 60
    radius = np.linalg.norm(hi - lo) / 2  # the bounding sphere is seen within 20° of the view axis,
    assert np.degrees(np.arcsin(radius / np.linalg.norm(view))) <= 20.0  # so a narrow 3-D view holds all of it


def test_time_panel_starts_paused_at_zero() -> None:
    blueprint = build_blueprint([], [], None)
    panels = [p for p in blueprint.panels if p.blueprint_path() == "time_panel"] if hasattr(blueprint, "panels") else []
    time_panel = panels[0] if panels else blueprint.time_panel
    assert time_panel.timeline == "time" and str(time_panel.play_state).lower().endswith("paused")
