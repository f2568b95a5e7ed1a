"""Settings a run would ignore, and states the arm cannot be in: refused before any work (issue 21).

:func:`linn_bench.experiment.config.resolve` calls these on every configuration: a method without a
learned model takes no ``data.*``, ``model.*``, ``train.*`` keys and no warm start; the built-in
controllers' update-law keys need ``control.adapt = true`` and the robust term's ``control.robust =
true``; the initial state and the reference must lie inside the arm's joint ranges and speed bound.
"""

from __future__ import annotations

from typing import Any

from linn_bench.core.errors import UsageError
from linn_bench.methods import builtin
from linn_bench.methods.protocol import Method
from linn_bench.methods.registry import all_methods
from linn_bench.sim import plant_options
from tasks.arm import Arm

#: Top-level sections that only a learned method uses (its dataset, model and training).
MODEL_SECTIONS = ("data", "model", "train")
#: Controller keys of the update law, used only by a run that adapts (``control.adapt = true``).
ADAPTATION_KEYS = ("f", "kappa", "leak", "normalize_mu", "deadzone")
#: Controller keys of the robust term ``-v = eps_N sat(s / gamma)``, used only with ``control.robust = true``.
ROBUST_KEYS = ("eps_N", "gamma")


def _learned_methods() -> list[str]:
    return [m.name for m in all_methods().values() if m.learned]


def refuse_model_keys(spec: Method, overrides: dict[str, Any]) -> None:
    """A method without a learned model collects no data and trains nothing: its ``data.*``,
    ``model.*`` and ``train.*`` keys would change the configuration hash and nothing else."""
    bad = [k for k in overrides if k.split(".")[0] in MODEL_SECTIONS]
    if bad:
        raise UsageError(f"{', '.join(bad)} {'does' if len(bad) == 1 else 'do'} not apply to {spec.name!r}: it has no "
                         f"learned model, so it collects no data and trains nothing (data.*, model.* and train.* apply "
                         f"to the learned methods: {', '.join(_learned_methods())})")


def _uses_builtin_controller(spec: Method) -> bool:
    """Whether the run's controller is one of the suite's (eq. (15), or slotine-li's / oracle's), whose
    use of each ``control`` key is known; a plugin's own controller may read any key."""
    own = next((m for m in builtin.BUILTIN if m.name == spec.name), None)
    return spec.build_controller is None or (own is not None and own.build_controller is spec.build_controller)


def check_applies(spec: Method, cfg: dict, keys: set[str]) -> None:
    """Refuse a ``control`` setting the run would ignore: a warm start for a method without a learned
    model, update-law keys of a run that does not adapt, robust-term keys with the robust term off, and
    the late keys of a real arm that would change nothing."""
    control = cfg["control"]
    plant_options.refuse_unused(cfg, keys, len(cfg["initial"]["q"]))
    if "sensor.saturation_told" in keys and not control["adapt"]:
        raise UsageError("sensor.saturation_told does not apply: what the controller does when told of a saturated "
                         "command is to pause its update law, and this run does not adapt")
    if control.get("init_from") and not spec.learned:
        raise UsageError(f"control.init_from does not apply to {spec.name!r}: it has no learned model to start from "
                         f"(a warm start applies to the learned methods: {', '.join(_learned_methods())})")
    if not _uses_builtin_controller(spec):
        return
    for key in ADAPTATION_KEYS:
        if f"control.{key}" in keys and not control["adapt"]:
            why = (f"{spec.name!r} does not adapt online" if not spec.adaptive
                   else "this run does not adapt (control.adapt = false)")
            raise UsageError(f"control.{key} does not apply: it is a setting of the online update law and {why}")
    if spec.name == "slotine-li" and "control.normalize_mu" in keys:
        raise UsageError("control.normalize_mu does not apply to 'slotine-li': its update law is not normalised "
                         "(only the LINN methods' is)")
    for key in ROBUST_KEYS:
        if f"control.{key}" in keys and not control["robust"]:
            raise UsageError(f"control.{key} does not apply: it is a setting of the robust term, which is off "
                             f"(control.robust = false; set control.robust=true to use it)")



def _joint_word(i: int) -> str:
    return f"joint {i + 1}"


def check_state(arm: Arm, cfg: dict) -> None:
    """The initial state and the reference must be ones the arm can be in.

    ``initial.q`` and the reference's range ``offset ± |amplitude|`` lie inside the joint ranges of the
    arm's MJCF (where its joints are limited) and inside ``episode.q_bound`` (past which a run counts
    as diverged); ``|initial.qd|`` is at most the arm's :meth:`tasks.arm.Arm.qd_limit`.
    """
    ranges = arm.joint_ranges()
    bound = float(cfg["episode"]["q_bound"])
    tol = 1e-9
    q0, qd0 = cfg["initial"]["q"], cfg["initial"]["qd"]
    ref = cfg["reference"]
    for i, rng in enumerate(ranges):
        if rng is not None and not rng[0] - tol <= q0[i] <= rng[1] + tol:
            raise UsageError(f"initial.q: {_joint_word(i)} = {q0[i]:g} rad is outside its range "
                             f"[{rng[0]:g}, {rng[1]:g}] rad ({arm.name}'s MJCF joint limits)")
        if abs(q0[i]) > bound:
            raise UsageError(f"initial.q: {_joint_word(i)} = {q0[i]:g} rad is past episode.q_bound = {bound:g} rad "
                             f"(the run would count as diverged at t = 0); allowed: |q| <= {bound:g}")
    limit = arm.qd_limit()
    for i, v in enumerate(qd0):
        if abs(v) > limit:
            raise UsageError(f"initial.qd: {_joint_word(i)} = {v:g} rad/s is past {arm.name}'s speed bound "
                             f"|qd| <= {limit:g} rad/s")
    for i, rng in enumerate(ranges):
        lo = ref["offset"][i] - abs(ref["amplitude"][i])
        hi = ref["offset"][i] + abs(ref["amplitude"][i])
        if rng is not None and not (rng[0] - tol <= lo and hi <= rng[1] + tol):
            raise UsageError(f"reference: {_joint_word(i)} sweeps offset ± amplitude = [{lo:g}, {hi:g}] rad, outside "
                             f"its range [{rng[0]:g}, {rng[1]:g}] rad ({arm.name}'s MJCF joint limits); "
                             f"change reference.offset or reference.amplitude")
        if max(abs(lo), abs(hi)) > bound:
            raise UsageError(f"reference: {_joint_word(i)} sweeps offset ± amplitude = [{lo:g}, {hi:g}] rad, past "
                             f"episode.q_bound = {bound:g} rad (tracking it would count as diverging)")
