"""How a claim's verdict is reached: its checks, the thresholds they use, and the readings of a BFR.

Every claim is a list of :class:`Check` s, each a yes/no comparison of our numbers with a threshold
of :data:`THRESHOLDS`. One rule turns them into a verdict (:func:`judge`): **reproduced** when every
check passes, **not reproduced** when none does, **partly** otherwise (and **not testable** when the
claim's runs are missing). The "why" of a claim is rendered from the very same checks
(:func:`why_text`), so the verdict and its reason cannot disagree.

Where the paper's statement or number is a BFR, the checks are made twice, once per
:class:`Reading`: on the simulated BFR (the paper's own metric: Sec. 3.1 defines BFR with x̂ "the
solution to (2)", the learned forward ODE; here 0.25 s open-loop windows restarted from the
plant's state, a horizon at which the true model scores ≥ 99 %) and on the one-step BFR. The
verdict is the simulated reading's; the one-step reading is given beside it, and where the paper's
own words point both ways (:data:`FIG4`) the verdict says so.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

R, P, N, T = "reproduced", "partly", "not reproduced", "not testable"
VERDICTS = (R, P, N, T)
PASS, FAIL = "✓", "✗"
#: Between the readings (and the note) of a "why" cell: a line break inside a Markdown table cell.
BREAK = "<br>"
#: The mark of a machine-dependent number (see :data:`MACHINE_NOTE`).
MACHINE = "†"
MACHINE_NOTE = (f"{MACHINE} machine-dependent: a divergence time, or an error of a run that diverged or lost the reference "
                "(final RMSE above the 0.1 rad reference amplitude). Such runs are chaotic: rerun on another CPU (a "
                "fresh clone), every verdict and every stable run's number came out the same, but these moved (seed 1 "
                "of three_joint `linn` at 10 ms diverged at 8.80 s instead of 5.65 s, E2's 10 ms RMSE went 1.39 → "
                "1.41 rad, the gain study's lost-reference rows moved in the third digit). No verdict rests on them. "
                "Timings (claim 13) are marked too: they are the machine's and its load's, and claim 13 asks for a "
                "margin (`cost_ratio`) beyond the difference between machines.")


@dataclasses.dataclass(frozen=True)
class Threshold:
    """One threshold of the verdicts.

    Attributes:
        value: its value.
        unit: its unit (``points`` for a BFR difference).
        use: how it is applied, and by which claims.
        why: why it is what it is.
    """

    value: float
    unit: str
    use: str
    why: str


#: Every threshold the verdicts use, stated once (the report's "How the verdicts are reached").
THRESHOLDS: dict[str, Threshold] = {
    "oracle_min": Threshold(
        99.0, "%", "a BFR reading is used only where the true model scores at least this on it, on both arms and "
        "periods (row 0); the simulated BFR's horizon (0.25 s windows) is chosen so",
        "a BFR that the true model fails measures the arm, not the model: both paper arms are open-loop unstable, and "
        "over a whole 20 s episode even the true model scores 0"),
    "bfr_close": Threshold(
        5.0, "points", "“similar”, “comparable” and “as the paper's”: a BFR no more than this below the one it is "
        "compared with, another method's (joint mean of the seed means; claims 6, 8) or the paper's number (every "
        "joint; claim 11)",
        "the paper reports single runs without a spread; our one-step BFRs of one experiment spread by 0.5–3 points "
        "over seeds, so 5 points is a difference beyond the seeds' noise that one would not call similar"),
    "bfr_better": Threshold(
        1.0, "points", "“better”, “improves”, “below”: a BFR more than this above (or below) the other (joint mean; "
        "claims 4, 7, 9, 12)",
        "the true model itself scores 0.1–0.3 points below 100 % on these readings (the metric's floor on this "
        "plant), so a change under 1 point is not called a change"),
    "bfr_good": Threshold(
        95.0, "%", "“converges to the plant”: every joint's BFR at least this is reproduced (claim 2)",
        "the true model scores ≥ 99 %; 95 % leaves the fine-tuned model an error a twentieth of the signal's spread"),
    "bfr_fair": Threshold(
        80.0, "%", "every joint's BFR at least this is the partial step of claim 2",
        "an error a fifth of the signal's spread: the prediction follows the plant, but not closely"),
    "track_tight": Threshold(
        1e-3, "rad", "“the tracking error converges to 0”: every joint's final-half RMSE below this (claim 1)",
        "1 % of the 0.1 rad reference amplitude of two_joint (the oracle tracks to about 3e-5 rad)"),
    "track_loose": Threshold(
        1e-2, "rad", "every joint's final-half RMSE below this is the partial step of claim 1",
        "10 % of the reference amplitude: the error has shrunk from the 0.09 rad start, but not to 0"),
    "track_acceptable": Threshold(
        0.05, "rad", "“acceptable control”: every joint's final-half RMSE below this, no seed diverging (claim 10)",
        "about 15 % of the smallest three_joint reference amplitude (20° = 0.35 rad)"),
    "factor": Threshold(
        2.0, "×", "a number the paper prints (ε_max, the training MSE) is reproduced within this factor (claim 3)",
        "both depend on data the paper does not fully specify; a factor 2 says “the same order”, not “the same digits”"),
    "cost_ratio": Threshold(
        2.0, "×", "“cheaper”: LNN's and DeLaN's training time and controller time per step at least this many times "
        "LINN's, on both arms (claim 13)",
        "the runs compared may have been timed by different commands, on different machines (a per-task CPU ratio of "
        "about 1.7 has been measured between two of them) or under different loads; a factor 2 is beyond that"),
    "lost": Threshold(
        0.1, "rad", "a run whose final RMSE exceeds this has lost the reference: its numbers are marked "
        f"machine-dependent ({MACHINE}) and it counts as not tracking",
        "the two_joint reference amplitude: an error as large as the motion itself"),
}


def th(key: str) -> float:
    """A threshold's value."""
    return THRESHOLDS[key].value


@dataclasses.dataclass(frozen=True)
class Check:
    """One yes/no comparison behind a verdict.

    Attributes:
        test: what is checked, with its threshold (e.g. "E2 tracks on every seed").
        passed: whether it holds.
        numbers: the numbers it compared.
    """

    test: str
    passed: bool
    numbers: str = ""

    def text(self) -> str:
        """``✓ test (numbers)`` or ``✗ test (numbers)``."""
        return f"{PASS if self.passed else FAIL} {self.test}" + (f" ({self.numbers})" if self.numbers else "")


def judge(checks: Sequence[Check]) -> str:
    """The rule: reproduced if every check passes, not reproduced if none does, partly otherwise."""
    if not checks:
        return T
    n = sum(bool(c.passed) for c in checks)
    return R if n == len(checks) else N if n == 0 else P


@dataclasses.dataclass(frozen=True)
class Reading:
    """The checks of a claim on one reading of its metric.

    Attributes:
        name: the reading (``simulated BFR``, ``one-step BFR``), or ``""`` for a claim that is not a BFR.
        checks: the checks.
    """

    name: str
    checks: tuple[Check, ...]

    @property
    def verdict(self) -> str:
        """:func:`judge` of the checks."""
        return judge(self.checks)

    def text(self) -> str:
        """``name: verdict — ✓ …; ✗ …``."""
        head = f"{self.name}: " if self.name else ""
        return f"{head}{self.verdict} — " + "; ".join(c.text() for c in self.checks)


#: Where the paper points, for a claim whose statement or number is a BFR: (ambiguous, the paper's words).
SourceOf = tuple[bool, str]
FIG4: SourceOf = (True, "Fig. 4's caption says “Simulated q̂ of the fine-tuned LINNs model” (and Sec. 3.1 defines BFR "
                        "on the solution to (2)), but Sec. 4.1's text says Fig. 4(a) “shows one-step predictions”")
FIG6: SourceOf = (False, "Fig. 6's caption: “Simulated q̂2,3 of the fine-tuned LINNs model …, BFR_q̇ = [91.40 % "
                         "89.40 %]”")
SEC31: SourceOf = (False, "Sec. 3.1: the model's accuracy is the BFR of x̂ “the solution to (2)”, a simulation")
SIMULATED, ONE_STEP = "simulated BFR (0.25 s windows)", "one-step BFR"
#: The result.json key of each reading's BFR q̇.
READING_KEYS = {SIMULATED: "bfr_qd_window", ONE_STEP: "bfr_qd_onestep_final"}


@dataclasses.dataclass(frozen=True)
class Verdict:
    """A claim's verdict: its readings (the first decides), where the paper points, and a note.

    Attributes:
        readings: the first is the verdict's; a BFR claim has the simulated then the one-step reading.
        source: for a BFR claim, where the paper points (:data:`FIG4`, :data:`FIG6`, :data:`SEC31`).
        note: context that is not a check (never a verdict word).
        missing: the runs whose absence makes the claim not testable.
    """

    readings: tuple[Reading, ...]
    source: SourceOf | None = None
    note: str = ""
    missing: str = ""

    @property
    def word(self) -> str:
        """The verdict: not testable without its runs, else the first reading's."""
        return T if self.missing or not self.readings else self.readings[0].verdict

    def cell(self) -> str:
        """The verdict cell: the word, and for a BFR claim the other reading's outcome."""
        word = f"**{self.word}**"
        if self.word == T or self.source is None or len(self.readings) < 2:
            return word
        other = self.readings[1]
        if self.source[0]:
            return f"{word} on the simulated BFR; the paper is ambiguous, on the one-step BFR: {other.verdict}"
        return f"{word} on the simulated BFR (the paper's); on the one-step BFR: {other.verdict}"

    def why(self) -> str:
        """The why cell, rendered from the checks (one line per reading, then the note)."""
        if self.word == T:
            return f"{T} — {self.missing}" if self.missing else T
        lines = [r.text() for r in self.readings]
        if self.source is not None:
            lines.append(f"Paper: {self.source[1]}")
        if self.note:
            lines.append(f"Note: {self.note}")
        return BREAK.join(lines)


def single(*checks: Check, note: str = "") -> Verdict:
    """The verdict of a claim that is not a BFR: one reading."""
    return Verdict((Reading("", tuple(checks)),), note=note)


def bfr_verdict(checks_of: Callable[[str], Sequence[Check]], source: SourceOf, note: str = "",
                common: Sequence[Check] = ()) -> Verdict:
    """The verdict of a BFR claim: ``checks_of(key)`` made on the simulated BFR, then on the one-step BFR.

    Args:
        checks_of: a function of a result.json BFR key (:data:`READING_KEYS`) giving the reading's checks.
        source: where the paper points.
        note: context that is not a check.
        common: checks that do not depend on the reading (e.g. tracking), placed first in both readings.
    """
    readings = tuple(Reading(name, tuple(common) + tuple(checks_of(key))) for name, key in READING_KEYS.items())
    return Verdict(readings, source, note)


def thresholds_lines() -> list[str]:
    """The report's section on how verdicts are reached: the rule, the readings and every threshold."""
    lines = ["Every claim is a list of checks, each a comparison of our numbers with one of the thresholds below. "
             f"**{R}**: every check passes; **{N}**: none does; **{P}**: some do; **{T}**: the claim's runs are "
             f"missing. The “why” lists the checks ({PASS} passes, {FAIL} fails) with their numbers; it is rendered "
             "from the same comparisons as the verdict.",
             "",
             "Where the paper's statement or number is a BFR, the checks are made on both readings: the **simulated "
             "BFR** (the paper's: Sec. 3.1 defines BFR with x̂ “the solution to (2)”, the learned forward ODE; here "
             "0.25 s open-loop windows restarted from the plant's state, a horizon at which the true model still "
             "scores ≥ 99 %) and the **one-step BFR** (one step ahead from every recorded state). The verdict is the "
             "simulated reading's; the verdict cell gives the one-step outcome beside it, and says so where the "
             "paper's words point both ways (Fig. 4: its caption says “Simulated”, Sec. 4.1 says “one-step "
             "predictions”). The longest horizon at which the true model still scores ≥ 99 % is in “The simulated "
             "BFR against the horizon”.",
             "",
             "| threshold | value | how it is applied | why this value |",
             "| --- | ---: | --- | --- |"]
    for key, t in THRESHOLDS.items():
        unit = t.unit[:-1] if t.unit == "points" and t.value == 1 else t.unit
        lines.append(f"| `{key}` | {t.value:g} {unit} | {t.use} | {t.why} |")
    return lines
