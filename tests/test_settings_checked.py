"""Issue 21: no setting is silently ignored, and everything is checked before any work.

A setting that cannot apply to a method is refused; a warm start's checkpoint is checked whole (arm,
model method and options, joint count, integrity) by ``config.resolve``, so ``run``, ``sweep`` and
``reproduce`` refuse it before any data is collected; every spelling of one checkpoint gives one
configuration hash; an initial state or reference the arm cannot be in is refused; a refused run
leaves no folder behind; and a warm-started run's ``result.json`` describes the checkpoint it ran.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import mujoco
import pytest

import tasks
from linn_bench.cli import main
from linn_bench.core import paths
from linn_bench.core.errors import UsageError
from linn_bench.experiment import config
from linn_bench.experiment import run as experiment
from linn_bench.methods.registry import all_methods
from linn_bench.training import checkpoint
from linn_bench.training import train as training


@pytest.fixture(scope="module")
def linn_run(tmp_path_factory) -> Path:
    """A completed linn run on two_joint (least squares, seconds): its folder holds ``final_model/``."""
    results = tmp_path_factory.mktemp("warm") / "results"
    result = experiment.run("two_joint", "linn", 0, {}, duration=0.5, results_dir=results, progress=False)
    run_dir = results / result["run_dir"]
    assert (run_dir / "final_model" / "model.json").is_file()
    return run_dir


def _copy_checkpoint(run_dir: Path, dest: Path, **meta_changes) -> Path:
    folder = shutil.copytree(run_dir / "final_model", dest)
    if meta_changes:
        meta = json.loads((folder / "model.json").read_text())
        meta.update(meta_changes)
        (folder / "model.json").write_text(json.dumps(meta))
    return Path(folder)


def _one_line_exit_2(argv: list[str], capsys) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


# --- 1. a setting that cannot apply to the method is refused ------------------------------------


@pytest.mark.parametrize("method", ["pd", "oracle", "slotine-li"])
def test_init_from_is_refused_for_a_method_without_a_learned_model(method, linn_run, tmp_path, capsys):
    line = _one_line_exit_2(["run", "two_joint", "--method", method, "--duration", "0.2", "--quiet",
                             "--results-dir", str(tmp_path / "r"), "--set", f"control.init_from={linn_run}"], capsys)
    assert "control.init_from" in line and repr(method) in line and "no learned model" in line
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("method,key,value,needle", [
    ("pd", "data.n_train", 100, "data.n_train does not apply to 'pd'"),
    ("oracle", "data.preset", "workspace", "data.preset does not apply to 'oracle'"),
    ("slotine-li", "model.config", "reference", "model.config does not apply to 'slotine-li'"),
    ("pd", "control.f", 2.0, "control.f does not apply"),
    ("oracle", "control.kappa", 0.5, "control.kappa does not apply"),
    ("linn-offline", "control.leak", "offline", "control.leak does not apply"),
    ("linn", "control.eps_N", 0.1, "control.eps_N does not apply"),
    ("slotine-li", "control.normalize_mu", 0.1, "control.normalize_mu does not apply to 'slotine-li'"),
])
def test_a_setting_the_method_would_ignore_is_refused(method, key, value, needle):
    with pytest.raises(UsageError, match=needle.replace(".", r"\.")):
        config.resolve("two_joint", method, {key: value})


@pytest.mark.parametrize("method,sets", [
    ("pd", {"control.adapt": True}),
    ("pd", {"model.width": 3}),
    ("slotine-li", {"train.epochs": 3}),
])
def test_model_keys_and_adaptation_stay_refused_for_model_free_methods(method, sets):
    key = next(iter(sets))
    with pytest.raises(UsageError, match=key.replace(".", r"\.")) as err:
        config.resolve("two_joint", method, sets)
    assert repr(method) in str(err.value)


def test_the_settings_that_do_apply_are_still_taken():
    cfg = config.resolve("two_joint", "linn", {"control.robust": True, "control.eps_N": 0.1, "control.f": 2.0})
    assert cfg["control"]["eps_N"] == [0.1, 0.1] and cfg["control"]["f"] == 2.0
    assert config.resolve("two_joint", "slotine-li", {"control.kappa": 0.2})["control"]["kappa"] == 0.2


# --- 2. a warm-started run's result.json describes the checkpoint it started from ----------------


def test_a_warm_start_records_its_checkpoint_and_trains_nothing(linn_run, tmp_path):
    results = tmp_path / "results"
    result = experiment.run("two_joint", "linn-offline", 0, {"control.init_from": str(linn_run)}, duration=0.3,
                            results_dir=results, progress=False)
    meta = json.loads((linn_run / "final_model" / "model.json").read_text())
    assert result["model_cache"] is None
    assert result["init_from"]["dir"] == str((linn_run / "final_model").resolve())
    assert result["init_from"]["sha256"] == meta["tensors_sha256"]
    assert result["identification"] is None  # an adaptive run's final weights have no offline test scores
    assert result["timing"]["train_s"] is None
    assert not (results / "datasets").exists() and not (results / "models").exists()  # nothing collected or trained
    on_disk = json.loads((results / result["run_dir"] / "result.json").read_text())
    assert on_disk["init_from"] == result["init_from"] and on_disk["model_cache"] is None


def test_a_warm_start_from_a_checkpoint_with_train_json_reports_its_scores(linn_run, tmp_path):
    results = linn_run.parents[4]
    cached = next((results / "models" / "two_joint" / "linn").glob("*/seed0"))
    want = training.offline_identification(json.loads((cached / "train.json").read_text()))
    result = experiment.run("two_joint", "linn", 0, {"control.init_from": str(cached)}, duration=0.3,
                            results_dir=tmp_path / "r", progress=False)
    assert want is not None and result["identification"] == want
    assert result["init_from"]["dir"] == str(cached.resolve()) and result["model_cache"] is None


# --- 3. a checkpoint that does not fit is refused by config.resolve, before any work -------------


@pytest.mark.parametrize("case", ["other-arm", "other-variant", "other-joint-count", "truncated", "no-tensors",
                                  "other-model-options"])
def test_a_checkpoint_that_does_not_fit_is_refused_up_front(case, linn_run, tmp_path, capsys):
    sets: dict = {}
    if case == "other-arm":
        folder, needle = _copy_checkpoint(linn_run, tmp_path / "ck", task="three_joint"), "arm 'three_joint'"
    elif case == "other-variant":
        folder, needle = _copy_checkpoint(linn_run, tmp_path / "ck", method="linn-mlp"), "model method 'linn-mlp'"
    elif case == "other-joint-count":
        folder, needle = _copy_checkpoint(linn_run, tmp_path / "ck", n_joints=3), "joint count 3"
    elif case == "truncated":
        folder, needle = _copy_checkpoint(linn_run, tmp_path / "ck"), "damaged or truncated"
        blob = (folder / "model.safetensors").read_bytes()
        (folder / "model.safetensors").write_bytes(blob[: len(blob) // 2])
    elif case == "no-tensors":
        folder, needle = _copy_checkpoint(linn_run, tmp_path / "ck"), "incomplete"
        (folder / "model.safetensors").unlink()
    else:
        folder, needle = linn_run, "model.features 'eq21' (this run: 'augmented')"
        sets = {"model.features": "augmented"}
    with pytest.raises(UsageError, match="control.init_from") as err:
        config.resolve("two_joint", "linn", {**sets, "control.init_from": str(folder)})
    assert needle in str(err.value)
    results = tmp_path / "results"
    argv = ["run", "two_joint", "--method", "linn", "--duration", "0.2", "--quiet", "--results-dir", str(results),
            "--set", f"control.init_from={folder}"] + [f"--set={k}={json.dumps(v)}" for k, v in sets.items()]
    assert needle in _one_line_exit_2(argv, capsys)
    assert not results.exists()  # no dataset collected, no model trained


def test_a_variant_checkpoint_is_refused_for_another_variant(linn_run, tmp_path):
    with pytest.raises(UsageError, match="model method 'linn'; this run needs model method 'linn-aug'"):
        config.resolve("two_joint", "linn-aug", {"control.init_from": str(linn_run)})


# --- 4. one checkpoint, one configuration hash -------------------------------------------------


def test_every_spelling_of_a_checkpoint_gives_one_hash(linn_run, monkeypatch):
    monkeypatch.chdir(linn_run.parent)
    spellings = [linn_run.name, str(linn_run), str(linn_run / "final_model"), f"./{linn_run.name}/final_model",
                 f"../{linn_run.parent.name}/{linn_run.name}"]
    cfgs = [config.resolve("two_joint", "linn-offline", {"control.init_from": s}) for s in spellings]
    assert len({paths.config_hash(c) for c in cfgs}) == 1
    assert cfgs[0]["control"]["init_from"] == str((linn_run / "final_model").resolve())


def test_the_hash_without_init_from_is_unchanged():
    # tests/test_spec.py holds every arm x method; this is its two_joint pd reference, spelled out
    assert paths.config_hash(config.resolve("two_joint", "pd")) == paths.config_hash(
        config.resolve("two_joint", "pd", {"control.init_from": ""}))


# --- 5. initial states and references the arm cannot be in --------------------------------------


@pytest.mark.parametrize("arm,key,value,needle", [
    ("panda", "initial.q", [0, 2.5, 0, -1.5, 0, 1.5, 0], "initial.q: joint 2 = 2.5 rad is outside its range [-1.7628, 1.7628]"),
    ("two_joint", "initial.q", 100, "initial.q: joint 1 = 100 rad is past episode.q_bound"),
    ("iiwa14", "initial.qd", 1000, "initial.qd: joint 1 = 1000 rad/s is past iiwa14's speed bound |qd| <= 10"),
    ("two_joint", "initial.qd", [0, 16], "initial.qd: joint 2 = 16 rad/s is past two_joint's speed bound |qd| <= 15"),
    ("panda", "reference.amplitude", 2.0, "reference: joint 2 sweeps offset ± amplitude = [-2, 2] rad, outside"),
    ("ur5e", "reference.offset", [0, 0, 3.0, 0, 0, 0], "reference: joint 3 sweeps"),
    ("two_joint", "reference.offset", 6.2, "past episode.q_bound"),
])
def test_an_impossible_initial_state_or_reference_is_refused(arm, key, value, needle, tmp_path, capsys):
    with pytest.raises(UsageError) as err:
        config.resolve(arm, "pd", {key: value})
    assert needle in str(err.value)
    results = tmp_path / "results"
    line = _one_line_exit_2(["run", arm, "--method", "pd", "--duration", "0.2", "--quiet", "--results-dir",
                             str(results), "--set", f"{key}={json.dumps(value)}"], capsys)
    assert needle in line and not results.exists()


def test_the_joint_ranges_are_mujocos():
    for arm in tasks.ARMS.values():
        model = mujoco.MjModel.from_xml_path(str(arm.xml_path()))
        ranges = arm.joint_ranges()
        assert len(ranges) == arm.n_joints
        for j in range(arm.n_joints):
            assert (ranges[j] is None) == (not model.jnt_limited[j])
            if ranges[j] is not None:
                assert ranges[j] == tuple(float(v) for v in model.jnt_range[j])
    assert tasks.get_arm("panda").joint_ranges()[1] == pytest.approx((-1.7628, 1.7628))
    assert tasks.get_arm("panda").joint_ranges() is tasks.get_arm("panda").joint_ranges()  # read once


def test_every_default_configuration_is_valid():
    for arm in tasks.ARMS:
        for method in all_methods():
            config.resolve(arm, method)


def test_a_state_inside_the_limits_is_taken():
    cfg = config.resolve("panda", "pd", {"initial.q": [0, 1.7, 0, -1.5, 0, 1.5, 0], "initial.qd": 9.5})
    assert cfg["initial"]["q"][1] == 1.7 and cfg["initial"]["qd"] == [9.5] * 7


# --- 6. a refused run creates nothing -----------------------------------------------------------


def test_a_run_refused_while_building_its_controller_leaves_no_folder(tmp_path, monkeypatch, capsys):
    def refuse(*args, **kwargs):
        raise UsageError("model cache is unusable (test)")

    monkeypatch.setattr(training, "ensure_trained", refuse)
    results = tmp_path / "new" / "results"
    line = _one_line_exit_2(["run", "two_joint", "--method", "linn", "--duration", "0.2", "--quiet",
                             "--results-dir", str(results)], capsys)
    assert "model cache is unusable" in line
    assert not (tmp_path / "new").exists()


def test_a_refused_run_keeps_an_existing_results_dir_untouched(tmp_path, monkeypatch, capsys):
    results = tmp_path / "results"
    (results / "keep").mkdir(parents=True)

    def refuse(*args, **kwargs):
        raise UsageError("refused (test)")

    monkeypatch.setattr(training, "ensure_trained", refuse)
    _one_line_exit_2(["run", "two_joint", "--method", "linn", "--duration", "0.2", "--quiet",
                      "--results-dir", str(results)], capsys)
    assert sorted(p.name for p in results.iterdir()) == ["keep"]


def test_checkpoint_file_hash_is_what_save_records(linn_run):
    meta = checkpoint.read_config(linn_run / "final_model")
    assert checkpoint.file_sha256(linn_run / "final_model" / "model.safetensors") == meta["tensors_sha256"]
