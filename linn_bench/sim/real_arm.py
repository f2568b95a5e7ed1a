"""A real arm's sensors, actuators and disturbances in one tracking episode (issue 24): the pieces the
loop of :func:`linn_bench.sim.runner.run_tracking` calls.

* the environment, built with MuJoCo's native actuator delay and delayed joint sensors
  (:mod:`tasks.plant`);
* the measured state the controller reads (:class:`linn_bench.sim.sensors.Sensor`), while the log's
  ``q``, ``qd``, ``e`` and ``s`` stay the true ones (the metrics are computed on them) and the
  controller's own ``e``, ``s`` go to ``e_meas``, ``s_meas``;
* the external torque of every physics step (:mod:`linn_bench.sim.disturbances`);
* the payload step, at a control step's boundary;
* whether the controller is told that the actuators' limits cut its command (then its update law
  pauses for that step: conditional integration).

With none of them set, none of this runs and the episode is the one it always was, bit for bit.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

import tasks
from linn_bench.sim import disturbances, plant_options, sensors
from linn_bench.sim.actuation import ActuatorLimits
from tasks import plant as plant_module


class RealArm:
    """The options of one episode (``cfg``'s ``sensor`` and ``plant`` sections) and what they need.

    Args:
        domain: the arm.
        cfg: the run's resolved configuration.
        seed: the run's seed (noise of the sensors and of a ``noise`` disturbance).
    """

    def __init__(self, domain: str, cfg: dict, seed: int):
        self.domain, self.seed = domain, int(seed)
        self.n = len(cfg["initial"]["q"])
        self.options = plant_options.sensor_options(cfg, self.n)
        self.plant = plant_options.perturbation(cfg)
        self.measures = sensors.measures(self.options)
        self.period = float(cfg["control"]["period"])
        self.Lambda = np.asarray(cfg["control"].get("Lambda", np.nan), dtype=float)
        self.sensor: sensors.Sensor | None = None
        self.payload_at: int | None = None
        self.change_payload: Callable[[], None] | None = None

    @property
    def actuator_delay_steps(self) -> int:
        """Physics steps between a command and its torque."""
        return int(self.plant.actuator_delay_steps)

    def load(self, cfg: dict, duration: float):
        """The ``track`` environment of the run, with the delays compiled in."""
        return tasks.load(self.domain, "track", seed=self.seed, reference=cfg["reference"], q0=cfg["initial"]["q"],
                          qd0=cfg["initial"]["qd"], perturbation=self.plant, duration=duration,
                          control_period=self.period, sensor_delay_steps=int(self.options["delay_steps"]))

    def start(self, env, log, Q: np.ndarray, QD: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """After ``env.reset()``: fill the sensors' history, take the first measurement, prepare the
        payload step and the log's arrays; the arrays the controller reads, ``(n_steps + 1, n)`` each."""
        physics = env.physics
        data = physics.data.ptr
        if self.options["delay_steps"]:
            plant_module.fill_sensor_history(physics)
        n_steps = len(log.t)
        log.payload_kg = np.full(n_steps, float(self.plant.payload_kg))
        if self.plant.has_payload_step:
            self.payload_at = int(round(self.plant.payload_step_s / self.period))
            static = tasks.PlantPerturbation(payload_kg=self.plant.payload_kg + self.plant.payload_step_kg,
                                             mass_scale=self.plant.mass_scale, friction_scale=self.plant.friction_scale)
            after = tasks.common.make_physics(tasks.get_arm(self.domain).xml_path(), static)
            self.change_payload = plant_module.payload_step(physics, after)
            log.payload_kg[self.payload_at:] = static.payload_kg
        if not self.measures:
            log.q_meas, log.qd_meas, log.e_meas, log.s_meas = log.q, log.qd, log.e, log.s
            return Q, QD
        n = self.n
        delayed = bool(self.options["delay_steps"])
        source = (data.sensordata[:n], data.sensordata[n:2 * n]) if delayed else (data.qpos, data.qvel)
        self.sensor = sensors.Sensor(self.options, len(Q), self.period, self.seed, *source)
        self.sensor.measure(0)
        log.q_meas, log.qd_meas = self.sensor.q[:-1], self.sensor.qd[:-1]
        log.e_meas, log.s_meas = np.full_like(log.e, np.nan), np.full_like(log.s, np.nan)
        return self.sensor.q, self.sensor.qd

    def measure(self) -> Callable[[int], None] | None:
        """The sensor's ``measure(k)``, or None when the controller reads the true state."""
        return None if self.sensor is None else self.sensor.measure

    def disturbance(self, env, log) -> np.ndarray | None:
        """The external torque of every physics step (None without one); its mean per control step goes to
        ``log.disturbance``."""
        n_steps = len(log.t)
        n_sub = tasks.control_substeps(self.period, float(env.physics.model.opt.timestep))
        torques = disturbances.disturbance_torques(self.plant, self.n, n_steps * n_sub,
                                                   float(env.physics.model.opt.timestep), self.seed)
        log.disturbance = disturbances.per_control_step(torques, n_steps, n_sub, self.n)
        return torques

    def told(self, env) -> Callable[[np.ndarray], bool] | None:
        """``saturated(tau)``: whether the actuators' control range cuts the command, for a controller
        that is told (``sensor.saturation_told``); None when it is not."""
        if not self.options["saturation_told"]:
            return None
        model = env.physics.model.ptr
        limits = ActuatorLimits.of(model)
        if limits is not None:
            lo, hi = limits.ctrl_lo, limits.ctrl_hi
        else:
            limited = model.actuator_ctrllimited.astype(bool)
            lo = np.where(limited, model.actuator_ctrlrange[:, 0], -np.inf)
            hi = np.where(limited, model.actuator_ctrlrange[:, 1], np.inf)

        def saturated(tau: np.ndarray) -> bool:
            return bool(np.any((tau < lo) | (tau > hi)))

        return saturated

    def true_rows(self, log, a: int, b: int) -> None:
        """The true ``e``, ``s`` of rows ``a:b`` (from the true state), when the controller read a measured one."""
        if self.sensor is None:
            return
        e = log.q_ref[a:b] - log.q[a:b]
        log.e[a:b] = e
        log.s[a:b] = (log.qd_ref[a:b] - log.qd[a:b]) + self.Lambda * e
