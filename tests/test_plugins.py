"""A researcher's own method as a plugin: found by entry point or by reference, usable in every command.

The example plugin ``plugins/linn-bench-ffnn`` is installed by ``scripts/setup.sh`` like any package
of a user's; the broken plugins below are modules written into a temporary folder.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import torch

from linn_bench.core.errors import UsageError
from linn_bench.experiment.spec import RunSpec
from linn_bench.methods import ENTRY_POINT_GROUP, get_method, registry

QUICK = ["--set", "train.epochs=3", "--set", "train.patience=0"]

BROKEN = '''
import numpy as np
from linn_bench.control.smc import StepInfo
from linn_bench.methods import Method

NOT_A_METHOD = 42

def RAISES():
    raise RuntimeError("boom in the factory")

def _build_wrong(task, n_joints, config):
    return "a string, not a model"

WRONG_MODEL = Method("wrong-model", "returns a string from build_model", build_model=_build_wrong)

class _Incomplete:
    dt = 0.01

INCOMPLETE = Method("incomplete", "a controller without compute", build_controller=lambda ctx: _Incomplete())

class _NaNController:
    adaptive = False
    def __init__(self, n, dt):
        self.dt, self.Lambda, self.n = dt, np.ones(n), n
    def compute(self, q, qd, q_ref, qd_ref, qdd_ref):
        z = np.zeros(self.n)
        return StepInfo(e=q - q_ref, de=qd - qd_ref, s=z, s1=z, s2=z, p_hat=z, tau=np.full(self.n, np.nan), H_hat=None)
    def adapt(self):
        pass

NAN = Method("nan-torques", "a controller whose torques are NaN",
             build_controller=lambda ctx: _NaNController(len(ctx.config["initial"]["q"]), ctx.period))

CLASH = Method("pd", "takes a built-in's name")
'''


@pytest.fixture
def broken(tmp_path, monkeypatch):
    """A module ``broken_plugins`` of faulty methods, importable in this process and in subprocesses."""
    (tmp_path / "broken_plugins.py").write_text(textwrap.dedent(BROKEN))
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(filter(None, [str(tmp_path), os.environ.get("PYTHONPATH")])))
    yield tmp_path
    for name in [n for n, m in registry._loaded.items() if m.source.startswith("broken_plugins")]:
        registry._loaded.pop(name)


def _cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "linn_bench.cli", *args], capture_output=True, text=True,
                          timeout=600, cwd=cwd)


def test_the_example_plugin_is_found_through_its_entry_point():
    from importlib import metadata

    names = {ep.name: ep.value for ep in metadata.entry_points(group=ENTRY_POINT_GROUP)}
    assert names.get("ffnn") == "linn_bench_ffnn:METHOD"
    method = get_method("ffnn")
    assert method.source == "entry point of linn-bench-ffnn" and method.ref == "ffnn"
    assert method.learned and not method.adaptive and method.hyperparams_path.name == "ffnn.toml"
    assert "ffnn" in registry.dynamics_methods() and "ffnn" in registry.all_methods()


def test_a_method_by_reference_is_the_same_method():
    import linn_bench_ffnn

    assert get_method("linn_bench_ffnn:METHOD").build_model is linn_bench_ffnn.METHOD.build_model


@pytest.mark.parametrize("ref, words", [
    ("no_such_module:X", ["method plugin no_such_module:X", "cannot import no_such_module"]),
    ("broken_plugins:MISSING", ["method plugin broken_plugins:MISSING", "no attribute 'MISSING'"]),
    ("broken_plugins:NOT_A_METHOD", ["broken_plugins:NOT_A_METHOD is a int, not a linn_bench.methods.Method"]),
    ("broken_plugins:RAISES", ["broken_plugins:RAISES: calling it raised RuntimeError: boom in the factory"]),
    ("broken_plugins:CLASH", ["name 'pd' is a built-in method's"]),
    ("not a reference:", ["a plugin reference is package.module:attribute"]),
])
def test_a_broken_plugin_is_a_one_line_error_naming_it(broken, ref, words):
    with pytest.raises(UsageError) as err:
        get_method(ref)
    for word in words:
        assert word in str(err.value)
    proc = _cli("run", "two_joint", "--method", ref, "--duration", "0.1", "--results-dir", str(broken / "r"))
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and words[0] in proc.stderr


def test_a_builder_of_the_wrong_type_is_refused_up_front_naming_the_plugin(broken):
    with pytest.raises(UsageError, match=r"method 'wrong-model' \(broken_plugins:WRONG_MODEL\): build_model returned str"):
        RunSpec.build("two_joint", "broken_plugins:WRONG_MODEL")
    with pytest.raises(UsageError, match=r"method 'incomplete' \(broken_plugins:INCOMPLETE\).*lacks Lambda, compute, adapt"):
        get_method("broken_plugins:INCOMPLETE").make_controller(
            __import__("linn_bench.methods", fromlist=["ControllerContext"]).ControllerContext("two_joint", {}))


def test_nan_torques_are_a_recorded_divergence_not_a_crash(broken):
    out = broken / "r"
    proc = _cli("run", "two_joint", "--method", "broken_plugins:NAN", "--duration", "0.5", "--quiet",
                "--results-dir", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "two_joint / nan-torques / 0" in proc.stdout and "diverged" in proc.stdout
    (result_file,) = out.glob("runs/two_joint/nan-torques/*/seed0/result.json")
    result = json.loads(result_file.read_text())
    assert result["status"] == "diverged" and result["diverge_reason"] == "non-finite torque"
    assert result["diverged_at_s"] == 0.0 and result["method"] == "nan-torques"


def test_the_black_box_control_model_is_the_torch_model_and_its_jacobian():
    import linn_bench_ffnn

    torch.manual_seed(0)
    model = linn_bench_ffnn.build("two_joint", 2, {"hidden": [16, 8]})
    rng = np.random.default_rng(1)
    q, qd, qdd = (rng.normal(size=(5, 2)) for _ in range(3))
    with torch.no_grad():
        tau = model.inverse_dynamics(*(torch.as_tensor(a) for a in (q, qd, qdd))).numpy()
    cm = model.control_model()
    for i in range(5):
        np.testing.assert_allclose(cm.inverse(q[i], qd[i], qdd[i]), tau[i], rtol=1e-12, atol=1e-12)
    # H = d tau / d qdd at qdd = 0, against central differences of the torch model
    eps = 1e-6
    for i in range(3):
        H_fd = np.empty((2, 2))
        for k in range(2):
            d = np.zeros(2)
            d[k] = eps
            with torch.no_grad():
                plus = model.inverse_dynamics(*(torch.as_tensor(a[None]) for a in (q[i], qd[i], d))).numpy()[0]
                minus = model.inverse_dynamics(*(torch.as_tensor(a[None]) for a in (q[i], qd[i], -d))).numpy()[0]
            H_fd[:, k] = (plus - minus) / (2 * eps)
        np.testing.assert_allclose(cm.mass_matrix(q[i], qd[i]), H_fd, rtol=1e-6, atol=1e-8)
        comp = model.components(torch.as_tensor(q[i:i + 1]), torch.as_tensor(qd[i:i + 1]))
        np.testing.assert_allclose(comp.H.detach().numpy()[0], H_fd, rtol=1e-6, atol=1e-8)
    # forward dynamics invert the affine part exactly: tau = f(q, qd, 0) + H qdd  =>  qdd
    rest = np.array([cm.inverse(q[i], qd[i], np.zeros(2)) for i in range(5)])
    H = np.array([cm.mass_matrix(q[i], qd[i]) for i in range(5)])
    target = rest + np.einsum("bij,bj->bi", H, qdd)
    qdd_hat, _ = cm.forward_batch(q, qd, target)
    np.testing.assert_allclose(qdd_hat, qdd, rtol=1e-9, atol=1e-9)


@pytest.mark.slow
def test_the_example_plugin_works_in_every_command(tmp_path):
    """run, train, identify, config, sweep, leaderboard and replay with the installed plugin."""
    results = tmp_path / "results"
    run = _cli("run", "two_joint", "--method", "ffnn", "--duration", "1", "--quiet", *QUICK,
               "--results-dir", str(results))
    assert run.returncode == 0, run.stderr
    assert "two_joint / ffnn / 0" in run.stdout and "model trained and cached" in run.stdout
    (result_file,) = results.glob("runs/two_joint/ffnn/*/seed0/result.json")
    result = json.loads(result_file.read_text())
    assert result["status"] == "ok" and result["method"] == "ffnn"
    assert result["config"]["model"] == {"hidden": [64, 64], "activation": "tanh"}  # the plugin's own TOML
    assert result["model_cache"]["dir"].startswith("models/two_joint/ffnn/")
    again = _cli("run", "two_joint", "--method", "ffnn", "--duration", "1", "--quiet", *QUICK,
                 "--results-dir", str(results))
    assert again.returncode == 0 and "model reused from the cache" in again.stdout
    cfg_hash = _cli("config", "two_joint", "--method", "ffnn", *QUICK, "--set", "episode.duration=1.0", "--hash")
    assert cfg_hash.returncode == 0 and cfg_hash.stdout.strip() == result["config_hash"]

    train = _cli("train", "three_joint", "--method", "ffnn", *QUICK, "--results-dir", str(results))
    assert train.returncode == 0, train.stderr
    assert list(results.glob("models/three_joint/ffnn/*/seed0/model.safetensors"))

    ident = _cli("identify", "delan_character", "--method", "ffnn", *QUICK, "--results-dir", str(results))
    assert ident.returncode == 0, ident.stderr

    board = _cli("leaderboard", "--all", "--results-dir", str(results))
    assert board.returncode == 0, board.stderr
    assert "ffnn" in (results / "LEADERBOARD.all.md").read_text()
    assert any(row.startswith("two_joint,ffnn") for row in (results / "leaderboard.all.csv").read_text().splitlines())

    rrd = tmp_path / "ep.rrd"
    replay = _cli("replay", str(result_file.parent), "--save", str(rrd))
    assert replay.returncode == 0, replay.stderr
    assert rrd.stat().st_size > 0

    spec = tmp_path / "plug.toml"
    spec.write_text(textwrap.dedent('''
        name = "plug"
        tasks = ["two_joint"]
        methods = ["ffnn"]
        seeds = [0, 1]
        [set]
        "episode.duration" = 1.0
        "train.epochs" = 3
    '''))
    sweep = _cli("sweep", str(spec), "--workers", "2", "--quiet", "--results-dir", str(tmp_path / "sw"))
    assert sweep.returncode == 0, sweep.stdout + sweep.stderr
    rows = (tmp_path / "sw" / "sweeps" / "plug" / "runs.csv").read_text().splitlines()
    assert sum(",ffnn," in r and ",ok," in r for r in rows) == 2, rows


@pytest.mark.slow
def test_the_documented_controller_plugin_runs_and_sweeps_by_reference(tmp_path, monkeypatch):
    """The controller example of docs/plugins.md, given as module:attribute to run and to a sweep's workers."""
    doc = (Path(__file__).resolve().parents[1] / "docs" / "plugins.md").read_text()
    (block,) = [b for b in re.findall(r"```python\n(.*?)```", doc, re.S) if "class MyController" in b]
    (tmp_path / "doc_controller.py").write_text(block)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(filter(None, [str(tmp_path), os.environ.get("PYTHONPATH")])))
    results = tmp_path / "results"
    run = _cli("run", "two_joint", "--method", "doc_controller:METHOD", "--duration", "1", "--quiet",
               "--results-dir", str(results))
    assert run.returncode == 0, run.stderr
    (result_file,) = results.glob("runs/two_joint/mypd/*/seed0/result.json")
    result = json.loads(result_file.read_text())
    assert result["status"] == "ok" and np.all(np.isfinite(result["metrics"]["tracking_rmse_final"]))
    spec = tmp_path / "ref.toml"
    spec.write_text('name = "ref"\ntasks = ["two_joint"]\nmethods = ["doc_controller:METHOD"]\nseeds = [0, 1]\n'
                    '[set]\n"episode.duration" = 1.0\n')
    sweep = _cli("sweep", str(spec), "--workers", "2", "--quiet", "--results-dir", str(tmp_path / "sw"))
    assert sweep.returncode == 0, sweep.stdout + sweep.stderr
    rows = (tmp_path / "sw" / "sweeps" / "ref" / "runs.csv").read_text().splitlines()
    assert sum(",mypd," in r and ",ok," in r for r in rows) == 2, rows
