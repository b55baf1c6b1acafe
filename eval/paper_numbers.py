"""The numbers the paper prints in its Results section, transcribed with their labels.

Each entry names the experiment (the paper's figure/table label), a key that the
experiment's ``summary`` uses for our own measurement of the same quantity, the value
as printed, and where the paper prints it. The report puts ours beside these.

Notes on transcription (the paper's Section V, Results; see ``PAPER_TITLE``):

* Fig. total_cost, tanh double pendulum: "all three methods achieve stability with
  relatively low costs 0.1116, 0.1040 and 0.1052 respectively". The sentence does not
  name the order; we read it as DKAC, DKUC, proposed, the order of the paper's two
  other lists of three (cartpole and the cubic control costs).
* The cubic pendulum's DKAC/DKUC total costs are not printed; the paper prints their
  time-averaged control costs and the "99.9 %" reduction only.
* Table stat_no_of_a counts SC transmissions per simulation of T = 1000 steps; our
  summary gives the same count scaled to 1000 steps when a preset runs fewer steps
  (the key says so).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class PaperNumber:
    """One printed number.

    Attributes:
        experiment: the experiment name (= the paper's figure/table label).
        key: the key of our matching value in that experiment's summary.
        label: what the number is, in words.
        value: the value as printed.
        where: the paper's sentence or table cell it comes from.
    """

    experiment: str
    key: str
    label: str
    value: float
    where: str


_TC = "total_cost"
_ST = "stat_no_of_a"

# The exact statistics our numbers are (wncs_mj.loop.metrics: per simulation, then the
# mean over the N simulations); the paper's labels are in ``where``.
_TOTAL = ("mean over simulations of the time-averaged total cost (1/T)(sum_t J_t + lambda "
          "sum_t a_t), J_t on the controller's belief")
_CONTROL = "mean over simulations of the time-averaged belief cost (1/T) sum_t J_t"
_PEAK_MEAN = ("mean over simulations of each simulation's mean peak AoI (steps between "
              "deliveries)")
_PEAK_VAR = ("mean over simulations of each simulation's variance of the peak AoI "
             "(steps^2)")
_SC_RATE = ("mean over simulations of the SC transmissions scheduled per 1000 steps run")

PAPER_NUMBERS: tuple[PaperNumber, ...] = (
    # --- Fig. total_cost (100 sims x 1000 steps, V = 10) ---
    PaperNumber(_TC, "double_pendulum_tanh/dkac/total_cost", _TOTAL + ", tanh pendulum, DKAC",
                0.1116, "Sec. V-B-2, 'costs 0.1116, 0.1040 and 0.1052 respectively' (order assumed)"),
    PaperNumber(_TC, "double_pendulum_tanh/dkuc/total_cost", _TOTAL + ", tanh pendulum, DKUC",
                0.1040, "Sec. V-B-2, same sentence (order assumed)"),
    PaperNumber(_TC, "double_pendulum_tanh/proposed/total_cost",
                _TOTAL + ", tanh pendulum, proposed", 0.1052,
                "Sec. V-B-2, same sentence (order assumed)"),
    PaperNumber(_TC, "cartpole/dkac/total_cost", _TOTAL + ", cartpole, DKAC", 0.3328,
                "Sec. V-B-2, 'DKAC and the proposed method achieve low costs of 0.3328 and 0.34'"),
    PaperNumber(_TC, "cartpole/proposed/total_cost", _TOTAL + ", cartpole, proposed", 0.34,
                "Sec. V-B-2, same sentence"),
    PaperNumber(_TC, "cartpole/dkuc/total_cost", _TOTAL + ", cartpole, DKUC", 194.8,
                "Sec. V-B-2, 'DKUC model incurs a significantly higher cost of 194.8'"),
    PaperNumber(_TC, "double_pendulum_cubic/proposed/total_cost",
                _TOTAL + ", cubic pendulum, proposed", 0.1607,
                "Sec. V-B-2, 'only the proposed method maintains a low total cost 0.1607'"),
    PaperNumber(_TC, "double_pendulum_cubic/reduction_vs_best_baseline_pct",
                ("100 (1 - proposed / min(DKAC, DKUC)) of the mean total costs above, cubic pendulum (%)"), 99.9,
                "Sec. V-B-2, 'total cost reduction is 99.9% compared to both baseline models'"),
    PaperNumber(_TC, "double_pendulum_cubic/dkac/control_cost",
                _CONTROL + ", cubic pendulum, DKAC", 114.04,
                "Sec. V-B-2, 'control costs for DKAC, DKUC, and the proposed method are 114.04, 217.93 and 0.057'"),
    PaperNumber(_TC, "double_pendulum_cubic/dkuc/control_cost",
                _CONTROL + ", cubic pendulum, DKUC", 217.93, "Sec. V-B-2, same sentence"),
    PaperNumber(_TC, "double_pendulum_cubic/proposed/control_cost",
                _CONTROL + ", cubic pendulum, proposed", 0.057,
                "Sec. V-B-2, same sentence"),
    PaperNumber(_TC, "double_pendulum_cubic/proposed/sc_per_step",
                ("mean over simulations of the SC transmissions scheduled per step (sum_t a_t / T), cubic "
                "pendulum, proposed (paper: all three methods)"), 0.104,
                "Sec. V-B-2, 'number of SC transmissions remains at 0.104 across all three methods'"),
    # --- Table stat_no_of_a (tanh pendulum, V = 20, 20 dB, 100 sims x 1000 steps) ---
    PaperNumber(_ST, "outage=0.0001/aoi_mean", _PEAK_MEAN + ", outage 1e-4", 19.89, "Table stat_no_of_a"),
    PaperNumber(_ST, "outage=0.0001/aoi_var", _PEAK_VAR + ", outage 1e-4", 1.37, "Table stat_no_of_a"),
    PaperNumber(_ST, "outage=0.0001/sc_per_1000_steps",
                _SC_RATE + ", outage 1e-4", 50.07, "Table stat_no_of_a"),
    PaperNumber(_ST, "outage=0.001/aoi_mean", _PEAK_MEAN + ", outage 1e-3", 18.53, "Table stat_no_of_a"),
    PaperNumber(_ST, "outage=0.001/aoi_var", _PEAK_VAR + ", outage 1e-3", 17.39, "Table stat_no_of_a"),
    PaperNumber(_ST, "outage=0.001/sc_per_1000_steps",
                _SC_RATE + ", outage 1e-3", 53.45, "Table stat_no_of_a"),
    PaperNumber(_ST, "outage=0.01/aoi_mean", _PEAK_MEAN + ", outage 1e-2", 9.6, "Table stat_no_of_a"),
    PaperNumber(_ST, "outage=0.01/aoi_var", _PEAK_VAR + ", outage 1e-2", 44.56, "Table stat_no_of_a"),
    PaperNumber(_ST, "outage=0.01/sc_per_1000_steps",
                _SC_RATE + ", outage 1e-2", 103.37, "Table stat_no_of_a"),
    PaperNumber(_ST, "outage=0.1/aoi_mean", _PEAK_MEAN + ", outage 1e-1", 2.19, "Table stat_no_of_a"),
    PaperNumber(_ST, "outage=0.1/aoi_var", _PEAK_VAR + ", outage 1e-1", 2.59, "Table stat_no_of_a"),
    PaperNumber(_ST, "outage=0.1/sc_per_1000_steps",
                _SC_RATE + ", outage 1e-1", 454.38, "Table stat_no_of_a"),
    # --- Fig. battery_usage_k / totalcost_k (text) ---
    PaperNumber("battery_usage_k", "max_sc_power_w", "largest per-packet SC transmit power over the SNR x kappa sweep (W)",
                1.0, "Sec. V-B-6, 'the transmission power reaches up to 1 W'"),
)


def paper_numbers_for(experiment: str) -> tuple[PaperNumber, ...]:
    """The printed numbers belonging to one experiment, in transcription order."""
    return tuple(p for p in PAPER_NUMBERS if p.experiment == experiment)


# The paper's stated wireless parameters (Table simulation_par), used by the report to
# restate the transmit-power finding from the wireless layer's own formula.
PAPER_NOISE_DBM_PER_HZ: float = -168.0
PAPER_BANDWIDTH_HZ: float = 2.4e9
PAPER_SNR_DB: float = 20.0
PAPER_KAPPA: float = 10.0
PAPER_OUTAGE: float = 1e-3
PAPER_MAX_POWER_W: float = 1.0
"""The paper's figures battery_usage_snr/battery_usage_k reach about 1 W."""


PAPER_TITLE: str = ("Stability-Aware Joint Communication and Control for Nonlinear "
                    "Control-Non-Affine Wireless Networked Control Systems")
PAPER_AUTHORS: tuple[str, ...] = ("Vijithasena", "Scaciota", "Bennis", "Samarakoon")


def paper_citation() -> str:
    """The paper by title and authors (markdown), as the report and README cite it."""
    return f"*{PAPER_TITLE}* ({', '.join(PAPER_AUTHORS[:-1])} and {PAPER_AUTHORS[-1]})"


@dataclass(frozen=True)
class PaperClaim:
    """One claim of the paper's Results section that an experiment tests.

    Attributes:
        experiment: the experiment name.
        section: where it is: section number and the subsection's title.
        quote: the paper's sentence(s), quoted (glossary macros written out: SC, CA, AoI).
        tests: lower-case phrases that identify the verdicts testing this claim (a verdict
            goes under the first claim of its experiment one of whose phrases it contains).
    """

    experiment: str
    section: str
    quote: str
    tests: tuple[str, ...]


_S1 = "Section V-B-1, Prediction accuracy"
_S2 = "Section V-B-2, Stability comparison"
_S3 = "Section V-B-3, Planning control actions when consecutive CA link failures"
_S4 = "Section V-B-4, SC transmissions with time"
_S5 = "Section V-B-5, SC transmission power usage vs SNR"
_S6 = "Section V-B-6, Rician factor and SNR with transmission power"

PAPER_CLAIMS: tuple[PaperClaim, ...] = (
    PaperClaim("poly_error_vs_real_error", _S1,
               "According to the results, a degree 2 polynomial provides the most accurate "
               "approximation, and therefore it is selected as the polynomial degree.",
               ("held-out rmse",)),
    PaperClaim("poly_error_vs_real_error", _S1,
               "The results indicate that the prediction error generally increases with higher AoI.",
               ("with aoi",)),
    PaperClaim("poly_error_vs_real_error", _S1,
               "However, the difference between the actual and approximated prediction error is "
               "significantly low", ("|e - e_hat|",)),
    PaperClaim("total_cost", _S2,
               "in the double pendulum scenario where the nonlinear form of control input is "
               "applied using tanh(.) function, all three methods, achieve stability with "
               "relatively low costs 0.1116, 0.1040 and 0.1052 respectively.", ("tanh pendulum",)),
    PaperClaim("total_cost", _S2,
               "for the cartpole system, only the DKAC and the proposed method achieve low costs "
               "of 0.3328 and 0.34, respectively, while the DKUC model incurs a significantly "
               "higher cost of 194.8.", ("cartpole",)),
    PaperClaim("total_cost", _S2,
               "Notably, in the more challenging double pendulum setting where the control input "
               "follows the form u - u^3/3, only the proposed method maintains a low total cost "
               "0.1607. This corresponds to a proposed model's total cost reduction is 99.9% "
               "compared to both baseline models.", ("cubic pendulum the proposed",)),
    PaperClaim("total_cost", _S2,
               "the time-averaged number of SC transmissions remains at 0.104 across all three "
               "methods.", ("sc transmissions per step",)),
    PaperClaim("consecutive_ca_failure", _S3,
               "the control cost increases significantly for B1 as the number of consecutive CA "
               "failures increases.", ("b1's control cost",)),
    PaperClaim("consecutive_ca_failure", _S3,
               "B2 method, which reuses the last received control action during CA link "
               "failures, performs better than B1.", ("b2 is below b1",)),
    PaperClaim("consecutive_ca_failure", _S3,
               "In contrast, the proposed method demonstrates consistently low control costs "
               "across all levels of consecutive CA link failures.",
               ("lowest control cost", "on the true state")),
    PaperClaim("consecutive_ca_failure", _S3,
               "The narrow standard deviation indicates stable and reliable performance.",
               ("standard deviation",)),
    PaperClaim("stat_no_of_a", _S4,
               "As the outage probability threshold increases, SC link transmissions occur more "
               "frequently, eventually happening at nearly every time step.",
               ("sc transmissions per 1000 steps",)),
    PaperClaim("stat_no_of_a", _S4,
               "This leads to a relatively small total number of SC transmissions (around 50 to "
               "53) but a large mean AoI of approximately 18 to 20. [...] At the highest outage "
               "probability threshold (10^-1), the system shows the highest number of "
               "transmissions 454 and the lowest mean AoI 2.19", ("mean aoi", "transmissions come every")),
    PaperClaim("battery_usage_snr", _S5,
               "As the SNR increases from 5 dB to 40 dB, the SC transmission power initially "
               "remains very low and nearly constant. Specifically, up to around 20 dB, the power "
               "requirement is minimal and shows only slight growth. However, beyond 25 dB, the "
               "power consumption begins to increase more noticeably",
               ("grows with the snr", "energy stays below")),
    PaperClaim("battery_usage_k", _S6,
               "it is evident that lower rician factors such as kappa = 3 require significantly "
               "more transmission power than those with higher rician-factors such as kappa = 10 "
               "in each SNR.", ("lower kappa",)),
    PaperClaim("battery_usage_k", _S6,
               "As shown in Fig. battery_usage_k, the transmission power reaches up to 1 W, which "
               "corresponds to the maximum battery power in our scenario.", ("up to 1 w",)),
    PaperClaim("totalcost_k", _S6,
               "As observed, the total cost remains relatively flat at lower SNR values (e.g. 5 to "
               "25) for all kappa.", ("is flat",)),
    PaperClaim("totalcost_k", _S6,
               "However, for lower rician factors, such as kappa = 3 and kappa = 5, the total cost "
               "tends to increase as the SNR increases (gamma0 = 35 and gamma0 = 40).",
               ("rises at",)),
)
"""The claims each experiment tests, quoted from the paper's Section V in its order."""


def nonaffine_map_claims() -> tuple[PaperClaim, ...]:
    """The cubic pendulum's headline as the nonaffine_map experiment tests it, cell by
    cell over the input range, initial box, decode and link the paper leaves open."""
    return (PaperClaim("nonaffine_map", _S2,
                       "Notably, in the more challenging double pendulum setting where the control "
                       "input follows the form u - u^3/3, only the proposed method maintains a low "
                       "total cost 0.1607.", ("only the proposed method maintains a low total cost",)),)


PAPER_CLAIMS = PAPER_CLAIMS + nonaffine_map_claims()


def paper_claims_for(experiment: str) -> tuple[PaperClaim, ...]:
    """The claims one experiment tests, in the paper's order."""
    return tuple(c for c in PAPER_CLAIMS if c.experiment == experiment)


def match_verdicts(experiment: str, verdicts: "list[str] | tuple[str, ...]"
                   ) -> tuple[list[tuple[PaperClaim, list[str]]], list[str]]:
    """Pair each verdict with the claim it tests: ([(claim, its verdicts)], unmatched)."""
    claims = paper_claims_for(experiment)
    paired: list[tuple[PaperClaim, list[str]]] = [(c, []) for c in claims]
    rest: list[str] = []
    for v in verdicts:
        low = v.lower()
        for c, vs in paired:
            if any(t in low for t in c.tests):
                vs.append(v)
                break
        else:
            rest.append(v)
    return paired, rest


# --------------------------------------------------------------------------- verdict rules
# A verdict is a sentence that starts with its word: "holds", "does not hold" (or "not
# shown": the right direction, not beyond the noise; counted as failing), or "not testable
# here". Sentences starting otherwise are statements (measurements, cautions), not verdicts.
HOLDS: str = "holds"
FAILS: str = "fails"
NOT_TESTABLE: str = "not testable here"
DEPENDS: str = "depends on an open choice"
"""A claim mapped over a choice the paper leaves open that holds at some setting and
fails at another: reported as its map, never as a plain fail."""
CLAIM_STATUSES: tuple[str, ...] = (HOLDS, FAILS, DEPENDS, NOT_TESTABLE)
"""What the report's summary counts per paper claim."""

EVERY_RUN_DIVERGED: str = "not testable here: every run diverged"
"""The verdict word of a check whose closed-loop runs all left the divergence bound."""

TREND_SIZE_TOLERANCE: float = 2.0
"""A trend claim with the paper's numbers at both ends holds only when ours moves the same
way and by a comparable amount: our log change log(end / start) lies within a factor
``TREND_SIZE_TOLERANCE`` of the paper's (between half and twice it), i.e. our end/start
ratio lies between the square root and the square of the paper's. 50 -> 54.7 per 1000 steps
(ratio 1.09) against the paper's 50.07 -> 454.38 (ratio 9.07; accepted 3.0 .. 82) fails."""

COST_TOLERANCE: float = 2.0
"""A cost "as low as the paper's" holds within this factor of the paper's printed value."""


def verdict_status(verdict: str) -> str | None:
    """``holds``, ``fails`` or ``not testable here`` from a verdict's leading word; None for
    a statement that is no verdict."""
    low = verdict.lower().lstrip()
    if low.startswith("not testable"):
        return NOT_TESTABLE
    if low.startswith("holds"):
        return HOLDS
    if low.startswith(("does not hold", "not shown")):
        return FAILS
    return None


_VERDICT_WORDS: tuple[str, ...] = (EVERY_RUN_DIVERGED, NOT_TESTABLE, "does not hold", "not shown", HOLDS)
"""Leading words of a verdict, longest first."""


def label_verdict(verdict: str, label: str) -> str:
    """``verdict`` naming the setting it was measured at, in square brackets right after
    its leading verdict words (so :func:`verdict_status` and the claim's test words still
    read it): ``holds: x`` -> ``holds [U_max = 3]: x``; a statement (no verdict word) gets
    ``[label]`` in front. :func:`verdict_label` reads it back."""
    low = verdict.lower()
    for word in _VERDICT_WORDS:
        if low.startswith(word):
            return f"{verdict[:len(word)]} [{label}]{verdict[len(word):]}"
    return f"[{label}] {verdict}"


def verdict_label(verdict: str) -> str | None:
    """The setting :func:`label_verdict` put in a verdict; None for an unlabelled one."""
    low = verdict.lower()
    rest = verdict
    for word in _VERDICT_WORDS:
        if low.startswith(word):
            rest = verdict[len(word):]
            break
    rest = rest.lstrip()
    if rest.startswith("[") and "]" in rest:
        return rest[1:rest.index("]")]
    return None


def claim_status(verdicts: "list[str] | tuple[str, ...]") -> str:
    """One paper claim's status from the verdicts testing it.

    Unlabelled verdicts: ``fails`` if any fails; ``holds`` only if every verdict on it
    holds; otherwise (none, or some not testable) ``not testable here``.

    Verdicts labelled by the setting they were measured at (:func:`label_verdict`: the
    claim mapped over a choice the paper leaves open) are judged per setting as above,
    then together over the settings that can test it: ``holds`` if it holds at every one,
    ``fails`` if it fails at every one, :data:`DEPENDS` (``depends on an open choice``) if
    it holds at some and fails at others, ``not testable here`` if none can test it;
    :func:`claim_status_per_setting` gives the map.
    """
    per = claim_status_per_setting(verdicts)
    if per:
        st = [s for s in per.values() if s in (HOLDS, FAILS)]
        if not st:
            return NOT_TESTABLE
        if all(s == HOLDS for s in st):
            return HOLDS
        if all(s == FAILS for s in st):
            return FAILS
        return DEPENDS
    st = [s for s in (verdict_status(v) for v in verdicts) if s is not None]
    if FAILS in st:
        return FAILS
    if st and all(s == HOLDS for s in st):
        return HOLDS
    return NOT_TESTABLE


def claim_status_per_setting(verdicts: "list[str] | tuple[str, ...]") -> dict[str | None, str]:
    """``{setting label (None: unlabelled): status}`` of a claim's verdicts, each setting's
    status by the unlabelled rule of :func:`claim_status`; empty when no verdict is
    labelled. A group of statements only (no verdict word: a number shown beside the
    verdicts) is no setting and is left out."""
    groups: dict[str | None, list[str]] = {}
    for v in verdicts:
        groups.setdefault(verdict_label(v), []).append(v)
    if set(groups) == {None}:
        return {}
    return {label: claim_status([_unlabel(v) for v in vs]) for label, vs in groups.items()
            if any(verdict_status(_unlabel(v)) is not None for v in vs)}


def _unlabel(verdict: str) -> str:
    """A labelled verdict without its ``[label]``."""
    label = verdict_label(verdict)
    return verdict.replace(f" [{label}]", "", 1).replace(f"[{label}] ", "", 1) if label else verdict


def unless_every_run_diverged(verdict: str, bounded_fractions: "list[float] | tuple[float, ...]") -> str:
    """``verdict`` unchanged, unless it is a holds/fails verdict and every run it rests on
    diverged (each ``bounded_fraction`` 0): then ``not testable here: every run diverged``,
    followed by what the numbers would have said (kept, so the claim it tests still matches)."""
    b = [float(x) for x in bounded_fractions]
    if not b or any(x > 0 or x != x for x in b) or verdict_status(verdict) not in (HOLDS, FAILS):
        return verdict
    return (f"{EVERY_RUN_DIVERGED} (bounded share 0 in all {len(b)} runs it rests on), so no "
            f"stability-dependent claim can be judged; as measured: {verdict}")


def guard_every_run_diverged(verdicts: list[str], bounded_fractions: "list[float] | tuple[float, ...]") -> None:
    """Apply :func:`unless_every_run_diverged` to every verdict of a list, in place."""
    verdicts[:] = [unless_every_run_diverged(v, bounded_fractions) for v in verdicts]


def trend_matches(ours: tuple[float, float], paper: tuple[float, float],
                  tolerance: float = TREND_SIZE_TOLERANCE) -> tuple[bool, str]:
    """Sign and size of a trend against the paper's printed ends (positive quantities).

    Args:
        ours: (start, end) of our series.
        paper: (start, end) as the paper prints them.
        tolerance: :data:`TREND_SIZE_TOLERANCE`.

    Returns:
        (holds, a clause stating both ratios and the accepted range).
    """
    o0, o1 = float(ours[0]), float(ours[1])
    p0, p1 = float(paper[0]), float(paper[1])
    if not (o0 > 0 and o1 > 0 and p0 > 0 and p1 > 0) or p0 == p1:
        return False, (f"ours {o0:.4g} -> {o1:.4g}, paper {p0:.4g} -> {p1:.4g}: no size rule "
                       "applies (a non-positive or flat end)")
    lp, lo = math.log(p1 / p0), math.log(o1 / o0)
    r = lo / lp
    ok = 1.0 / tolerance <= r <= tolerance
    lo_acc, hi_acc = sorted(((p1 / p0) ** (1 / tolerance), (p1 / p0) ** tolerance))
    return ok, (f"ratio end/start ours {o1 / o0:.3g} ({o0:.4g} -> {o1:.4g}), paper {p1 / p0:.3g} "
                f"({p0:.4g} -> {p1:.4g}); accepted {lo_acc:.3g} .. {hi_acc:.3g} (log change within "
                f"{tolerance:g}x of the paper's)")


def cost_matches(ours: float, paper: float, tolerance: float = COST_TOLERANCE) -> bool:
    """Ours within a factor ``tolerance`` of the paper's printed cost (both > 0)."""
    return ours > 0 and paper > 0 and 1.0 / tolerance <= ours / paper <= tolerance


def paper_value(experiment: str, key: str) -> float:
    """The printed value with this experiment and summary key (NaN where none)."""
    for p in paper_numbers_for(experiment):
        if p.key == key:
            return p.value
    return float("nan")
