"""The torque the arm got: MuJoCo's actuator limits applied to the controller's command (issue 21).

The controller's torque goes into ``mjData.ctrl``; what reaches the joints is ``mjData.qfrc_actuator``,
after MuJoCo's actuation stage (``mj_fwdActuation``):

1. ``ctrl`` is clamped to ``actuator_ctrlrange`` when the actuator is ``ctrllimited`` (and
   ``mjDSBL_CLAMPCTRL`` is off);
2. the actuator force is ``gainprm[0] * ctrl`` (a motor: fixed gain, no bias, no activation
   dynamics), clamped to ``actuator_forcerange`` when ``forcelimited``;
3. the joint force is ``gear[0] * force`` (a joint transmission on a hinge or slide joint), clamped to
   the joint's ``actfrcrange`` when ``actfrclimited``.

The arms' MJCF (``assets/mjcf/*.xml``) declare motors with ``gear="1"`` and a ``ctrlrange`` (made
``ctrllimited`` by ``autolimits``), no ``forcerange``: the applied torque is ``clip(tau, lo, hi)``.
:class:`ActuatorLimits` computes those three steps with NumPy for a whole block of steps at once,
bit for bit what MuJoCo writes to ``qfrc_actuator`` (one multiplication by a gain of 1 is exact; the
tests check it against MuJoCo on saturating steps). A model whose actuation is not of that form
(tendons, activation dynamics, affine gains or biases, gravity compensation through actuators,
disabled actuator groups) gets ``None`` from :meth:`ActuatorLimits.of`; the runner then reads
``qfrc_actuator`` after every step instead.

A step is *saturated* on a joint when one of the clamps changed the value on that joint's actuator.

Recordings keep the command, the applied torque and the mark on ``/command``; :func:`command_torque`
reads them back, from older recordings too.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from linn_bench.core.errors import UsageError
from linn_bench.sim.recording import Episode

_DSBL_CLAMPCTRL = int(mujoco.mjtDisableBit.mjDSBL_CLAMPCTRL)
_DSBL_ACTUATION = int(mujoco.mjtDisableBit.mjDSBL_ACTUATION)
_TRN_JOINT = int(mujoco.mjtTrn.mjTRN_JOINT)
_DYN_NONE = int(mujoco.mjtDyn.mjDYN_NONE)
_GAIN_FIXED = int(mujoco.mjtGain.mjGAIN_FIXED)
_BIAS_NONE = int(mujoco.mjtBias.mjBIAS_NONE)
_ONE_DOF_JOINTS = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))


@dataclasses.dataclass(frozen=True)
class ActuatorLimits:
    """Per-joint clamps of a model whose actuator ``i`` is a motor on joint ``i`` (one dof each).

    Every array has one entry per joint; a clamp that does not apply is ``-inf, inf``.
    """

    ctrl_lo: np.ndarray
    ctrl_hi: np.ndarray
    gain: np.ndarray
    force_lo: np.ndarray
    force_hi: np.ndarray
    gear: np.ndarray
    joint_lo: np.ndarray
    joint_hi: np.ndarray

    def __post_init__(self) -> None:
        # gains and gears of 1, no force or joint range: the applied torque is the clamped control
        unit = bool(np.all(self.gain == 1.0) and np.all(self.gear == 1.0)
                    and np.all(np.isinf([self.force_lo, self.force_hi, self.joint_lo, self.joint_hi])))
        object.__setattr__(self, "_unit_motors", unit)

    @classmethod
    def of(cls, model: mujoco.MjModel) -> ActuatorLimits | None:
        """The clamps of ``model`` (a raw ``mujoco.MjModel``), or None when its actuation is not that simple."""
        n = model.nu
        if n == 0 or n != model.njnt or n != model.nv or model.na or model.opt.disableflags & _DSBL_ACTUATION:
            return None
        if getattr(model.opt, "disableactuator", 0):
            return None
        joints = model.actuator_trnid[:, 0]
        if (np.any(model.actuator_trntype != _TRN_JOINT) or not np.array_equal(joints, np.arange(n))
                or not np.array_equal(model.jnt_dofadr, np.arange(n))
                or not np.all(np.isin(model.jnt_type, _ONE_DOF_JOINTS))
                or np.any(model.actuator_dyntype != _DYN_NONE) or np.any(model.actuator_gaintype != _GAIN_FIXED)
                or np.any(model.actuator_biastype != _BIAS_NONE) or np.any(model.jnt_actgravcomp)):
            return None
        inf = np.full(n, np.inf)
        clamp = not model.opt.disableflags & _DSBL_CLAMPCTRL
        ctrl = model.actuator_ctrllimited.astype(bool) & clamp
        force = model.actuator_forcelimited.astype(bool)
        joint = model.jnt_actfrclimited.astype(bool)
        return cls(ctrl_lo=np.where(ctrl, model.actuator_ctrlrange[:, 0], -inf),
                   ctrl_hi=np.where(ctrl, model.actuator_ctrlrange[:, 1], inf),
                   gain=model.actuator_gainprm[:, 0].copy(),
                   force_lo=np.where(force, model.actuator_forcerange[:, 0], -inf),
                   force_hi=np.where(force, model.actuator_forcerange[:, 1], inf),
                   gear=model.actuator_gear[:, 0].copy(),
                   joint_lo=np.where(joint, model.jnt_actfrcrange[:, 0], -inf),
                   joint_hi=np.where(joint, model.jnt_actfrcrange[:, 1], inf))

    def apply(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The joint torques MuJoCo applies for the commands ``tau`` (T, n), and the saturation mark (T, n).

        A NaN command gives a NaN torque, unmarked (such a command is never stepped: the runner
        stops the episode before it).
        """
        tau = np.asarray(tau, dtype=float)
        ctrl = np.clip(tau, self.ctrl_lo, self.ctrl_hi)
        saturated = ctrl != tau  # NaN != NaN: unmarked below
        if not self._unit_motors:  # a factor of 1 and an infinite range change nothing: skipped
            raw = self.gain * ctrl
            force = np.clip(raw, self.force_lo, self.force_hi)
            torque = self.gear * force
            applied = np.clip(torque, self.joint_lo, self.joint_hi)
            saturated |= (force != raw) | (applied != torque)
            saturated &= ~np.isnan(tau)
            return applied, saturated
        if np.isnan(ctrl).any():
            saturated &= ~np.isnan(tau)
        return ctrl, saturated



def ctrl_saturation(model: mujoco.MjModel, tau: np.ndarray) -> np.ndarray:
    """The saturation mark of the commands ``tau`` (T, n) from the control range alone (any actuator kind)."""
    tau = np.asarray(tau, dtype=float)
    limited = model.actuator_ctrllimited.astype(bool) & (not model.opt.disableflags & _DSBL_CLAMPCTRL)
    lo, hi = model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1]
    return limited & ((tau < lo) | (tau > hi))


@dataclasses.dataclass
class CommandTorque:
    """The torques of a recording's ``/command`` channel, one row per control step.

    Attributes:
        t: (T,) seconds.
        commanded: (T, n) the controller's command.
        applied: (T, n) the torque the arm got (after the actuators' limits); NaN on a step that never ran.
        saturated: (T, n) bool, where a limit changed the command; None for an older recording, which
            did not record it.
    """

    t: np.ndarray
    commanded: np.ndarray
    applied: np.ndarray
    saturated: np.ndarray | None

    @property
    def recorded_applied(self) -> bool:
        """True when the recording holds the applied torque (not the fallback to the command)."""
        return self.saturated is not None


def command_torque(episode: Episode) -> CommandTorque:
    """The commanded and applied torque and the saturation mark of ``episode``'s ``/command``.

    A recording written before issue 21 holds only ``tau``, the command. Its applied torque is then
    taken to be the command, which is exact when no command left the actuators' limits (the
    applied torque equals the command wherever nothing saturated) and wrong where one did; its
    ``saturated`` is None (unknown). A caller that knows the arm can check the command against its
    limits (:func:`linn_bench.sim.actuation.ctrl_saturation`), as ``train --episodes`` does.

    Raises:
        UsageError: when the episode has no ``/command`` channel or no ``tau`` in it.
    """
    command = episode.channel("/command")
    if "tau" not in command:
        raise UsageError(f"{episode.path}: channel /command has no field 'tau'")
    tau = command["tau"]
    if "tau_applied" in command and "saturated" in command:
        return CommandTorque(command["t"], tau, command["tau_applied"], command["saturated"] > 0.5)
    return CommandTorque(command["t"], tau, tau, None)
