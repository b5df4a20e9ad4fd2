"""What reproducibility a trial promises, and the checks of it.

A trial is deterministic on one machine: every random number comes from its seed and BLAS
runs on one thread (:func:`mbmf.loop.run_trial`). Across machines its floating-point bits
depend on the numerics underneath (numpy and its SIMD dispatch, the BLAS build and the
kernel it picks for the CPU, MuJoCo), and a BO trial amplifies a difference of 1e-15 into
another proposal at its first near tie. So the package promises two things:

* **the same numerics** (equal :func:`fingerprint`): a re-run is bit-identical;
* **other numerics**: a re-run agrees to round-off up to its first decision, the first
  optimisation of the trial (:func:`first_decision`): the initial rollouts agree (relative
  1e-9; measured: bit-identical between an Intel and an AMD machine). The first decision
  itself already parts: the first dynamics model's fit (restarts of a non-convex marginal
  likelihood) gives a ``J_L`` at the stored first proposal that differs by 5e-5 to 1e-1
  relative between those machines (0.0004 to 2.9 of its Monte-Carlo standard error), and a
  BO trial's first surface fit is a near tie in the same way. After it only the statistics
  over trials carry over: the tables within their standard errors. ``mbmf verify`` re-runs
  stored trials and reports how many are identical and the paired difference of the final
  cost.

Every stored trial carries the fingerprint of the machine that computed it (``"numerics"``
in its document; trials stored before 0.2.0 have none and count as other numerics).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mbmf.fingerprint import fingerprint, same_numerics

__all__ = [
    "FirstDecision",
    "VerifyReport",
    "first_decision",
    "fingerprint",
    "same_numerics",
    "verify",
]


@dataclass(frozen=True)
class FirstDecision:
    """A re-run against a stored trial up to its first decision (:func:`first_decision`)."""

    initial_cost_error: float
    """Largest relative difference of the initial policies' costs (0: identical)."""
    initial_theta_equal: bool
    """Whether the initial policies are the same numbers."""
    model_cost_error: float
    """Relative difference of ``J_L`` at the stored first proposal: the stored value against
    the re-fitted first model's (NaN for a method without a model before its first
    proposal: MF, random search). Reported, not part of :meth:`agrees`: the model fit is
    the first decision, where machines part."""

    def agrees(self, rtol: float = 1e-9) -> bool:
        """The initial rollouts agree to round-off (``rtol`` relative), the policies exactly."""
        return self.initial_theta_equal and not self.initial_cost_error > rtol


def _relative(a: np.ndarray, b: np.ndarray) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    scale = np.maximum(np.maximum(np.abs(a), np.abs(b)), np.finfo(float).tiny)
    return float(np.max(np.abs(a - b) / scale)) if a.size else 0.0


def first_decision(stored) -> FirstDecision:
    """Re-run a stored trial (:class:`mbmf.loop.TrialResult`) up to its first decision:
    its initial rollouts, and for a model-based method the first dynamics model (fitted on
    them, Algorithm 1 lines 1-5) and its ``J_L`` at the stored first proposal, which is
    what the stored record of iteration 1 holds.

    The model-based part runs :func:`mbmf.loop.first_model_cost`; compared against the
    stored trial these are the computations whose results do not depend on a near tie, so
    they agree to round-off on any IEEE machine.
    """
    from mbmf.loop import first_model_cost, run_trial

    config = stored.config
    short = run_trial(config.replace(iterations=1, method="random"), blas_threads=1)
    n = config.n_init
    init_stored, init_new = stored.records[:n], short.records[:n]
    theta_equal = all(a.theta == b.theta for a, b in zip(init_stored, init_new, strict=True))
    cost_error = _relative([r.cost for r in init_stored], [r.cost for r in init_new])
    model_error = float("nan")
    first = stored.records[n]
    if config.uses_model and np.isfinite(first.model_cost):
        jl = first_model_cost(config, np.asarray(first.theta)[None, :])[0]
        model_error = _relative([first.model_cost], [jl])
    return FirstDecision(cost_error, theta_equal, model_error)


@dataclass(frozen=True)
class VerifyReport:
    """Stored trials re-run here (:func:`verify`)."""

    label: str
    """``"point-mass MB"``."""
    n: int
    """Trials re-run."""
    same_numerics: int
    """Of them, stored with this machine's fingerprint."""
    identical: int
    """Re-runs whose records equal the stored ones (timings aside)."""
    identical_same: int
    """Of the identical ones, those with this machine's fingerprint."""
    initial_agree: int
    """Re-runs whose initial rollouts agree with the stored ones to round-off."""
    difference: float
    """Mean over the trials of the final best cost, re-run minus stored."""
    difference_se: float
    """Its standard error (NaN for one trial)."""

    @property
    def as_promised(self) -> bool:
        """Every trial of this machine's numerics identical, every other one agreeing to its
        first decision."""
        return self.identical_same == self.same_numerics and self.initial_agree == self.n

    def text(self) -> str:
        """The report, a line each."""
        other = self.n - self.same_numerics
        verdict = "as promised" if self.as_promised else "NOT as promised"
        return "\n".join(
            [
                f"{self.label}: {self.n} stored trial(s) re-run here",
                f"  stored on this machine's numerics: {self.same_numerics}; "
                f"on other or unrecorded numerics: {other}",
                f"  identical records: {self.identical}/{self.n} "
                f"({self.identical_same}/{self.same_numerics} of this machine's)",
                f"  initial rollouts agreeing to round-off: {self.initial_agree}/{self.n}",
                f"  final best cost, re-run - stored: {self.difference:+.2f} ± "
                f"{self.difference_se:.2f} (mean ± SE over {self.n} seeds)",
                f"  {verdict}: bit-identical where the numerics are the same, "
                "round-off agreement up to the first decision elsewhere",
            ]
        )


def verify(stored: list, *, jobs: int = 1, rerun=None) -> VerifyReport:
    """Re-run stored trials (:class:`mbmf.loop.TrialResult`, one configuration over seeds)
    from scratch, store nothing, and compare: how many are identical, whether those on this
    machine's numerics are, whether the others agree up to their first decision (the
    initial rollouts, relative 1e-9), and the paired difference of the final best cost.

    Args:
        stored: the stored trials.
        jobs: processes (joblib's loky backend; 1 runs here).
        rerun: the function that re-runs a configuration (default
            :func:`mbmf.loop.run_trial`; tests perturb it).
    """
    from joblib import Parallel, delayed

    from mbmf.loop import run_trial
    from mbmf.results import comparable

    if not stored:
        raise ValueError("no stored trials to verify")
    rerun = run_trial if rerun is None else rerun
    configs = [t.config for t in stored]
    if jobs == 1:
        new = [rerun(c) for c in configs]
    else:
        new = Parallel(n_jobs=jobs, backend="loky")(delayed(rerun)(c) for c in configs)
    same = [same_numerics(t.numerics) for t in stored]
    equal = [comparable(a) == comparable(b) for a, b in zip(stored, new, strict=True)]
    agree = 0
    for a, b in zip(stored, new, strict=True):
        n = a.config.n_init
        thetas = all(x.theta == y.theta for x, y in zip(a.records[:n], b.records[:n], strict=True))
        error = _relative([r.cost for r in a.records[:n]], [r.cost for r in b.records[:n]])
        agree += bool(thetas and not error > 1e-9)
    d = np.array([b.final_cost - a.final_cost for a, b in zip(stored, new, strict=True)])
    se = float(np.std(d, ddof=1) / np.sqrt(len(d))) if len(d) > 1 else float("nan")
    cfg = configs[0]
    return VerifyReport(
        label=f"{cfg.task} {cfg.label}",
        n=len(stored),
        same_numerics=sum(same),
        identical=sum(equal),
        identical_same=sum(e and s for e, s in zip(equal, same, strict=True)),
        initial_agree=agree,
        difference=float(np.mean(d)),
        difference_se=se,
    )
