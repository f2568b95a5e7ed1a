"""Probes of a tracking episode: the work beside the control loop, vectorised over each simulated second.

The runner (:func:`linn_bench.sim.runner.run_tracking`) calls ``probe.chunk(log, a, b)`` when the rows
``a:b`` of its arrays are complete, in the order the probes are given; a probe with a ``step(k)``
method is also called at every step, between the controller's ``compute`` and ``adapt``.

* :class:`PlantTruth` — the true plant's ``p`` at the controller's ``ς1, ς2`` (the mismatch
  ``ε = p − p̂``) and the Lyapunov value ``½ sᵀ H s``, from MuJoCo;
* :class:`ModelProbe` — the weights of every step (one copy of the flat weights per step), from which
  the weight norms and the model's one-step RK4 prediction with the weights of that moment follow;
* :class:`RecordingProbe` — one MCAP message per control step on every channel of
  :data:`TRACKING_CHANNELS` (and ``/adaptation``), written a simulated second at a time and then
  flushed as a chunk, so that a killed run leaves all but at most the last second readable.
  ``/command`` holds the commanded torque ``tau``, the applied one ``tau_applied`` and the
  saturation mark ``saturated`` (1.0 where a limit changed the command); a diverged episode's
  ``"end"`` record also gets ``diverged_at_s`` and ``diverge_reason``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from linn_bench.control.plant import MujocoPlantModel
from linn_bench.metrics.episode import simulation_torque
from linn_bench.metrics.simulation import simulate_batch
from linn_bench.models.base import AdaptiveControlModel


class PlantTruth:
    """``p`` and the Lyapunov value from the true plant (perturbations included)."""

    def begin(self, env, log, controller) -> None:
        self.plant = MujocoPlantModel(env.physics.model.ptr)
        self.Lambda = np.asarray(controller.Lambda, dtype=float)

    def chunk(self, log, a: int, b: int) -> None:
        q, qd = log.q[a:b], log.qd[a:b]
        e, de = log.q_ref[a:b] - q, log.qd_ref[a:b] - qd
        s1 = log.qdd_ref[a:b] + self.Lambda * de
        s2 = log.qd_ref[a:b] + self.Lambda * e
        p, H = self.plant.torque_batch(q, qd, s1, s2)
        s = log.s[a:b]
        log.p[a:b] = p
        log.lyapunov[a:b] = 0.5 * np.einsum("ti,tij,tj->t", s, H, s)


class ModelProbe:
    """Weight norms and the one-step prediction of ``predictor`` (both optional).

    For the adapted model, the prediction of step ``k`` uses the weights of step ``k`` (before that
    step's update) and the norms of step ``k`` are those after it, as when they were computed in the loop.
    """

    def __init__(self, predictor=None) -> None:
        self.predictor = predictor

    def begin(self, env, log, controller) -> None:
        model = getattr(controller, "model", None)
        self.adapted = model if isinstance(model, AdaptiveControlModel) and getattr(controller, "adaptive", False) \
            else None
        self.norm_model = model if isinstance(model, AdaptiveControlModel) else None
        self.period = log.period
        self.offset = 0
        if self.adapted is not None:
            per_chunk = max(1, int(round(1.0 / log.period)))
            self.theta = self.adapted.theta
            self.history = np.empty((per_chunk + 1, self.theta.size))
            self.step = self._step
        if self.norm_model is not None:
            names = [f"norm_{k}" for k in self.norm_model.weights]
            log.weight_norms = {k: np.full(len(log.t), np.nan) for k in names}
            if self.norm_model.convex:
                log.weight_norms["alpha"] = np.full((len(log.t), self.norm_model.weights["w_H"].size), np.nan)

    def _step(self, k: int) -> None:
        self.history[k - self.offset] = self.theta

    def chunk(self, log, a: int, b: int) -> None:
        model = self.norm_model
        if self.adapted is not None:
            before = self.history[:b - a]
            after = np.concatenate([self.history[1:b - a], self.theta[None, :]])
        elif model is not None:
            before = None
            after = np.broadcast_to(model.theta, (b - a, model.theta.size))
        if model is not None:
            for key, part in model.weight_views(after).items():
                flat = part.reshape(b - a, -1)
                log.weight_norms[f"norm_{key}"][a:b] = np.sqrt(np.einsum("ij,ij->i", flat, flat))
            if model.convex:
                w = model.weight_views(after)["w_H"]
                z = np.exp(w - w.max(axis=1, keepdims=True))
                log.weight_norms["alpha"][a:b] = z / z.sum(axis=1, keepdims=True)
        if self.predictor is not None:
            theta = before if self.predictor is self.adapted else None
            tau = simulation_torque(log)[a:b]
            q, qd, _ = simulate_batch(self.predictor, log.q[a:b], log.qd[a:b], tau[:, None, :], self.period,
                                      substeps=1, theta=theta)
            log.q_pred[a:b], log.qd_pred[a:b] = q[:, 0], qd[:, 0]
        self.offset = b


def _eps(log, a: int, b: int) -> np.ndarray:
    return log.p[a:b] - log.p_hat[a:b]


def _always(log) -> bool:
    return True


def _measuring(log) -> bool:
    """The controller read a measured state (a real arm's sensors, issue 24), not the true one."""
    measured = getattr(log, "q_meas", None)
    return measured is not None and not np.may_share_memory(measured, log.q)


def _disturbed(log) -> bool:
    """An external torque acts on the arm, or its payload changes, at some step of the episode."""
    torque, payload = getattr(log, "disturbance", None), getattr(log, "payload_kg", None)
    return bool((torque is not None and np.any(torque)) or (payload is not None and np.size(payload)
                                                             and np.ptp(payload) > 0))


Source = str | Callable[[Any, int, int], np.ndarray]
#: The recorded channels of a tracking episode, one message per control step: (topic, its fields, when),
#: each field (name, source), a source being a :class:`~linn_bench.sim.runner.TrackingLog` attribute
#: (rows ``a:b`` are written) or a function of ``(log, a, b)``; ``when(log)`` says whether the episode
#: records the channel (decided from arrays that hold every step from the start). A field whose
#: attribute the log does not have, or holds None, is left out, and a channel with no field left. To
#: record a new array of the log, add it here (and, for the replay and plots, to their series tables).
TRACKING_CHANNELS: tuple[tuple[str, tuple[tuple[str, Source], ...], Callable[[Any], bool]], ...] = (
    ("/joint_state", (("q", "q"), ("qd", "qd")), _always),
    ("/reference", (("q", "q_ref"), ("qd", "qd_ref"), ("qdd", "qdd_ref")), _always),
    ("/command", (("tau", "tau"), ("tau_applied", "tau_applied"), ("saturated", "saturated")), _always),
    ("/sliding", (("e", "e"), ("s", "s")), _always),
    ("/model", (("p_hat", "p_hat"), ("p", "p"), ("eps", _eps)), _always),
    # a real arm (issue 24): what the controller read and computed from it, and what acted on the arm
    ("/measured", (("q", "q_meas"), ("qd", "qd_meas"), ("e", "e_meas"), ("s", "s_meas")), _measuring),
    ("/disturbance", (("tau", "disturbance"), ("payload_kg", "payload_kg")), _disturbed),
)


def channel_rows(log, a: int, b: int) -> list[tuple[str, dict[str, Any]]]:
    """The rows ``a:b`` of the channels of :data:`TRACKING_CHANNELS` that the episode records, and
    ``/adaptation`` (the weight norms)."""
    out: list[tuple[str, dict[str, Any]]] = []
    for topic, fields, when in TRACKING_CHANNELS:
        if not when(log):
            continue
        payload: dict[str, Any] = {}
        for name, source in fields:
            if callable(source):
                payload[name] = source(log, a, b)
            elif getattr(log, source, None) is not None:
                payload[name] = getattr(log, source)[a:b]
        if payload:
            out.append((topic, payload))
    if log.weight_norms:
        out.append(("/adaptation", {k: v[a:b] for k, v in log.weight_norms.items()}))
    return out


class RecordingProbe:
    """Writes the rows of every simulated second, one message per row and channel, then flushes."""

    def __init__(self, recorder) -> None:
        self.recorder = recorder

    def begin(self, env, log, controller) -> None:
        if hasattr(self.recorder, "use_model"):  # joint names and link frames of the simulated plant
            self.recorder.use_model(env.physics.model.ptr)

    def chunk(self, log, a: int, b: int) -> None:
        rec, t = self.recorder, log.t[a:b]
        rows = dict(channel_rows(log, a, b))
        if hasattr(rec, "record_rows"):
            rec.record_rows(t, rows)
        else:  # a recorder of its own with one topic at a time
            for topic, payload in rows.items():
                rec.record_batch(topic, t, payload)
        if log.status != "ok" and hasattr(rec, "note_end"):  # the last rows: say where the episode diverged
            rec.note_end(diverged_at_s=log.diverged_at_s, diverge_reason=log.reason)
        rec.flush()


def default_probes(controller, recorder=None, predictor=None) -> list:
    """Truth, model (norms and, with ``predictor``, one-step predictions) and, with ``recorder``, recording."""
    probes: list = [PlantTruth(), ModelProbe(predictor)]
    if recorder is not None:
        probes.append(RecordingProbe(recorder))
    return probes
