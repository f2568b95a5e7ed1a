"""The Menagerie arms (Panda, UR5e, iiwa 14): MJCF figures, dynamics against pinocchio, tasks."""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
import pytest

import tasks
from linn_bench.core.assets import mjcf_path

ARMS = ("panda", "ur5e", "iiwa14")

#: Figures of MuJoCo Menagerie's MJCF (link masses, kg, base first; joint ranges, rad; armature,
#: kg m²) and of the manufacturers' data sheets (torque limits, N m) -- written out here, not read
#: from our MJCF.
PUBLISHED = {
    "panda": {
        "masses": [0.629769, 4.970684, 0.646926, 3.228604, 3.587895, 1.225946, 1.666555, 0.735522],
        "torque": [87, 87, 87, 87, 12, 12, 12],
        "range": [(-2.8973, 2.8973), (-1.7628, 1.7628), (-2.8973, 2.8973), (-3.0718, -0.0698),
                  (-2.8973, 2.8973), (-0.0175, 3.7525), (-2.8973, 2.8973)],
        "armature": 0.1,
    },
    "ur5e": {
        "masses": [4.0, 3.7, 8.393, 2.275, 1.219, 1.219, 0.1889],
        "torque": [150, 150, 150, 28, 28, 28],
        "range": [(-6.28319, 6.28319)] * 2 + [(-3.1415, 3.1415)] + [(-6.28319, 6.28319)] * 3,
        "armature": 0.1,
    },
    "iiwa14": {
        "masses": [5.0, 5.76, 6.35, 3.5, 3.5, 3.5, 1.8, 1.2],
        "torque": [320, 320, 176, 176, 110, 40, 40],
        "range": [(-2.96706, 2.96706), (-2.0944, 2.0944)] * 3 + [(-3.05433, 3.05433)],
        "armature": 0.1,  # not published: this project's choice (assets/mjcf/iiwa14/README.md)
    },
}


def _model(arm: str) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(mjcf_path(arm)))


@pytest.mark.parametrize("arm", ARMS)
def test_mjcf_holds_the_published_figures(arm):
    model, pub = _model(arm), PUBLISHED[arm]
    assert model.nv == model.nu == len(pub["torque"]) == tasks.ALL_DOMAINS[arm].N_JOINTS
    np.testing.assert_allclose(model.body_mass[1:], pub["masses"], rtol=1e-12)
    assert np.all(model.actuator_ctrllimited)
    np.testing.assert_allclose(model.actuator_ctrlrange, [(-t, t) for t in pub["torque"]])
    np.testing.assert_allclose(model.actuator_gear[:, 0], 1.0)  # ctrl is joint torque
    assert np.all(model.actuator_trntype == mujoco.mjtTrn.mjTRN_JOINT)
    assert np.all(model.actuator_biastype == mujoco.mjtBias.mjBIAS_NONE)  # motors, not servos
    assert np.all(model.jnt_limited)
    np.testing.assert_allclose(model.jnt_range, pub["range"])
    np.testing.assert_allclose(model.dof_armature, pub["armature"])
    np.testing.assert_allclose(model.dof_damping, 0.0)
    np.testing.assert_allclose(model.dof_frictionloss, 0.02)
    assert model.opt.timestep == pytest.approx(0.001)


@pytest.mark.parametrize("arm", ARMS)
def test_every_element_is_named_and_geoms_are_primitives_in_their_classes(arm):
    model = _model(arm)
    for kind, count in ((mujoco.mjtObj.mjOBJ_BODY, model.nbody), (mujoco.mjtObj.mjOBJ_JOINT, model.njnt),
                        (mujoco.mjtObj.mjOBJ_GEOM, model.ngeom), (mujoco.mjtObj.mjOBJ_SITE, model.nsite),
                        (mujoco.mjtObj.mjOBJ_ACTUATOR, model.nu), (mujoco.mjtObj.mjOBJ_MATERIAL, model.nmat),
                        (mujoco.mjtObj.mjOBJ_LIGHT, model.nlight)):
        names = [mujoco.mj_id2name(model, kind, i) for i in range(count)]
        start = 1 if kind == mujoco.mjtObj.mjOBJ_BODY else 0  # the world body is unnamed
        assert all(names[start:]), f"unnamed {kind} in {arm}"
    assert model.nmesh == 0
    assert set(model.geom_type.tolist()) <= {mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_CYLINDER}
    visual = model.geom_group == 2
    collision = model.geom_group == 3
    assert np.all(visual | collision) and visual.any() and collision.any()
    assert np.all(model.geom_contype[visual] == 0) and np.all(model.geom_conaffinity[visual] == 0)
    assert np.all(model.geom_contype[collision] == 1)
    assert model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT  # no contact in the dynamics
    assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "home") == 0
    assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "tip") >= 0


@pytest.mark.parametrize("arm", ARMS)
def test_mass_matrix_and_bias_match_pinocchio(arm):
    """MuJoCo on our MJCF against pinocchio's own MJCF parser and its CRBA / RNEA."""
    model = _model(arm)
    data = mujoco.MjData(model)
    pm = pin.buildModelFromMJCF(str(mjcf_path(arm)))
    pm.gravity.linear[:] = [0.0, 0.0, -9.81]
    pd = pm.createData()
    rng = np.random.default_rng(7)
    M = np.zeros((model.nv, model.nv))
    for _ in range(30):
        q = rng.uniform(model.jnt_range[:, 0], model.jnt_range[:, 1])
        qd = rng.uniform(-2.0, 2.0, model.nv)
        data.qpos[:], data.qvel[:] = q, qd
        mujoco.mj_forward(model, data)
        mujoco.mj_fullM(model, data, M)
        Mp = pin.crba(pm, pd, q)
        Mp = np.triu(Mp) + np.triu(Mp, 1).T
        np.testing.assert_allclose(M, Mp, atol=1e-9, rtol=0)  # armature included on both sides
        np.testing.assert_allclose(data.qfrc_bias, pin.rnea(pm, pd, q, qd, np.zeros(model.nv)), atol=1e-9, rtol=0)


@pytest.mark.parametrize("arm", ARMS)
def test_track_reference_and_initial_state_stay_inside_the_joint_limits(arm):
    module = tasks.ALL_DOMAINS[arm]
    env = tasks.load(arm, "track", seed=0)
    ts = env.reset()
    lo, hi = env.physics.joint_limits()
    np.testing.assert_allclose(ts.observation["q"], module.HOME)
    np.testing.assert_allclose(env.physics.model.key_qpos[0], module.HOME)
    ref = tasks.SinusoidReference.build(module.N_JOINTS, **module.DEFAULT_REFERENCE)
    q_ref, _, _ = ref.sample(np.arange(0.0, 40.0, 0.01))
    assert np.all(q_ref.min(axis=0) >= lo + 0.2) and np.all(q_ref.max(axis=0) <= hi - 0.2)
    np.testing.assert_allclose(ts.observation["q_ref"], module.HOME)  # phase 0: starts on the reference


def _rollout(env, actions) -> list[dict]:
    out = [env.reset().observation]
    for a in actions:
        out.append(env.step(a).observation)
    return out


@pytest.mark.parametrize("arm,task", tasks.ALL_TASKS)  # the whole registry
def test_same_seed_same_episode(arm, task):
    """dm_control's domains_test style: two environments from one seed step identically."""
    kwargs = {"qd_bound": 2.0} if task == "excite" else {}
    env1, env2 = (tasks.load(arm, task, seed=5, **kwargs) for _ in range(2))
    lo, hi = env1.physics.torque_limits()
    actions = np.random.default_rng(0).uniform(lo, hi, (60, len(lo)))
    run1, run2 = _rollout(env1, actions), _rollout(env2, actions)
    for o1, o2 in zip(run1, run2, strict=True):
        assert o1.keys() == o2.keys()
        for key in o1:
            np.testing.assert_array_equal(o1[key], o2[key])
    if task == "excite":
        assert env1.task.restarts == env2.task.restarts > 0
        env3 = tasks.load(arm, task, seed=6, **kwargs)
        run3 = _rollout(env3, actions)
        assert any(not np.array_equal(a["q"], b["q"]) for a, b in zip(run1, run3))


@pytest.mark.parametrize("arm", ARMS)
def test_excite_restarts_inside_the_joint_limits(arm):
    env = tasks.load(arm, "excite", seed=1, qd_bound=1.0)
    env.reset()
    lo, hi = env.physics.torque_limits()
    jlo, jhi = env.physics.joint_limits()
    rng = np.random.default_rng(2)
    poses = []
    for _ in range(200):
        ts = env.step(rng.uniform(lo, hi))
        if ts.observation["restarted"][0]:
            poses.append(ts.observation["q"])
    assert len(poses) >= 5
    poses = np.array(poses)
    assert np.all(poses > jlo) and np.all(poses < jhi)
