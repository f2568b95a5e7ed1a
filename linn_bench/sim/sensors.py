"""What the controller reads of the arm (``sensor.*``, issue 24): the measured joint state.

At control step ``k`` the source is the true state (``qpos``, ``qvel``), or with ``sensor.delay_steps``
the state that many physics steps ago (MuJoCo's delayed joint sensors, :mod:`tasks.plant`). Then:

1. ``q_m = Q(q + n_q)``: Gaussian noise of std. dev. ``noise_q`` per joint, then the encoder,
   ``Q(x) = r · round(x / r)`` with the resolution ``r = resolution_q`` (a joint with ``r = 0`` is
   read exactly); the measured q is always a whole number of counts;
2. ``q̇_m``: the physics' q̇ plus Gaussian noise of std. dev. ``noise_qd``
   (``qd_from = "physics"``), or the backward difference ``(q_m[k] − q_m[k−1]) / T`` of the measured q
   at the control period ``T`` (``qd_from = "difference"``; 0 at the first step, which has no earlier
   sample);
3. with ``qd_filter_s = τ > 0``, a first-order low-pass filter on ``q̇_m``:
   ``y[k] = y[k−1] + α (q̇_m[k] − y[k−1])``, ``α = T / (τ + T)`` (backward Euler of ``τ ẏ + y = u``),
   from ``y[−1] = 0``.

The noise is drawn up front from the run's seed (one stream for q, one for q̇), so the same seed gives
the same noise, and another seed other noise.
"""

from __future__ import annotations

import numpy as np

#: The random stream of the sensor noise (beside the run's seed): q uses (seed, 1, 0), q̇ (seed, 1, 1).
SENSOR_STREAM = 1
#: Sensor keys that change what the controller reads (``saturation_told`` does not).
MEASURING_KEYS = ("noise_q", "noise_qd", "resolution_q", "qd_from", "qd_filter_s", "delay_steps")


def measures(options: dict) -> bool:
    """True when ``options`` (a full ``sensor`` section) make the measured state differ from the true one."""
    return (any(np.any(np.asarray(options[k]) != 0) for k in ("noise_q", "noise_qd", "resolution_q"))
            or options["qd_from"] != "physics" or options["qd_filter_s"] != 0 or options["delay_steps"] != 0)


def noise(seed: int, part: int, rows: int, std: np.ndarray) -> np.ndarray | None:
    """Gaussian noise of std. dev. ``std`` (per joint), ``rows`` rows, from stream ``(seed, SENSOR_STREAM, part)``;
    None when ``std`` is zero everywhere."""
    std = np.asarray(std, dtype=float)
    if not np.any(std):
        return None
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), SENSOR_STREAM, part]))
    return rng.standard_normal((rows, std.size)) * std


class Sensor:
    """The measured state of each control step, written row by row by :meth:`measure`.

    Args:
        options: the full ``sensor`` section (:func:`linn_bench.sim.plant_options.sensor_options`).
        rows: rows to hold (the control steps plus the final state).
        period: the control period ``T`` (s).
        seed: the run's seed.
        q_source, qd_source: arrays that hold the state to read at each step (views of ``qpos`` and
            ``qvel``, or of ``sensordata``).

    Attributes:
        q, qd: (rows, n) the measured state; NaN where not measured yet.
    """

    def __init__(self, options: dict, rows: int, period: float, seed: int, q_source: np.ndarray,
                 qd_source: np.ndarray):
        n = q_source.size
        self.q_source, self.qd_source = q_source, qd_source
        self.q, self.qd = np.full((rows, n), np.nan), np.full((rows, n), np.nan)
        self.noise_q = noise(seed, 0, rows, options["noise_q"])
        self.difference = options["qd_from"] == "difference"
        self.noise_qd = None if self.difference else noise(seed, 1, rows, options["noise_qd"])
        resolution = np.asarray(options["resolution_q"], dtype=float)
        self.quantised = resolution > 0
        self.resolution = np.where(self.quantised, resolution, 1.0) if self.quantised.any() else None
        tau = float(options["qd_filter_s"])
        self.alpha = period / (tau + period) if tau > 0 else None
        self.period = float(period)
        self.filtered = np.zeros(n)
        self.previous: np.ndarray | None = None

    def encoder(self, q: np.ndarray) -> np.ndarray:
        """``q`` as the encoders read it: whole counts of the resolution (joints without one: as is)."""
        if self.resolution is None:
            return q
        counts = np.round(q / self.resolution) * self.resolution
        return np.where(self.quantised, counts, q)

    def measure(self, k: int) -> None:
        """Read the sources into row ``k`` of :attr:`q` and :attr:`qd`."""
        q = self.q_source + self.noise_q[k] if self.noise_q is not None else self.q_source.copy()
        q = self.encoder(q)
        self.q[k] = q
        if self.difference:
            qd = np.zeros_like(q) if self.previous is None else (q - self.previous) / self.period
            self.previous = q
        else:
            qd = self.qd_source + self.noise_qd[k] if self.noise_qd is not None else self.qd_source.copy()
        if self.alpha is not None:
            self.filtered += self.alpha * (qd - self.filtered)
            qd = self.filtered
        self.qd[k] = qd
