"""Episode recording: MCAP round trip, truncated files, metadata, bad input (and tests/test_recording_mcap.py)."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from linn_bench.core.errors import UsageError
from linn_bench.sim.recording import EpisodeRecorder, find_episode, package_versions, read_episode

DT = 0.01


def _write(path: Path, steps: int = 300, flush_every: int = 100) -> dict[str, np.ndarray]:
    t = np.arange(steps) * DT
    q = np.stack([0.1 * np.sin(t), 0.2 * np.cos(t)], axis=1)
    qd = np.stack([0.1 * np.cos(t), -0.2 * np.sin(t)], axis=1)
    tau = 5.0 * q + 0.123456789012345
    meta = {"task": "two_joint", "method": "linn", "seed": 3, "config": {"lam": [5.0, 5.0], "robust": False}}
    with EpisodeRecorder(path, meta, flush_every=flush_every) as rec:
        for k in range(steps):
            rec.record("/joint_state", t[k], {"q": q[k], "qd": qd[k]})
            rec.record("/command", t[k], {"tau": tau[k]})
            rec.record("/adaptation", t[k], {"norm_H": float(k), "alpha": np.full(4, 0.25)})
        rec.record_columns("/simulation", t, {"q": q * 0.9, "qd": qd * 0.9})
    return {"t": t, "q": q, "qd": qd, "tau": tau}


def test_round_trip_values_and_timestamps(tmp_path: Path) -> None:
    path = tmp_path / "episode.mcap"
    ref = _write(path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["episode.mcap"]  # no temporary left
    ep = read_episode(path)
    assert ep.complete and ep.end is not None and ep.end["status"] == "complete"
    js = ep.channel("/joint_state")
    np.testing.assert_array_equal(js["q"], ref["q"])  # JSON keeps float64 exactly (repr round trip)
    np.testing.assert_array_equal(js["qd"], ref["qd"])
    np.testing.assert_allclose(js["t"], ref["t"], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(ep.channel("/command")["tau"], ref["tau"])
    ad = ep.channel("/adaptation")
    assert ad["norm_H"].shape == (300,) and ad["alpha"].shape == (300, 4)
    np.testing.assert_array_equal(ad["norm_H"], np.arange(300.0))
    sim = ep.channel("/simulation")
    np.testing.assert_array_equal(sim["t"], js["t"])
    np.testing.assert_array_equal(sim["qd"], ref["qd"] * 0.9)


def test_log_time_is_simulation_ns_and_schema_is_protobuf(tmp_path: Path) -> None:
    from mcap.reader import make_reader

    path = tmp_path / "episode.mcap"
    _write(path, steps=20)
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None
        schemas = {s.id: s for s in summary.schemas.values()}
        channels = {c.topic: c for c in summary.channels.values()}
        js = channels["/joint_state"]
        assert js.message_encoding == "protobuf"
        schema = schemas[js.schema_id]
        assert schema.encoding == "protobuf" and schema.name == "linn_bench.JointState"
        times = [(m.log_time, m.publish_time) for _, c, m in reader.iter_messages(topics=["/joint_state"])]
        sim = [m.log_time for _, c, m in reader.iter_messages(topics=["/simulation"])]
    assert times == [(int(round(k * DT * 1e9)),) * 2 for k in range(20)]
    assert sim == [int(round(k * DT * 1e9)) for k in range(20)]  # record_columns: one message per row too


def test_metadata_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "episode.mcap"
    _write(path, steps=5)
    meta = read_episode(path).metadata
    assert meta["task"] == "two_joint" and meta["method"] == "linn" and meta["seed"] == 3
    assert meta["config"] == {"lam": [5.0, 5.0], "robust": False}
    assert meta["versions"] == package_versions()
    assert set(package_versions()) >= {"python", "numpy", "torch", "mujoco", "dm-control", "mcap", "rerun-sdk"}


def test_truncated_copy_yields_complete_chunks_with_warning(tmp_path: Path) -> None:
    full = tmp_path / "episode.mcap"
    _write(full, steps=300, flush_every=30)  # 900 step messages in 30 chunks, then /simulation
    data = full.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 3])  # mid-chunk, long before the summary
    with pytest.warns(UserWarning, match=r"cut\.mcap.*recovered (\d+) messages"):
        ep = read_episode(cut)
    assert not ep.complete and ep.end is None
    assert ep.metadata["task"] == "two_joint"
    recovered = sum(len(ch["t"]) for ch in ep.channels.values())
    assert recovered > 0 and recovered % 30 == 0  # whole chunks only
    js = ep.channel("/joint_state")
    np.testing.assert_array_equal(js["q"], read_episode(full).channel("/joint_state")["q"][: len(js["t"])])


_KILLED_WRITER = """
import sys, time
import numpy as np
from pathlib import Path
from linn_bench.sim.recording import EpisodeRecorder
rec = EpisodeRecorder(Path(sys.argv[1]), {"task": "two_joint"}, flush_every=10)
for k in range(95):
    rec.record("/joint_state", k * 0.01, {"q": np.array([k, -k], float), "qd": np.zeros(2)})
print("ready", flush=True)
time.sleep(60)
"""


def test_killed_writer_leaves_readable_tmp_file(tmp_path: Path) -> None:
    path = tmp_path / "episode.mcap"
    proc = subprocess.Popen([sys.executable, "-c", _KILLED_WRITER, str(path)], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    temps = list(tmp_path.glob(".episode.mcap.*.tmp"))
    assert len(temps) == 1 and str(proc.pid) in temps[0].name and not path.exists()
    tmp = temps[0]
    assert find_episode(tmp_path) == tmp
    with pytest.warns(UserWarning, match="recovered 90 messages"):
        ep = read_episode(tmp)
    np.testing.assert_array_equal(ep.channel("/joint_state")["q"][:, 0], np.arange(90.0))


def test_exception_still_finishes_and_keeps_it_as_partial(tmp_path: Path) -> None:
    path = tmp_path / "episode.mcap"
    _write(path)
    before = path.read_bytes()
    with pytest.raises(RuntimeError):
        with EpisodeRecorder(path, {"task": "two_joint"}) as rec:
            rec.record("/joint_state", 0.0, {"q": [1.0, 2.0]})
            raise RuntimeError("plant diverged")
    assert path.read_bytes() == before  # the complete recording is not replaced by the cut-short one
    assert sorted(p.name for p in tmp_path.iterdir()) == ["episode.mcap", "episode.partial.mcap"]
    ep = read_episode(tmp_path / "episode.partial.mcap")
    assert ep.complete and ep.end is not None
    assert ep.end["status"] == "exception" and "plant diverged" in ep.end["error"]


def test_non_finite_values_read_back(tmp_path: Path) -> None:
    path = tmp_path / "episode.mcap"
    with EpisodeRecorder(path, {}) as rec:
        rec.record("/joint_state", 0.0, {"q": np.array([np.nan, 1.0]), "qd": np.inf})
    js = read_episode(path).channel("/joint_state")
    assert np.isnan(js["q"][0, 0]) and js["q"][0, 1] == 1.0 and js["qd"][0] == np.inf  # float64 bits, sign kept


def test_not_mcap_is_usage_error(tmp_path: Path) -> None:
    bogus = tmp_path / "episode.mcap"
    bogus.write_text("this is not an mcap file\n")
    with pytest.raises(UsageError, match="not an MCAP file"):
        read_episode(bogus)
    with pytest.raises(UsageError, match="no episode file"):
        read_episode(tmp_path / "missing.mcap")


def test_record_columns_rejects_mismatched_lengths(tmp_path: Path) -> None:
    with EpisodeRecorder(tmp_path / "e.mcap", {}) as rec:
        with pytest.raises(UsageError, match="first axis"):
            rec.record_columns("/simulation", np.arange(3.0), {"q": np.zeros((4, 2))})


def test_record_cost_is_small(tmp_path: Path) -> None:
    q = np.array([0.1, 0.2])
    with EpisodeRecorder(tmp_path / "e.mcap", {}) as rec:
        start = time.perf_counter()
        for k in range(2000):
            rec.record("/joint_state", k * DT, {"q": q, "qd": q})
        per_call = (time.perf_counter() - start) / 2000
    assert per_call < 200e-6  # measured ~8 µs here; a loose bound for a shared CI machine



def test_any_cut_point_reads_with_warning(tmp_path: Path) -> None:
    full = tmp_path / "episode.mcap"
    _write(full, steps=100, flush_every=25)
    data = full.read_bytes()
    total = sum(len(ch["t"]) for ch in read_episode(full).channels.values())
    previous = -1
    for cut in (40, len(data) // 10, len(data) // 2, len(data) - 200, len(data) - 5):
        part = tmp_path / f"cut{cut}.mcap"
        part.write_bytes(data[:cut])
        with pytest.warns(UserWarning, match="truncated"):
            ep = read_episode(part)
        recovered = sum(len(ch["t"]) for ch in ep.channels.values())
        assert previous <= recovered <= total
        previous = recovered
    assert previous == total  # a cut inside the summary loses no message
