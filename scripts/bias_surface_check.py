"""Why does MBMF with the obstacle-blind model stop short of the optimum? (issue 14)

For each stored point-mass trial of MBMF (F=10) with the obstacle-blind model, the response
surface of its last iteration is fitted again exactly as the trial fitted it (the same data
``D2``, the same prior ``J_L``, the same random stream: ``mbmf.loop.TrialState``), and the
acquisition's search is run on it again; its proposal is compared with the stored one (the
replay check). Then the surface is read at three policies:

* ``optimum``: the optimal policy (``mbmf.paper.optimal_policy``, J = 21.30);
* ``best``: the trial's best policy;
* ``proposal``: the policy the last iteration proposed (the acquisition's maximiser).

At each: the real cost ``J``, the prior ``J_L``, the surface's posterior (median and
68% half-width in cost units) and its log expected improvement (the acquisition). If the
optimum's log EI is above the proposal's, the surface would go there and the search did
not find it (the acquisition's optimiser stops MBMF); if below, the surface itself does
not expect the optimum to improve (the surface stops it, e.g. the prior or the residual
learnt from contact policies nearby).

    python scripts/bias_surface_check.py                  # every stored design seed
    python scripts/bias_surface_check.py --seeds 100 105  # seeds 100-104
"""

from __future__ import annotations

import argparse

import numpy as np
import pandas as pd

from mbmf.acquisition import log_expected_improvement
from mbmf.config import Config, preset_settings
from mbmf.loop import TrialState
from mbmf.model_cost import ModelCost
from mbmf.models.simulator import SimulatorDynamics
from mbmf.paper import PAPER, optimal_policy
from mbmf.results import ResultStore


def _surface_of_last_iteration(config: Config, records) -> tuple[TrialState, object, int]:
    """The trial's state before its last proposal and the surface that proposal came from."""
    state = TrialState(config)
    state.J_L = ModelCost(state.task, state.model, state.noise)
    last = records[-1]
    state.D2_theta = [np.asarray(r.theta, float) for r in records[:-1]]
    state.D2_cost = [float(r.cost) for r in records[:-1]]
    surface = state._fit_surface(last.phase, last.iteration)
    return state, surface, last.iteration


def check_trial(config: Config, result, theta_opt: np.ndarray) -> list[dict]:
    """One row per policy read (optimum, best, proposal, replayed) of one stored trial."""
    records = result.records
    state, surface, it = _surface_of_last_iteration(config, records)
    replayed = state._maximise_acquisition(surface, it)
    stored = np.asarray(records[-1].theta, float)
    best = min(records, key=lambda r: r.cost)
    points = {
        "optimum": theta_opt,
        "best": np.asarray(best.theta, float),
        "proposal": stored,
        "replayed": np.clip(replayed, state.task.theta_low, state.task.theta_high),
    }
    thetas = np.stack(list(points.values()))
    U = surface.to_unit(thetas)
    mu, sd = surface.predict_unit(U)
    log_ei = log_expected_improvement(mu, sd, surface.y_best)
    med, half = surface.predict(thetas)
    prior = np.asarray(state.J_L(thetas), float)
    oracle = SimulatorDynamics(config.task, name="oracle")
    true = oracle.rollout_costs(
        state.task, thetas, np.zeros((state.task.horizon, 1, oracle.state_dim))
    )
    true = np.asarray(true, float).reshape(len(thetas), -1).mean(axis=1)
    ell = float(np.ravel(surface.gp.kern.lengthscale)[0])
    data = np.stack(state.D2_theta)
    D = np.sqrt(((U[:, None, :] - surface.to_unit(data)[None]) ** 2).sum(-1))
    residual = np.asarray(state.D2_cost) - np.asarray(state.J_L(data), float)
    off = np.abs(residual) > 1.0  # the prior wrong by more than 1: the mass met a cylinder
    rows = []
    for i, name in enumerate(points):
        rows.append(
            {
                "seed": config.seed,
                "policy": name,
                "J": true[i],
                "J_L": prior[i],
                "surface": med[i],
                "surface_68": half[i],
                "log_ei": log_ei[i],
                "nearest_data": D[i].min(),
                "lengthscale": ell,
                "n_data": len(residual),
                "data_off": int(off.sum()),
                "data_residual": float(np.median(residual[off])) if off.any() else 0.0,
                "replay_gap": float(
                    np.abs(surface.to_unit(replayed) - surface.to_unit(stored)).max()
                ),
            }
        )
    return rows


def main() -> None:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--seeds", type=int, nargs=2, default=(100, 130), metavar=("FIRST", "STOP"))
    p.add_argument("--preset", default="paper")
    args = p.parse_args()
    store = ResultStore()
    task = "point-mass"
    settings = {"iterations": PAPER[task].iterations, **preset_settings(args.preset)}
    theta_opt = np.asarray(optimal_policy(task, store=store).theta, float)
    rows = []
    for seed in range(*args.seeds):
        config = Config(
            task=task, method="mbmf", F=10, model="obstacle-blind", seed=seed, **settings
        )
        result = store.load(config)
        if result is None:
            continue
        rows += check_trial(config, result, theta_opt)
        print(f"seed {seed} done", flush=True)
    frame = pd.DataFrame(rows)
    pd.set_option("display.width", 160)
    print(frame.round(3).to_string(index=False))
    opt = frame[frame["policy"] == "optimum"].set_index("seed")
    prop = frame[frame["policy"] == "proposal"].set_index("seed")
    below = int((opt["log_ei"] < prop["log_ei"]).sum())
    print(
        f"\n{len(opt)} trials. At the optimum the prior is off by "
        f"{(opt['J_L'] - opt['J']).abs().median():.2f} (median |J_L - J|) and the surface "
        f"puts the cost {np.median(opt['surface'] - opt['J']):+.2f} above it (median); "
        f"its log EI is below the last proposal's in {below} of {len(opt)} trials "
        f"(median difference {np.median(opt['log_ei'] - prop['log_ei']):+.2f}); the "
        f"replayed proposal is the stored one in "
        f"{int((prop['replay_gap'] < 1e-6).sum())} of {len(prop)} (max unit-cube gap "
        f"{prop['replay_gap'].max():.2g}). The prior is off by more than 1 at "
        f"{opt['data_off'].median():.0f} of the {opt['n_data'].iloc[0]} data points (median "
        "over trials), "
        f"by {opt['data_residual'].median():+.1f} there (median)."
    )


if __name__ == "__main__":
    main()
