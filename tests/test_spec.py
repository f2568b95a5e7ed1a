"""The run specification built at the boundary: the same configuration and hash as before it existed.

``tests/data/configs_before_spec.json`` was written by the code before the refactor into layers
(``config.resolve`` of commit b52b10f) for every arm x method and a few overrides: the reference the
new objects are held against.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import tasks
from linn_bench.core import paths
from linn_bench.core.errors import UsageError
from linn_bench.experiment import config
from linn_bench.experiment.spec import RunSpec
from linn_bench.methods import get_method

BEFORE = json.loads((Path(__file__).parent / "data" / "configs_before_spec.json").read_text())


@pytest.mark.parametrize("key", sorted(BEFORE))
def test_the_spec_gives_the_configuration_and_hash_of_before(key):
    ref = BEFORE[key]
    arm, method = key.split("/")[:2]
    spec = RunSpec.build(arm, method, seed=3, overrides=ref.get("overrides"))
    assert spec.config_dict() == ref["config"]
    assert spec.config_hash == ref["hash"]
    assert paths.config_hash(config.resolve(arm, method, ref.get("overrides"))) == ref["hash"]


def test_every_arm_and_method_is_covered_by_the_reference():
    from linn_bench.methods.registry import METHODS

    assert {f"{a}/{m}" for a in tasks.ARMS for m in METHODS} <= set(BEFORE)


def test_the_spec_holds_objects_and_a_read_only_configuration():
    spec = RunSpec.build("two_joint", "linn", seed=7, overrides={"control.Kv": 12.0}, duration=2.0, name="kv12")
    assert spec.arm is tasks.get_arm("two_joint") and spec.method is get_method("linn")
    assert spec.task == "two_joint" and spec.seed == 7 and spec.name == "kv12"
    assert spec.config["control"]["Kv"] == (12.0, 12.0) and spec.config["episode"]["duration"] == 2.0
    with pytest.raises(TypeError):
        spec.config["control"]["Kv"] = 1.0  # type: ignore[index]
    copy = spec.config_dict()
    copy["control"]["Kv"] = [1.0, 1.0]
    assert spec.config_dict()["control"]["Kv"] == [12.0, 12.0]
    assert spec.run_dir(Path("r")) == Path("r/runs/two_joint/linn/kv12/seed7")


def test_every_bad_key_is_reported_at_once():
    with pytest.raises(UsageError) as err:
        RunSpec.build("two_joint", "pd", overrides={"foo": 1, "control.Kv": "x", "episode.nope": 2})
    message = str(err.value)
    assert message.startswith("3 bad --set keys")
    assert "'foo'" in message and "control.Kv takes one number" in message and "'episode.nope'" in message
    assert "\n" not in message


def test_a_bad_seed_or_name_is_refused_before_anything_is_resolved():
    with pytest.raises(UsageError, match="seed"):
        RunSpec.build("two_joint", "pd", seed=-1)
    with pytest.raises(UsageError, match="name"):
        RunSpec.build("two_joint", "pd", name="../x")
