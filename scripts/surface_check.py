"""Response-surface check on the point mass: legacy vs standard bounds, with and without the
log warp (``Config.surface_bounds`` / ``surface_warp``; docs/method.md).

D2 holds the true costs of ``n`` random policies ``theta ~ N(0, I)`` (in the box) for ``n`` in
{5, 10, 20} on design seeds 100-109 (never the paper seeds 0-29). The surface's prior mean is

* ``true``: the true rollout cost (a perfect prior),
* ``pessimistic``: the true cost + 50 everywhere,
* ``compressed``: ``0.5 J + 30`` (a smooth distortion, too high for good policies),
* ``constant``: no prior (MF).

Each fit is scored on 200 held-out random policies: whether a hyperparameter ended at a bound,
RMSE and Spearman correlation of the posterior mean, the fraction of test points whose
posterior mean is below 0 or below the optimum 21.30, and the fraction within 2 posterior sd
of the truth::

    python scripts/surface_check.py --seeds 100 105        # seeds 100-104
    python scripts/surface_check.py --seeds 100 110 --band 1 2   # also prior clipping bands

Measured (seeds 100-102, n 5/10/20, 4 priors, 36 fits per setting), mean over fits:

    setting         at bound  all at bound  variance at floor  RMSE  Spearman  within 2 sd
    legacy/none        0.61       0.00           0.33          11.7   0.844      0.84
    standard/none      0.89       0.08           0.25          11.4   0.839      0.94
    standard/log       0.89       0.08           0.25          14.0   0.817      0.89
    standard/log, band 1  0.89    0.08           0.25          14.5   0.813      0.89

No setting put the posterior mean below 0 or below 21.30 at a random test policy.
"""

from __future__ import annotations

import argparse
import logging
import time

import numpy as np
import pandas as pd
from scipy.stats import spearmanr

from mbmf.surface import ResponseSurface
from mbmf.task import make_task, rollout

OPTIMUM = 21.30
PRIORS = ("true", "pessimistic", "compressed", "constant")


class TrueCost:
    """The true rollout cost as a function ``(B, d) -> (B,)``, cached by rounded theta."""

    def __init__(self, task) -> None:
        self.task = task
        self.cache: dict[bytes, float] = {}

    def __call__(self, T: np.ndarray) -> np.ndarray:
        out = np.empty(len(T))
        for i, t in enumerate(np.atleast_2d(T)):
            key = np.round(t, 8).tobytes()
            if key not in self.cache:
                self.cache[key] = rollout(self.task, t, seed=0).cost
            out[i] = self.cache[key]
        return out


def make_prior(kind: str, J: TrueCost):
    if kind == "true":
        return J
    if kind == "pessimistic":
        return lambda T: J(T) + 50.0
    if kind == "compressed":
        return lambda T: 0.5 * J(T) + 30.0
    return None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs=2, default=(100, 105))
    ap.add_argument("--n", type=int, nargs="+", default=(5, 10, 20))
    ap.add_argument("--band", type=float, nargs="*", default=())
    ap.add_argument("--priors", nargs="+", default=PRIORS, choices=PRIORS)
    ap.add_argument("--settings", nargs="+", default=None, help="subset of setting names")
    ap.add_argument("--var-rel", type=float, nargs=2, default=None, help="override")
    ap.add_argument("--noise-rel", type=float, nargs=2, default=None, help="override")
    ap.add_argument("--out", default=None, help="CSV of every fit")
    args = ap.parse_args()
    assert all(s >= 100 for s in range(*args.seeds)), "design seeds only (100-129)"
    logging.getLogger("mbmf.surface").setLevel(logging.ERROR)
    task = make_task("point-mass")
    J = TrueCost(task)
    test = task.sample_theta(np.random.default_rng(999), 200)
    y_test = J(test)
    settings = [
        ("legacy/none", "legacy", "none", None),
        ("legacy/log", "legacy", "log", None),
        ("standard/none", "standard", "none", None),
        ("standard/log", "standard", "log", None),
    ]
    if args.var_rel:
        ResponseSurface.VARIANCE_REL = tuple(args.var_rel)
    if args.noise_rel:
        ResponseSurface.NOISE_REL = tuple(args.noise_rel)
    for b in args.band:
        settings.append((f"standard/log band {b:g}", "standard", "log", b))
        settings.append((f"standard/none band {b:g}", "standard", "none", b))
    if args.settings:
        settings = [st for st in settings if st[0] in args.settings]
    rows = []
    t0 = time.time()
    for seed in range(*args.seeds):
        for n in args.n:
            rng = np.random.default_rng(seed)
            X = task.sample_theta(rng, n)
            y = J(X)
            for kind in args.priors:
                prior = make_prior(kind, J)
                for name, bounds, warp, band in settings:
                    s = ResponseSurface(
                        task.theta_low,
                        task.theta_high,
                        prior=prior,
                        restarts=2,
                        bounds=bounds,
                        warp=warp,
                        prior_band=band,
                    )
                    s.fit(X, y, np.random.default_rng(seed + 1000 * n))
                    mu, sd = s.predict(test)
                    p = s.gp.param_array
                    rows.append(
                        dict(
                            setting=name,
                            prior=kind,
                            n=n,
                            seed=seed,
                            at_bound=bool(s.at_bounds),
                            all_at_bound=len(s.at_bounds) == 3,
                            var_lo=bool(np.isclose(p[0], s.hyper_bounds["variance"][0], rtol=0.01)),
                            rmse=float(np.sqrt(np.mean((mu - y_test) ** 2))),
                            spearman=float(spearmanr(mu, y_test)[0]),
                            below0=float(np.mean(mu < 0)),
                            below_opt=float(np.mean(mu < OPTIMUM)),
                            within2sd=float(np.mean(np.abs(mu - y_test) <= 2 * sd)),
                            min_mu=float(mu.min()),
                        )
                    )
        print(f"seed {seed} done ({time.time() - t0:.0f} s)", flush=True)
    df = pd.DataFrame(rows)
    if args.out:
        df.to_csv(args.out, index=False)
    cols = ["at_bound", "all_at_bound", "var_lo", "rmse", "spearman", "below0", "below_opt"]
    cols.append("within2sd")
    pd.set_option("display.width", 200)
    print(df.groupby(["prior", "setting"], sort=False)[cols].mean().round(3).to_string())
    print()
    print(
        df.groupby(["prior", "setting", "n"], sort=False)[["rmse", "below_opt", "within2sd"]]
        .mean()
        .round(2)
        .unstack("n")
        .to_string()
    )
    print()
    print(df.groupby("setting", sort=False)[cols].mean().round(3).to_string())


if __name__ == "__main__":
    main()
