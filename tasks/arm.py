"""The arm object: everything that is specific to one arm, in one place.

Each arm module of this package (``tasks/two_joint.py``, ``tasks/panda.py``, ...) builds one
:class:`Arm` and exposes it as ``ARM``; the pipeline (configuration, data presets, collection,
metrics, features, the CLI) asks the arm instead of testing its name. Adding an arm is adding one
module and its MJCF, and naming the module in ``tasks/__init__.py``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import mujoco
import numpy as np
from dm_control.utils import containers

import tasks.common as common
from linn_bench.core.assets import mjcf_path

#: Feature sets of LINN that are defined joint by joint (any serial arm).
GENERIC_FEATURE_SETS = ("eq21", "augmented")
#: The largest |q̇| (rad/s) a run may start with on an arm whose data preset sets no ``qd_bound``:
#: 3-7 times the rated joint speeds of the Menagerie arms (UR5e 3.14, Panda 2.2-2.6, iiwa14 1.5-3.1
#: rad/s); the MJCFs carry no velocity limits. An arm whose default preset has a ``qd_bound`` (the
#: restart bound of its data, two_joint's 15 rad/s) uses that.
DEFAULT_QD_LIMIT = 10.0


@dataclasses.dataclass(frozen=True)
class Preset:
    """A data preset of an arm: its default data configuration and how it is run and split.

    Attributes:
        defaults: the default ``data`` section (its keys are the keys a user may set).
        planner: the episode planner of :data:`linn_bench.data.presets.PLANNERS` that runs it
            (``"prbs"``: open-loop PRBS torques with restarts; ``"workspace"``: PD to random set
            points plus PRBS dither; ``"tracking"``: PD tracking of one sinusoid per period).
        split: ``"n_train"`` (the first ``n_train`` samples train) or ``"test_periods"`` (the
            trajectories of ``test_periods`` are the test part).
    """

    defaults: Mapping[str, Any]
    planner: str
    split: str = "n_train"

    def __post_init__(self) -> None:
        if self.split not in ("n_train", "test_periods"):
            raise ValueError(f"unknown split rule {self.split!r}")


@dataclasses.dataclass(frozen=True)
class Arm:
    """One arm of the benchmark.

    Attributes:
        name: the task name on the command line (``linn-bench run <name> ...``).
        n_joints: number of hinge joints (= actuators).
        mjcf: name of its MJCF under ``assets/mjcf`` (without ``.xml``).
        q0: initial joint angles of the ``track`` task (rad).
        reference: the default ``track`` reference, :class:`tasks.common.SinusoidReference` keywords.
        excite_q0: initial joint angles of the ``excite`` task.
        presets: the data presets by name; ``default_preset`` is the one a run uses unless told.
        feature_sets: the LINN feature maps allowed on this arm (:mod:`linn_bench.models.features`).
        closed_form: closed-form reference dynamics (:class:`tasks.closed_form.ClosedForm`) or
            None (MuJoCo's are used then).
        metric_truth: what the identification metrics compare with: ``"closed_form"`` or
            ``"mujoco"`` (MuJoCo's ``mj_fullM`` / ``qfrc_bias``).
        control: controller defaults ``{"default": {...}, "<method>": {...}}`` for an arm the paper
            gives no gains for; None: the arm's tables in ``hyperparams/control.toml``.
        hyperparams_from: the arm whose tables of a method's TOML apply where this arm's own are
            missing (this arm's own tables are merged over them key by key); None: own tables only.
    """

    name: str
    n_joints: int
    mjcf: str
    q0: tuple[float, ...]
    reference: Mapping[str, Any]
    excite_q0: tuple[float, ...]
    presets: Mapping[str, Preset]
    default_preset: str = "paper"
    feature_sets: tuple[str, ...] = GENERIC_FEATURE_SETS
    closed_form: Any = None
    metric_truth: str = "mujoco"
    control: Mapping[str, Mapping[str, Any]] | None = None
    hyperparams_from: str | None = None

    def __post_init__(self) -> None:
        for name, value in (("q0", self.q0), ("excite_q0", self.excite_q0)):
            if len(value) != self.n_joints:
                raise ValueError(f"{self.name}: {name} has {len(value)} entries for {self.n_joints} joints")
        if self.default_preset not in self.presets:
            raise ValueError(f"{self.name}: default preset {self.default_preset!r} is not one of its presets")
        if self.metric_truth not in ("closed_form", "mujoco") or (
                self.metric_truth == "closed_form" and self.closed_form is None):
            raise ValueError(f"{self.name}: metric_truth {self.metric_truth!r} needs a closed form")

    def xml_path(self):
        """Path of the arm's MJCF."""
        return mjcf_path(self.mjcf)

    def joint_ranges(self) -> tuple[tuple[float, float] | None, ...]:
        """Each joint's ``(low, high)`` range in rad from the MJCF (MuJoCo's ``jnt_range`` where
        ``jnt_limited``), None for a joint without limits; in the order of ``q``. Read once per arm."""
        if self.name not in _JOINT_RANGES:
            lo, hi = common.joint_limits(mujoco.MjModel.from_xml_path(str(self.xml_path())))
            _JOINT_RANGES[self.name] = tuple((float(a), float(b)) if np.isfinite(a) else None
                                             for a, b in zip(lo[:self.n_joints], hi[:self.n_joints]))
        return _JOINT_RANGES[self.name]

    def qd_limit(self) -> float:
        """The largest |q̇| (rad/s) a run may start with: the default preset's ``qd_bound`` if it has
        one, else :data:`DEFAULT_QD_LIMIT`."""
        bound = self.presets[self.default_preset].defaults.get("qd_bound")
        return float(bound) if bound is not None else DEFAULT_QD_LIMIT

    def reference_dynamics(self):
        """The arm's true dynamics (``H``, ``dH``, ``C``, ``G``, ``friction`` on batches of states):
        its closed form where it has one, else MuJoCo's (:class:`MujocoDynamics`)."""
        if self.closed_form is not None:
            return self.closed_form
        return _mujoco_dynamics(self)

    def suite(self) -> containers.TaggedTasks:
        """The dm-control tasks of the arm: ``track`` (tag ``benchmarking``) and ``excite`` (``data``)."""
        arm = self
        zeros = (0.0,) * self.n_joints
        suite = containers.TaggedTasks()

        @suite.add("benchmarking")
        def track(reference: dict | None = None, q0=arm.q0, qd0=zeros, perturbation=None,
                  duration: float | None = common.DEFAULT_DURATION, random=None,
                  control_period: float = common.DEFAULT_CONTROL_PERIOD, sensor_delay_steps: int = 0):
            """Track the arm's default reference (or an overridden one) from ``q0``; ``sensor_delay_steps``
            adds delayed joint sensors (:func:`tasks.plant.compile_model`)."""
            return common.track_environment(arm.xml_path(), arm.n_joints, dict(arm.reference), reference, q0, qd0,
                                            perturbation, duration, random, control_period, sensor_delay_steps)

        @suite.add("data")
        def excite(q0=arm.excite_q0, qd0=zeros, perturbation=None, qd_bound: float | None = None,
                   duration: float | None = None, random=None, control_period: float = common.DATA_PERIOD):
            """Open-loop torque excitation, restarting the arm (inside its joint limits, if it has
            them) when |qd| passes ``qd_bound``."""
            return common.excite_environment(arm.xml_path(), arm.n_joints, q0, qd0, perturbation, qd_bound,
                                             duration, random, control_period)

        return suite


_MUJOCO_DYNAMICS: dict[str, "MujocoDynamics"] = {}
_JOINT_RANGES: dict[str, tuple[tuple[float, float] | None, ...]] = {}


def _mujoco_dynamics(arm: "Arm") -> "MujocoDynamics":
    if arm.name not in _MUJOCO_DYNAMICS:
        _MUJOCO_DYNAMICS[arm.name] = MujocoDynamics(arm)
    return _MUJOCO_DYNAMICS[arm.name]


class MujocoDynamics:
    """An arm's true dynamics from MuJoCo, with the interface of :class:`tasks.closed_form.ClosedForm`.

    ``H`` is ``mj_fullM`` (armature included), ``G`` the bias force at ``qd = 0``, ``C`` the Coriolis
    matrix (Christoffel form) from pinocchio on the same MJCF, friction MuJoCo's ``frictionloss``
    times ``sgn(qd)``. Loops over the batch: for tests, metrics and references, not for speed.
    """

    def __init__(self, arm: Arm):
        self.arm = arm
        self.physics = common.make_physics(arm.xml_path(), common.PlantPerturbation())
        self._pin = None

    def _each(self, fn, *arrays: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
        arrays = [np.asarray(a, dtype=float) for a in arrays]
        lead = arrays[0].shape[:-1]
        flat = [a.reshape(-1, a.shape[-1]) for a in arrays]
        out = np.empty((len(flat[0]),) + shape)
        for i in range(len(flat[0])):
            out[i] = fn(*(a[i] for a in flat))
        return out.reshape(lead + shape)

    def _state(self, q: np.ndarray, qd: np.ndarray) -> None:
        self.physics.set_state_qqd(q, qd)

    def H(self, q: np.ndarray) -> np.ndarray:
        n = self.arm.n_joints

        def one(qi):
            self._state(qi, np.zeros(n))
            return self.physics.mass_matrix()

        return self._each(one, q, shape=(n, n))

    def G(self, q: np.ndarray) -> np.ndarray:
        n = self.arm.n_joints

        def one(qi):
            self._state(qi, np.zeros(n))
            return self.physics.bias()

        return self._each(one, q, shape=(n,))

    def C(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        n = self.arm.n_joints
        if self._pin is None:
            import pinocchio as pin

            model = pin.buildModelFromMJCF(str(self.arm.xml_path()))
            self._pin = (pin, model, model.createData())
        pin, model, data = self._pin
        return self._each(lambda qi, vi: pin.computeCoriolisMatrix(model, data, qi, vi).copy(), q, qd, shape=(n, n))

    def dH(self, q: np.ndarray) -> np.ndarray:
        raise NotImplementedError(f"{self.arm.name} has no closed-form dH/dq")

    def friction(self, qd: np.ndarray) -> np.ndarray:
        return self.physics.frictionloss() * np.sign(qd)


def sinusoid_reference(home: tuple[float, ...], amplitude: list[float], periods: list[float]) -> dict:
    """A ``track`` reference: one sinusoid per joint about ``home``, phase 0 (``q_ref(0) = home``)."""
    return {"offset": list(home), "amplitude": list(amplitude),
            "omega": list(2 * np.pi / np.asarray(periods, dtype=float)), "phase": 0.0}


def tracking_preset(home: tuple[float, ...], amplitude: list[float], kp: list[float], kd: list[float],
                    dither: list[float]) -> dict[str, Preset]:
    """The data preset of an arm with joint limits: PD tracking about ``home`` (the three_joint design).

    Five closed-loop trajectories ``home - amplitude cos(2 pi t / T)`` (T = 5, 7, 10, 13, 15 s; every
    joint at once) under PD on the error plus the gravity of a nominal model with every mass × 0.8 and
    a PRBS dither of ``dither`` N m per joint; a sixth, T = 12 s, is the test part. With the track
    reference's amplitudes the arm stays inside its joint limits (``tests/test_arms.py``). ``kd`` is
    chosen as ``kv`` of :func:`smc_gains` (``max eig(dt H⁻¹ K_d) <= 0.5``), ``kp = 10 kd``.
    """
    return {"paper": Preset(planner="tracking", split="test_periods", defaults={
        "preset": "paper",
        "periods": [5.0, 7.0, 10.0, 13.0, 15.0],
        "offset_deg": [round(float(v), 6) for v in np.rad2deg(home)],
        "amplitude_deg": [round(float(v), 6) for v in np.rad2deg(amplitude)],
        "test_periods": [12.0],
        "kp": list(kp),
        "kd": list(kd),
        "nominal_mass_scale": 0.8,
        "dither_amplitude": list(dither),
        "bit_period": 0.05,
        "noise_std_q": 0.0,
        "noise_std_qd": 0.0,
    })}


def smc_gains(kv: list[float], mlp_period: float = 0.001) -> dict[str, dict[str, Any]]:
    """Controller defaults of an arm the paper gives no gains for (``control.toml``'s keys).

    ``kv``: the feedback gain per joint, at most 20–30 N m s/rad, lowered joint by joint until the
    sampled loop's ``max eig(dt H(q)⁻¹ K_v) <= 0.5`` at 151 states of the track reference's range
    (10 ms; the coupled vertical axes and the light wrists set it); Λ = 5 /s; the adaptation settings are two_joint's (E1). ``linn-mlp`` runs at 1 ms, as on two_joint
    (its explicit-Euler update law on 64 tanh units is unstable at 10 ms).
    """
    n = len(kv)
    return {
        "default": {"period": 0.01, "Lambda": [5.0] * n, "Kv": list(kv), "robust": False, "eps_N": [0.0] * n,
                    "gamma": 0.05, "f": 1.0, "kappa": 0.1, "leak": "zero", "normalize_mu": 0.0, "init_from": ""},
        "linn-mlp": {"period": mlp_period},
    }
