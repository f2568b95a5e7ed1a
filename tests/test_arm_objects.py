"""The arm objects (issue 14): one module per arm owns what is specific to it; the pipeline asks it."""

from __future__ import annotations

import dataclasses
import json
import re
import types
from pathlib import Path

import mujoco
import numpy as np
import pytest

import tasks
from linn_bench.core.errors import UsageError
from linn_bench.data.collect import collect, resolve_data_config
from linn_bench.experiment import config
from linn_bench.experiment import run as experiment
from linn_bench.experiment.spec import RunSpec
from linn_bench.methods.registry import METHODS
from linn_bench.models import analytic, features
from tasks.arm import Arm, smc_gains

ARMS = tasks.domain_names()
SOURCE = Path(config.__file__).resolve().parent


@pytest.mark.parametrize("name", ARMS)
def test_every_arm_object_matches_its_mjcf_and_registry_entry(name):
    arm = tasks.get_arm(name)
    assert arm.name == name and tasks.DOMAINS[name].ARM is arm
    model = mujoco.MjModel.from_xml_path(str(arm.xml_path()))
    assert model.nv == model.nu == arm.n_joints == tasks.DOMAINS[name].N_JOINTS
    assert set(arm.feature_sets) <= set(features.FEATURE_SETS)
    for preset in arm.presets:
        cfg = resolve_data_config(name, {"preset": preset})
        assert cfg["preset"] == preset
    assert set(tasks.DOMAINS[name].SUITE) == {"track", "excite"}


@pytest.mark.parametrize("name", ARMS)
@pytest.mark.parametrize("method", list(METHODS))
def test_every_method_resolves_on_every_arm(name, method):
    cfg = config.resolve(name, method)
    n = tasks.get_arm(name).n_joints
    assert len(cfg["control"]["Kv"]) == len(cfg["control"]["Lambda"]) == len(cfg["initial"]["q"]) == n
    assert cfg["control"]["adapt"] == METHODS[method].adaptive


def test_no_arm_is_named_outside_the_arm_modules():
    """``if task == "two_joint"``-style branches and arm lists are gone from the pipeline.

    The paper reproduction (its experiments are the paper's two arms) and the external character
    dataset's fallback arm are the exceptions, named here.
    """
    allowed = {"reproduce.py", "reproduce_report.py", "identify.py", "recording.py", "sweep.py"}
    pattern = re.compile(r"""["'](two_joint|three_joint|panda|ur5e|iiwa14)["']""")
    offenders = []
    for path in SOURCE.rglob("*.py"):
        if path.name in allowed:
            continue
        for lineno, line in enumerate(path.read_text().splitlines(), 1):
            if pattern.search(line) and not line.lstrip().startswith("#"):
                offenders.append(f"{path.relative_to(SOURCE)}:{lineno}: {line.strip()}")
    assert offenders == [f"config.py:{_line('DATASET_BASE = ')}: DATASET_BASE = {{\"delan_character\": \"two_joint\"}}"]


def _line(prefix: str) -> int:
    return next(i for i, line in enumerate((SOURCE / "config.py").read_text().splitlines(), 1)
                if line.startswith(prefix))


@pytest.mark.parametrize("name", ("ur5e", "panda", "iiwa14"))
def test_mujoco_reference_dynamics_is_the_simulators_inverse_dynamics(name):
    """H qdd + C qd + G of the arm's reference dynamics (MuJoCo's H and G, pinocchio's C) equals
    MuJoCo's own inverse dynamics (``mj_inverse``, friction loss off: it is a constraint force
    there) at random states; the friction is ``frictionloss sgn(qd)``."""
    arm = tasks.get_arm(name)
    model = mujoco.MjModel.from_xml_path(str(arm.xml_path()))
    frictionloss = model.dof_frictionloss.copy()
    assert np.all(frictionloss > 0)
    model.dof_frictionloss[:] = 0.0
    data = mujoco.MjData(model)
    rng = np.random.default_rng(3)
    q = rng.uniform(model.jnt_range[:, 0], model.jnt_range[:, 1], (5, arm.n_joints))
    qd, qdd = rng.uniform(-2, 2, (2, 5, arm.n_joints))
    tau = (np.einsum("bij,bj->bi", analytic.H(name, q), qdd) + np.einsum("bij,bj->bi", analytic.C(name, q, qd), qd)
           + analytic.G(name, q))
    for i in range(5):
        data.qpos[:], data.qvel[:], data.qacc[:] = q[i], qd[i], qdd[i]
        mujoco.mj_inverse(model, data)
        np.testing.assert_allclose(tau[i], data.qfrc_inverse, atol=1e-9 * max(1.0, np.abs(tau[i]).max()))
    np.testing.assert_array_equal(analytic.friction(name, qd), frictionloss * np.sign(qd))


@pytest.mark.parametrize("name", ARMS)
def test_slotine_li_with_the_true_parameters_gives_the_oracles_torques(name, tmp_path):
    """Built by the pipeline (config + experiment.build_controller) with guess_mass_scale = 1."""
    cfg_sl = config.resolve(name, "slotine-li", {"control.guess_mass_scale": 1.0})
    sl, _, _ = experiment.build_controller(RunSpec.from_config(name, "slotine-li", 0, cfg_sl), cfg_sl, tmp_path, progress=False)
    cfg_or = config.resolve(name, "oracle", {"control.Lambda": cfg_sl["control"]["Lambda"],
                                               "control.Kv": cfg_sl["control"]["Kv"],
                                               "control.robust": cfg_sl["control"]["robust"]})
    oracle, _, _ = experiment.build_controller(RunSpec.from_config(name, "oracle", 0, cfg_or), cfg_or, tmp_path, progress=False)
    rng = np.random.default_rng(11)
    n = tasks.get_arm(name).n_joints
    for _ in range(8):
        q, qd, q_ref, qd_ref, qdd_ref = rng.uniform(-1, 1, (5, n))
        a = oracle.compute(q, qd, q_ref, qd_ref, qdd_ref)
        b = sl.compute(q, qd, q_ref, qd_ref, qdd_ref)
        np.testing.assert_allclose(b.p_hat, a.p_hat, atol=1e-9, rtol=0)
        np.testing.assert_allclose(b.tau, a.tau, atol=1e-9, rtol=0)
        assert np.abs(a.tau).max() > 1.0


def test_slotine_li_run_adapts_and_saves_its_final_parameters(tmp_path):
    result = experiment.run("two_joint", "slotine-li", 0, {"episode.duration": 2.0}, results_dir=tmp_path,
                            progress=False)
    assert result["status"] == "ok" and result["files"]["final_model"] == "final_model"
    saved = json.loads((tmp_path / result["run_dir"] / "final_model" / "parameters.json").read_text())
    theta0, theta = np.array(saved["theta0"]), np.array(saved["theta"])
    assert theta.shape == theta0.shape == (13 * 2,)
    # the guess is the true masses x 0.8; the estimate moved away from it
    assert np.abs(theta - theta0).max() > 1e-3
    frozen = experiment.run("two_joint", "slotine-li", 0, {"episode.duration": 2.0, "control.adapt": False},
                            results_dir=tmp_path, progress=False)
    assert frozen["files"]["final_model"] is None
    assert (np.linalg.norm(result["metrics"]["tracking_rmse_final"])
            < np.linalg.norm(frozen["metrics"]["tracking_rmse_final"]))


def test_an_arm_refuses_the_feature_sets_it_does_not_define():
    with pytest.raises(UsageError, match="not defined for panda"):
        config.resolve("panda", "linn", {"model.features": "dictionary"})
    with pytest.raises(UsageError, match="unknown task 'four_joint'"):
        tasks.get_arm("four_joint")


@pytest.mark.parametrize("name", ("ur5e", "panda", "iiwa14"))
def test_menagerie_data_preset_stays_inside_the_joint_and_torque_limits(name):
    data = collect(name, resolve_data_config(name, None), seed=0)
    physics = tasks.load(name, "track").physics
    lo, hi = physics.joint_limits()
    assert np.all(data.q >= lo + 0.1) and np.all(data.q <= hi - 0.1)
    _, tau_hi = physics.torque_limits()
    assert np.all(np.abs(data.tau).max(axis=0) * 1.5 <= tau_hi)
    assert data.split["test"][1] - data.split["test"][0] == 1200  # the T = 12 s trajectory


def test_adding_an_arm_is_one_arm_object(monkeypatch, tmp_path):
    """A new arm registered as one module (here: the two-joint MJCF under another name, with the
    Menagerie arms' generic gains) runs through config, collection and a tracking episode."""
    base = tasks.get_arm("two_joint")
    arm = dataclasses.replace(base, name="twin", closed_form=None, metric_truth="mujoco",
                              control=smc_gains([20.0, 20.0]), hyperparams_from="two_joint")
    module = types.SimpleNamespace(ARM=arm, SUITE=arm.suite(), N_JOINTS=2, xml_path=arm.xml_path)
    monkeypatch.setitem(tasks.DOMAINS, "twin", module)
    monkeypatch.setitem(tasks.ARMS, "twin", arm)
    cfg = config.resolve("twin", "linn", {"episode.duration": 0.5, "data.n_samples": 300, "data.n_train": 250})
    assert cfg["model"] == config.resolve("two_joint", "linn")["model"]
    result = experiment.run("twin", "linn", 0, {"episode.duration": 0.5, "data.n_samples": 300,
                                               "data.n_train": 250}, results_dir=tmp_path, progress=False)
    assert result["task"] == "twin" and result["status"] == "ok"
    assert isinstance(arm, Arm) and arm.reference_dynamics().H(np.zeros(2)).shape == (2, 2)
