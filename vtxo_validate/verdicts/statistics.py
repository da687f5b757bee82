"""Statistical gates: a family with ``[gate] percentile = P`` is judged on
its cases together, not case by case.

- The **pass fraction** is the share of the family's cases whose every
  threshold check holds (the one pass rule,
  :func:`vtxo_validate.pipeline.comparator.passes`; a NaN never passes).
- The family passes when the fraction is at least P / 100: its P-th
  percentile case is within its thresholds.
- With ``confidence = C`` it must also pass on the one-sided
  Clopper-Pearson lower bound of the fraction at level C, the exact
  binomial bound (scipy.stats.beta), so that "99 % of cases pass, with 95 %
  confidence" is what a pass says. The two-sided interval at C (or 95 %
  without a confidence) is printed beside it (scipy.stats.binomtest's
  ``exact`` interval).
- The percentiles 50, 90 and 99 (empirical: the smallest value with that
  share of the cases at or below it) and the maximum of the cases' max
  errors, and the worst cases by id, are reported with it; a NaN error
  counts as the worst.

A family of zero cases has no statistics: its gate fails.

**One rule a case.** A case is judged on its family's statistics when its
own resolved thresholds carry a percentile, and on its own checks
otherwise; never both, never neither. The statistics are kept per family
*and per model variant* (:func:`groups`): with ``[model] names = ["a",
"b"]`` each model is judged on its own draws, so one model's failures can
neither hide in nor be excused by another's passes. The registry refuses a
family whose files disagree on ``percentile`` or ``confidence``
(:func:`vtxo_validate.cases.registry.gate_conflicts`); a run whose cases of
one group still disagree (written by hand, or by an older version) is
refused here rather than judged at whichever setting came first.
"""

import dataclasses
import math

import numpy as np

from vtxo_validate.terminal import num, pct

PERCENTILES = (50.0, 90.0, 99.0)
WORST = 3


@dataclasses.dataclass(frozen=True)
class FamilyStatistics:
    family: str
    percentile: float
    confidence: float | None
    cases: int
    passing: int
    fraction: float
    interval: tuple          # (low, high), two-sided at the confidence (95 % without one)
    lower_bound: float | None  # one-sided at the confidence, or None
    max_error_percentiles: tuple  # ((50, value), (90, value), (99, value), (100, max))
    worst: tuple             # ((case_id, max_error), ...) worst first
    passed: bool
    model: str | None = None  # the model variant judged, when the family has several
    kind: str = "requirement"  # "regression": its threshold is a ceiling, no claim of validity
    compute_s: float = math.nan  # its cases' compute time (s), summed (NaN: a run that did not record it)

    @property
    def name(self):
        """The family, with its model variant when it has several (``mc-gto@hcw``)."""
        return self.family if self.model is None else f"{self.family}@{self.model}"

    @property
    def description(self):
        return "; ".join(self.parts)

    @property
    def parts(self):
        """The statistics, a phrase each (the terminal prints one a line)."""
        lo, hi = self.interval
        level = self.confidence if self.confidence is not None else 0.95
        need = self.percentile / 100.0
        parts = [f"{self.passing} of {self.cases} cases pass ({100 * self.fraction:.2f} %, {pct(level)} % interval "
                 f"{100 * lo:.2f}-{100 * hi:.2f} %)"]
        if self.lower_bound is not None:
            parts.append(f"lower bound {100 * self.lower_bound:.2f} % {'>=' if self.lower_bound >= need else '<'} "
                         f"{num(self.percentile)} %")
        else:
            parts.append(f"{'>=' if self.fraction >= need else '<'} {num(self.percentile)} %")
        pcts = ", ".join(("max" if p == 100 else f"p{p:g}") + f" {v:.4g} %" for p, v in self.max_error_percentiles)
        worst = ", ".join(f"{c} ({v:.4g} %)" for c, v in self.worst)
        return [", ".join(parts[:1]) + ("; " + parts[1] if len(parts) > 1 else ""), f"max error {pcts}",
                f"worst {worst}"]


def ordinal(p):
    """``99th``, ``1st``, ``2nd``, ``3rd``, ``11th``, ``99.5th`` of a percentile."""
    from vtxo_validate.terminal import num
    text = num(p)
    if not float(p).is_integer():
        return text + "th"
    n = int(p)
    return text + ("th" if 10 <= n % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(n % 10, "th"))


def clopper_pearson(k, n, confidence):
    """(two-sided interval at ``confidence``, one-sided lower bound at it)
    of k successes in n trials, exact (Clopper and Pearson, 1934)."""
    from scipy import stats
    ci = stats.binomtest(k, n).proportion_ci(confidence_level=confidence, method="exact")
    lower = 0.0 if k == 0 else float(stats.beta.ppf(1.0 - confidence, k, n - k + 1))
    return (float(ci.low), float(ci.high)), lower


def groups(families, models, percentiles, confidences):
    """The statistical groups of a run's cases, in first-seen order:
    ``{(family, model or None): (percentile, confidence, [row, ...])}``,
    one per family and model variant among the rows whose percentile is
    set (not None, not NaN). ``model`` is None for a family of one model,
    so a single-model family keeps its plain name.

    Raises :class:`vtxo_validate.errors.RunError` when two rows of one
    group carry different settings: such a run has no single rule to judge
    the group by."""
    from vtxo_validate.errors import RunError

    def unset(x):
        return x is None or (isinstance(x, float) and math.isnan(x))
    out, per_family = {}, {}
    for i, (fam, model, p_, conf) in enumerate(zip(families, models, percentiles, confidences)):
        if unset(p_):
            continue
        conf = None if unset(conf) else float(conf)
        g = out.setdefault((fam, model), (float(p_), conf, []))
        if (g[0], g[1]) != (float(p_), conf):
            raise RunError(f"family {fam}: its cases carry two statistical gates (percentile {g[0]:g}, confidence "
                           f"{g[1]} and percentile {float(p_):g}, confidence {conf}); give every file of the "
                           "family the same [gate] percentile and confidence and re-run")
        g[2].append(i)
        per_family.setdefault(fam, set()).add(model)
    return {(fam, model if len(per_family[fam]) > 1 else None): g for (fam, model), g in out.items()}


def family_statistics(family, percentile, confidence, case_ids, passed, max_errors, model=None,
                      kind="requirement", compute_s=math.nan):
    """The :class:`FamilyStatistics` of one family (or one model variant of
    it): its cases' ids, whether each passes, and each one's max error (%)."""
    n = len(case_ids)
    if n == 0:
        return FamilyStatistics(family, percentile, confidence, 0, 0, math.nan, (math.nan, math.nan), None, (), (),
                                False, model, kind)
    k = int(np.count_nonzero(np.asarray(passed, dtype=bool)))
    interval, lower = clopper_pearson(k, n, confidence if confidence is not None else 0.95)
    err = np.asarray(max_errors, dtype=float)
    bad = np.where(np.isfinite(err), err, np.inf)          # a NaN error counts as the worst
    # The empirical quantile (the smallest value with at least p % of the
    # cases at or below it): no interpolation, so an inf stays an inf.
    pcts = tuple((p, float(v)) for p, v in zip(PERCENTILES, np.percentile(bad, PERCENTILES, method="inverted_cdf"))) \
        + ((100, float(np.max(bad))),)
    # The WORST largest, ties in run order (a stable argsort's first WORST),
    # from the few at or above the WORST-th largest value: no sort of 10^6.
    top = min(WORST, n)
    cut = np.partition(bad, n - top)[n - top]
    cand = np.flatnonzero(bad >= cut)
    order = cand[np.argsort(-bad[cand], kind="stable")][:WORST]
    worst = tuple((case_ids[int(i)], float(err[i])) for i in order)
    need = percentile / 100.0
    ok = k / n >= need and (confidence is None or lower >= need)
    return FamilyStatistics(family, percentile, confidence, n, k, k / n, interval,
                            lower if confidence is not None else None, pcts, worst, bool(ok), model, kind,
                            compute_s=float(compute_s))
