"""Recordings as any MCAP tool reads them (issue 25): one message per sample, schemas that decode them,
the arm's link frames, and the files of the older recorder.

The generic side of these tests knows nothing of linn-bench: the ``mcap`` package's ``make_reader``,
and protobuf message classes built from the schema stored in the file, as Foxglove or any
protobuf-aware MCAP tool builds them.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import jsonschema
import mujoco
import numpy as np
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf.unknown_fields import UnknownFieldSet
from mcap.reader import make_reader
from mcap.writer import Writer

from linn_bench.control import SlidingModeController
from linn_bench.core.assets import mjcf_path
from linn_bench.core.errors import UsageError
from linn_bench.experiment import config
from linn_bench.sim.probes import default_probes
from linn_bench.sim.recording import EpisodeRecorder, read_episode
from linn_bench.sim.runner import run_tracking
from linn_bench.viewer import foxglove

DT = 0.01
DURATION = 3.0
ARMS = ("two_joint", "three_joint", "ur5e", "panda", "iiwa14")


def generic_class(schema):
    """The message class of an MCAP protobuf schema, from its FileDescriptorSet alone."""
    pool = descriptor_pool.DescriptorPool()
    for file in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
        pool.Add(file)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))


def generic_messages(path: Path, topic: str | None = None) -> dict[str, list]:
    """topic → [(log time, publish time, decoded message)], in log-time order, by ``make_reader``."""
    out: dict[str, list] = {}
    classes: dict[int, type] = {}
    with open(path, "rb") as fh:
        for schema, channel, message in make_reader(fh).iter_messages(topics=[topic] if topic else None):
            if channel.message_encoding == "protobuf":
                cls = classes.setdefault(schema.id, generic_class(schema))
                decoded = cls.FromString(message.data)
            else:
                decoded = json.loads(message.data)
            out.setdefault(channel.topic, []).append((message.log_time, message.publish_time, decoded))
    return out


def _repeated(field) -> bool:
    repeated = getattr(field, "is_repeated", None)  # newer protobuf; ``label`` before
    return bool(repeated) if repeated is not None else field.label == field.LABEL_REPEATED


@pytest.fixture(scope="module")
def episode(tmp_path_factory):
    """A 3 s pd tracking episode of two_joint at 10 ms, recorded by the loop's probes."""
    path = tmp_path_factory.mktemp("episode") / "episode.mcap"
    cfg = config.resolve("two_joint", "pd", {"episode.duration": DURATION, "control.period": DT})
    controller = SlidingModeController(cfg["control"], None, DT)
    recorder = EpisodeRecorder(path, {"task": "two_joint", "method": "pd", "seed": 0})
    log = run_tracking("two_joint", cfg, controller, 0, probes=default_probes(controller, recorder=recorder))
    recorder.close(status="complete" if log.status == "ok" else "diverged")
    assert log.status == "ok" and len(log.t) == round(DURATION / DT)
    return path, log


def test_a_generic_reader_gets_one_joint_state_per_control_step(episode):
    path, log = episode
    messages = generic_messages(path)
    joint_state = messages["/joint_state"]
    assert len(joint_state) == len(log.t) == 300
    log_ns = np.array([m[0] for m in joint_state])
    assert np.array_equal(log_ns, np.arange(300) * 10_000_000)  # spaced by the control period, from 0
    assert [m[1] for m in joint_state] == list(log_ns)  # publish time = log time
    q = np.array([list(m[2].q) for m in joint_state])
    assert np.array_equal(q, log.q)  # every bit of the run's q
    assert np.array_equal(np.array([list(m[2].qd) for m in joint_state]), log.qd)
    model = mujoco.MjModel.from_xml_path(str(mjcf_path("two_joint")))
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(model.njnt)]
    assert all(list(m[2].name) == names == ["joint1", "joint2"] for m in joint_state)
    for topic, field, array in (("/reference", "q", log.q_ref), ("/command", "tau", log.tau),
                                ("/command", "tau_applied", log.tau_applied), ("/sliding", "s", log.s),
                                ("/model", "p", log.p), ("/model", "p_hat", log.p_hat), ("/tf", None, None)):
        rows = messages[topic]
        assert [m[0] for m in rows] == list(log_ns), topic  # every channel: one message per step
        if field is not None:
            assert np.array_equal(np.array([list(getattr(m[2], field)) for m in rows]), array), (topic, field)


def test_every_channel_schema_validates_its_messages(episode):
    path, _ = episode
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        channels = {c.id: c for c in summary.channels.values()}
        counts: dict[str, int] = {}
        lengths: dict[tuple[str, str], set[int]] = {}
        for schema, channel, message in reader.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if schema.encoding == "jsonschema":
                assert channel.message_encoding == "json"
                spec = json.loads(schema.data)
                jsonschema.validators.validator_for(spec).check_schema(spec)
                jsonschema.validate(json.loads(message.data), spec)
                continue
            assert (schema.encoding, channel.message_encoding) == ("protobuf", "protobuf"), channel.topic
            cls = generic_class(schema)
            decoded = cls.FromString(message.data)
            assert len(UnknownFieldSet(decoded)) == 0, channel.topic  # nothing the schema does not describe
            assert cls.FromString(decoded.SerializeToString()) == decoded
            for field in cls.DESCRIPTOR.fields:
                if _repeated(field):
                    lengths.setdefault((channel.topic, field.name), set()).add(len(getattr(decoded, field.name)))
    assert set(counts) == {c.topic for c in channels.values()}
    assert {"/joint_state", "/reference", "/command", "/sliding", "/model", "/tf", "/scene"} <= set(counts)
    for (topic, field), sizes in lengths.items():
        assert len(sizes) == 1, (topic, field, sizes)  # one fixed size per field
    assert lengths[("/joint_state", "q")] == {2} and lengths[("/tf", "transforms")] == {2}


@pytest.mark.parametrize("arm", ARMS)
def test_the_frame_transforms_of_the_home_pose_are_mujocos_xpos_and_xquat(tmp_path, arm):
    model = mujoco.MjModel.from_xml_path(str(mjcf_path(arm)))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "home"))
    mujoco.mj_kinematics(model, data)
    path = tmp_path / "episode.mcap"
    with EpisodeRecorder(path, {"task": arm}) as rec:
        rec.record("/joint_state", 0.5, {"q": data.qpos.copy(), "qd": np.zeros(model.nv)})
    messages = generic_messages(path)
    (log_ns, _, tf), = messages["/tf"]
    assert log_ns == 500_000_000
    bodies = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(1, model.nbody)]
    assert [t.child_frame_id for t in tf.transforms] == bodies
    for b, t in enumerate(tf.transforms, start=1):
        assert t.parent_frame_id == "world"
        assert (t.timestamp.seconds, t.timestamp.nanos) == (0, 500_000_000)
        np.testing.assert_allclose([t.translation.x, t.translation.y, t.translation.z], data.xpos[b], rtol=0,
                                   atol=1e-12)
        np.testing.assert_allclose([t.rotation.w, t.rotation.x, t.rotation.y, t.rotation.z], data.xquat[b],
                                   rtol=0, atol=1e-12)
    (_, _, scene), = messages["/scene"]
    frames = {"world", *bodies}
    assert {e["frame_id"] for e in scene["entities"]} <= frames and all(e["frame_locked"] for e in scene["entities"])
    kinds = model.geom_type
    capsules = int(np.sum(kinds == mujoco.mjtGeom.mjGEOM_CAPSULE))
    cylinders = int(np.sum(kinds == mujoco.mjtGeom.mjGEOM_CYLINDER))
    drawn = {k: sum(len(e[k]) for e in scene["entities"]) for k in ("cylinders", "spheres")}
    assert drawn == {"cylinders": capsules + cylinders, "spheres": 2 * capsules + int(np.sum(
        kinds == mujoco.mjtGeom.mjGEOM_SPHERE))}  # a capsule: a cylinder and a sphere at each end


def test_the_projects_reader_gets_the_same_arrays_and_the_joint_names(episode):
    path, log = episode
    ep = read_episode(path)
    assert ep.joint_names == ["joint1", "joint2"]
    assert "/tf" not in ep.channels and "/scene" not in ep.channels  # for viewers, not series
    np.testing.assert_array_equal(ep.channel("/joint_state")["t"], np.arange(300) * 10_000_000 / 1e9)  # ns, exactly
    np.testing.assert_array_equal(ep.channel("/command")["saturated"], 1.0 * log.saturated)
    np.testing.assert_array_equal(ep.channel("/model")["eps"], log.p - log.p_hat)


def _old_recording(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """A file as the recorders before issue 25 wrote it: JSON messages, per row and columnar (``_t``)."""
    t = np.arange(30) * DT
    q = np.stack([np.sin(t), np.cos(t)], axis=1)
    with open(path, "wb") as fh:
        writer = Writer(fh)
        writer.start(profile="", library="linn-bench")
        writer.add_metadata("run", {"task": json.dumps("two_joint"), "seed": "0"})
        schema = writer.register_schema("joint_state", "jsonschema", b'{"type": "object"}')
        js = writer.register_channel("/joint_state", "json", schema)
        command = writer.register_channel("/command", "json", writer.register_schema("command", "jsonschema", b"{}"))
        for k in range(30):
            ns = int(round(t[k] * 1e9))
            writer.add_message(js, ns, json.dumps({"q": q[k].tolist(), "qd": [None, 0.0]}).encode(), ns)
        for a in (0, 10, 20):  # the columnar recorder: one message per run of rows
            rows = {"_t": [int(round(x * 1e9)) for x in t[a:a + 10]], "tau": (2 * q[a:a + 10]).tolist()}
            writer.add_message(command, rows["_t"][0], json.dumps(rows).encode(), rows["_t"][0])
        writer.add_metadata("end", {"status": "complete", "messages": "60"})
        writer.finish()
    return t, q


def test_recordings_of_the_older_recorder_still_open(tmp_path):
    t, q = _old_recording(tmp_path / "old.mcap")
    ep = read_episode(tmp_path / "old.mcap")
    assert ep.complete and ep.metadata["task"] == "two_joint" and ep.joint_names is None
    np.testing.assert_allclose(ep.channel("/joint_state")["t"], t, atol=1e-12)
    np.testing.assert_array_equal(ep.channel("/joint_state")["q"], q)
    assert np.isnan(ep.channel("/joint_state")["qd"][:, 0]).all()  # JSON null
    np.testing.assert_array_equal(ep.channel("/command")["tau"], 2 * q)
    np.testing.assert_allclose(ep.channel("/command")["t"], t, atol=1e-12)


def test_another_tools_recording_fails_with_one_line_naming_its_format(tmp_path):
    path = tmp_path / "bag.mcap"
    with open(path, "wb") as fh:
        writer = Writer(fh)
        writer.start()
        schema = writer.register_schema("sensor_msgs/msg/JointState", "ros2msg", b"float64[] position")
        channel = writer.register_channel("/joint_states", "cdr", schema)
        writer.add_message(channel, 0, b"\x00\x01\x00\x00", 0)
        writer.finish()
    with pytest.raises(UsageError) as err:
        read_episode(path)
    message = str(err.value)
    assert "\n" not in message and "cdr" in message and "sensor_msgs/msg/JointState" in message
    assert "protobuf" in message and "json" in message  # and what is read instead


def test_infinities_and_nan_keep_their_values(tmp_path):
    path = tmp_path / "episode.mcap"
    with EpisodeRecorder(path, {}) as rec:
        rec.record("/joint_state", 0.0, {"q": np.array([np.nan, -np.inf]), "qd": np.inf})
    js = read_episode(path).channel("/joint_state")
    assert np.isnan(js["q"][0, 0]) and js["q"][0, 1] == -np.inf and js["qd"][0] == np.inf


def test_a_field_that_changes_shape_is_refused_and_the_file_kept_as_partial(tmp_path):
    path = tmp_path / "episode.mcap"
    rec = EpisodeRecorder(path, {})
    rec.record("/joint_state", 0.0, {"q": np.zeros(2)})
    rec.flush()
    rec.record("/joint_state", 0.01, {"q": np.zeros(3)})
    with pytest.raises(UsageError, match="field 'q'.*shape"):
        rec.close()
    assert not path.exists() and read_episode(tmp_path / "episode.partial.mcap").end["status"] == "exception"


def test_the_foxglove_layout_plots_what_a_recording_holds(episode):
    path, _ = episode
    data = foxglove.layout()
    assert foxglove.layout_path().parent.name == "viewer"

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(data["layout"])) == sorted(data["configById"])  # every panel placed once
    assert data["configById"]["3D!arm"]["topics"]["/scene"]["visible"] is True
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        fields = {c.topic: {f.name for f in generic_class(reader.get_summary().schemas[c.schema_id]).DESCRIPTOR.fields}
                  for c in reader.get_summary().channels.values() if c.message_encoding == "protobuf"}
    paths = foxglove.plotted_paths(data)
    pattern = re.compile(r"^(/[a-z_]+)\.([a-z_]+)\[(\d)\]$")
    parsed = [pattern.match(p).groups() for p in paths]
    assert all(field in fields[topic] for topic, field, _ in parsed), paths
    largest = max(mujoco.MjModel.from_xml_path(str(mjcf_path(a))).nq for a in ARMS)
    for wanted in (("/joint_state", "q"), ("/reference", "q"), ("/command", "tau"), ("/sliding", "s"),
                   ("/model", "p"), ("/model", "p_hat")):
        assert sorted(int(j) for topic, field, j in parsed if (topic, field) == wanted) == list(range(largest))


def test_a_real_arm_records_what_the_controller_read_and_the_disturbance(tmp_path):
    cfg = config.resolve("two_joint", "pd", {"episode.duration": 1.0, "control.period": DT,
                                             "sensor.noise_q": 1e-3, "plant.disturbance": "step",
                                             "plant.disturbance_nm": [2.0, -1.0], "plant.disturbance_start_s": 0.3})
    controller = SlidingModeController(cfg["control"], None, DT)
    path = tmp_path / "episode.mcap"
    recorder = EpisodeRecorder(path, {"task": "two_joint"})
    log = run_tracking("two_joint", cfg, controller, 0, probes=default_probes(controller, recorder=recorder))
    recorder.close()
    messages = generic_messages(path)
    measured = np.array([list(m[2].q) for m in messages["/measured"]])
    assert np.array_equal(measured, log.q_meas) and not np.array_equal(measured, log.q)  # noise: not the truth
    assert np.array_equal(np.array([list(m[2].s) for m in messages["/measured"]]), log.s_meas)
    torque = np.array([list(m[2].tau) for m in messages["/disturbance"]])
    assert np.array_equal(torque, np.where(np.arange(100)[:, None] >= 30, [2.0, -1.0], 0.0))
    # without sensors or disturbances (the episode fixture): neither channel
    plain = tmp_path / "plain.mcap"
    recorder = EpisodeRecorder(plain, {"task": "two_joint"})
    cfg = config.resolve("two_joint", "pd", {"episode.duration": 1.0, "control.period": DT})
    run_tracking("two_joint", cfg, controller, 0, probes=default_probes(controller, recorder=recorder))
    recorder.close()
    assert not {"/measured", "/disturbance"} & set(generic_messages(plain))
