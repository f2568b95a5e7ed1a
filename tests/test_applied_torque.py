"""Issue 21: the recorded torque is the torque the arm got.

The panda started at ``q = [0, 1.5, 0, -pi/2, 0, pi/2, -pi/4]`` commands about -244 N m on joint 2,
whose motor is limited to +-87 N m: MuJoCo applies -87. Every check here compares with the limits
read independently of the code under test (``mujoco.MjModel`` of the arm's MJCF) and with counts
made from the recorded command.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import mujoco
import numpy as np
import pytest

import tasks
from linn_bench.core.errors import UsageError
from linn_bench.experiment import run as experiment
from linn_bench.experiment.spec import RunSpec
from linn_bench.experiment.summary import format_summary
from linn_bench.metrics.episode import episode_metrics
from linn_bench.sim import actuation, runner
from linn_bench.sim.recording import EpisodeRecorder, read_episode
from linn_bench.training import refit

PANDA_Q0 = [0.0, 1.5, 0.0, -1.57079, 0.0, 1.57079, -0.7853]


def _ctrlrange(arm: str) -> tuple[np.ndarray, np.ndarray]:
    """The motors' limits straight from the MJCF, compiled by MuJoCo (not through linn_bench)."""
    model = mujoco.MjModel.from_xml_path(str(Path(tasks.__file__).parent.parent / "assets" / "mjcf" / f"{arm}.xml"))
    assert np.all(model.actuator_ctrllimited) and not np.any(model.actuator_forcelimited)
    assert np.all(model.actuator_gear[:, 0] == 1.0)
    return model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1]


@pytest.fixture(scope="module")
def panda_run(tmp_path_factory) -> tuple[dict, Path]:
    results = tmp_path_factory.mktemp("panda")
    result = experiment.run("panda", "pd", 0, {"initial.q": PANDA_Q0}, duration=2.0, results_dir=results,
                            progress=False)
    return result, results / result["run_dir"]


def _command(run_dir: Path) -> dict[str, np.ndarray]:
    return read_episode(run_dir / "episode.mcap").channel("/command")


def test_the_panda_case_records_the_applied_torque_within_the_limit(panda_run) -> None:
    _, run_dir = panda_run
    lo, hi = _ctrlrange("panda")
    cmd = _command(run_dir)
    commanded = cmd["tau"]
    assert commanded[:, 1].min() < -130.0  # the command on joint 2 is far outside its +-87 N m
    applied = cmd.get("tau_applied", commanded)
    assert np.all(applied >= lo) and np.all(applied <= hi)
    np.testing.assert_array_equal(applied, np.clip(commanded, lo, hi))
    saturated = cmd.get("saturated", np.zeros_like(commanded)) > 0.5
    np.testing.assert_array_equal(saturated, (commanded < lo) | (commanded > hi))


def test_saturated_fraction_equals_an_independent_count(panda_run) -> None:
    result, run_dir = panda_run
    lo, hi = _ctrlrange("panda")
    commanded = _command(run_dir)["tau"]
    count = ((commanded < lo) | (commanded > hi)).sum(axis=0)
    assert count[1] > 0
    fraction = result["metrics"].get("saturated_fraction")
    assert fraction == [c / len(commanded) for c in count.tolist()]
    on_disk = json.loads((run_dir / "result.json").read_text())["metrics"]["saturated_fraction"]
    assert on_disk == fraction
    # the summary says so; a run that never saturated does not
    assert "saturated steps (%, torque limit)" in format_summary(result)
    quiet = {**result, "metrics": {**result["metrics"], "saturated_fraction": [0.0] * 7}}
    assert "saturated" not in format_summary(quiet)


def test_tau_rms_and_chattering_are_of_the_applied_torque(panda_run) -> None:
    result, run_dir = panda_run
    lo, hi = _ctrlrange("panda")
    commanded = _command(run_dir)["tau"]
    applied = np.clip(commanded, lo, hi)
    m = result["metrics"]
    np.testing.assert_allclose(m["tau_rms"], np.sqrt(np.mean(applied ** 2, axis=0)), rtol=1e-12, atol=0)
    np.testing.assert_allclose(m["chattering"], np.mean(np.abs(np.diff(applied, axis=0)), axis=0), rtol=1e-12, atol=0)
    assert m["tau_rms"][1] < 0.99 * np.sqrt(np.mean(commanded[:, 1] ** 2))  # and not of the command


def test_the_vectorised_applied_torque_is_what_mujoco_applied(monkeypatch, tmp_path: Path) -> None:
    """The limits applied per simulated second give MuJoCo's qfrc_actuator after every step, bit for bit."""
    spec = RunSpec.build("panda", "pd", 0, {"initial.q": PANDA_Q0}, 2.0, None)
    cfg = spec.config_dict()

    def episode():
        controller, _, _ = experiment.build_controller(spec, cfg, tmp_path, progress=False)
        return runner.run_tracking("panda", cfg, controller, 0)

    vectorised = episode()
    monkeypatch.setattr(runner.ActuatorLimits, "of", classmethod(lambda cls, model: None))
    read = episode()  # the fallback: qfrc_actuator copied after every step
    np.testing.assert_array_equal(vectorised.tau, read.tau)
    np.testing.assert_array_equal(vectorised.tau_applied, read.tau_applied)
    np.testing.assert_array_equal(vectorised.saturated, read.saturated)
    assert vectorised.saturated[:, 1].any()


def test_a_refused_command_has_no_applied_torque(tmp_path: Path) -> None:
    """An episode that ends at a non-finite command: that step never ran, so it has no applied torque
    and the torque metrics are of the steps that ran."""
    spec = RunSpec.build("two_joint", "pd", 0, {}, 1.0, None)
    cfg = spec.config_dict()
    controller, _, _ = experiment.build_controller(spec, cfg, tmp_path, progress=False)
    compute, calls = controller.compute, []

    def failing(*args):
        info = compute(*args)
        calls.append(1)
        return dataclasses.replace(info, tau=np.full_like(info.tau, np.nan)) if len(calls) == 50 else info

    controller.compute = failing
    log = runner.run_tracking("two_joint", cfg, controller, 0)
    assert log.status == "diverged" and len(log.t) == 50
    assert np.isnan(log.tau_applied[-1]).all() and np.isfinite(log.tau_applied[:-1]).all()
    m = episode_metrics(log, None, None, 1.0)
    np.testing.assert_allclose(m["tau_rms"], np.sqrt(np.mean(log.tau[:-1] ** 2, axis=0)), rtol=1e-12)


def _write_episode(path: Path, task: str, t: np.ndarray, q: np.ndarray, tau: np.ndarray, status: str = "complete",
                   diverged_at: float | None = None, fields: dict | None = None) -> Path:
    """A tracking recording written row by row, old format (``/command`` holds ``tau`` only) unless
    ``fields`` adds to it."""
    with EpisodeRecorder(path, {"task": task, "method": "pd", "seed": 0}) as rec:
        for k, tk in enumerate(t):
            rec.record("/joint_state", tk, {"q": q[k], "qd": np.gradient(q, t, axis=0)[k]})
            rec.record("/command", tk, {"tau": tau[k], **{f: v[k] for f, v in (fields or {}).items()}})
        if diverged_at is not None:
            rec.note_end(diverged_at_s=diverged_at)
        return rec.close(status=status)


def _two_joint_rows(T: int = 200):
    t = np.arange(T) * 0.01
    q = np.stack([np.sin(t), 0.5 * np.cos(2 * t)], axis=1)
    tau = np.stack([600 * np.sin(3 * t), 100 * np.cos(t)], axis=1)  # joint 1 passes its +-510 N m
    return t, q, tau


def test_an_old_format_recording_still_reads(tmp_path: Path) -> None:
    t, q, tau = _two_joint_rows()
    path = _write_episode(tmp_path / "episode.mcap", "two_joint", t, q, tau)
    torque = actuation.command_torque(read_episode(path))
    np.testing.assert_array_equal(torque.commanded, tau)
    np.testing.assert_array_equal(torque.applied, tau)  # the fallback: the command
    assert torque.saturated is None and not torque.recorded_applied


def test_refit_drops_samples_after_a_divergence_and_with_saturated_torque(tmp_path: Path, capsys) -> None:
    t, q, tau = _two_joint_rows()
    lo, hi = _ctrlrange("two_joint")
    at = float(t[150])
    path = _write_episode(tmp_path / "episode.mcap", "two_joint", t, q, tau, status="diverged", diverged_at=at)
    samples = np.arange(len(t) - 1)  # sample k: row k to row k + 1
    after = t[samples] >= at - 1e-9
    saturated = ((tau[samples] < lo) | (tau[samples] > hi)).any(axis=1) & ~after
    assert after.sum() == 49 and saturated.sum() > 0
    data = refit.episodes_dataset([path], "two_joint")
    assert data.n_samples == len(samples) - after.sum() - saturated.sum()
    keep = ~after & ~saturated
    np.testing.assert_array_equal(data.tau, tau[samples][keep])
    lines = [line for line in capsys.readouterr().err.splitlines() if line]
    assert len(lines) == 1 and f"{int(after.sum())} at or after the divergence" in lines[0]
    assert f"{int(saturated.sum())} with a saturated torque" in lines[0]


def test_refit_uses_the_recorded_mark_and_the_applied_torque(tmp_path: Path, panda_run, capsys) -> None:
    _, run_dir = panda_run
    lo, hi = _ctrlrange("panda")
    commanded = _command(run_dir)["tau"][:-1]
    saturated = ((commanded < lo) | (commanded > hi)).any(axis=1)
    data = refit.episodes_dataset([run_dir], "panda")
    assert data.n_samples == len(commanded) - saturated.sum()
    np.testing.assert_array_equal(data.tau, commanded[~saturated])
    assert f"({int(saturated.sum())} with a saturated torque)" in capsys.readouterr().err


def test_refit_refuses_episodes_it_cannot_fit_on(tmp_path: Path) -> None:
    t, q, tau = _two_joint_rows()
    good = _write_episode(tmp_path / "good" / "episode.mcap", "two_joint", t, q, np.clip(tau, -500, 500))
    other = _write_episode(tmp_path / "other" / "episode.mcap", "three_joint", t, q, tau)
    with pytest.raises(UsageError, match="other.*three_joint"):
        refit.episodes_dataset([good, other], "two_joint")
    cut = _write_episode(tmp_path / "cut" / "episode.mcap", "two_joint", t, q, tau, status="interrupted")
    with pytest.raises(UsageError, match="cut short"):
        refit.episodes_dataset([cut], "two_joint")
    sat = _write_episode(tmp_path / "sat" / "episode.mcap", "two_joint", t, q, np.full_like(tau, 1000.0))
    with pytest.raises(UsageError, match="sat/episode.mcap: no sample left") as err:
        refit.episodes_dataset([good, sat], "two_joint")
    assert "\n" not in str(err.value)
