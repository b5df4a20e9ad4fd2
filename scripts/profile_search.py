"""Profile one MBMF acquisition search (DIRECT over EI, prior mean J_L) on the point mass.

    python scripts/profile_search.py [--iterations 12]

Rebuilds the dynamics data of the first ``3 + iterations`` policies of the stored MBMF (F=10)
trial of seed 0 (by running them on the simulator), fits the dynamics model and the response
surface as the loop does, then profiles one search: the number of J_L evaluations, the batch
sizes DIRECT asks for, and the functions the time goes to. One BLAS thread, like the sweeps.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import time

import numpy as np
from threadpoolctl import threadpool_limits

from mbmf.acquisition import propose
from mbmf.config import Config
from mbmf.model_cost import ModelCost, draw_common_noise
from mbmf.models import GPDynamics
from mbmf.results import ResultStore
from mbmf.surface import ResponseSurface
from mbmf.task import make_task, rollout
from mbmf.types import Transitions


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--iterations", type=int, default=12, help="iterations of data (default 12)")
    a = p.parse_args()
    cfg = Config(task="point-mass", method="mbmf", F=10, seed=0)
    stored = ResultStore().load(cfg)
    if stored is None:
        p.error("the MBMF (F=10) point-mass trial of seed 0 is not stored")
    if not 1 <= a.iterations <= cfg.iterations:
        p.error(f"--iterations must be between 1 and {cfg.iterations}; got {a.iterations}")
    task = make_task(cfg.task)
    records = stored.records[: cfg.n_init + a.iterations]
    thetas = np.stack([np.asarray(r.theta) for r in records])
    costs = np.array([r.cost for r in records])
    with threadpool_limits(limits=1, user_api="blas"):
        data = Transitions.concatenate(
            [rollout(task, th, seed=cfg.seed).transitions() for th in thetas]
        )
        model = GPDynamics(max_points=cfg.gp_max_points, restarts=0, inducing=cfg.gp_inducing)
        t0 = time.perf_counter()
        model.fit(data, np.random.default_rng(0))
        print(f"dynamics fit on {len(data)} transitions: {time.perf_counter() - t0:.2f} s")
        noise = draw_common_noise(
            np.random.default_rng(1), task.horizon, cfg.n_particles, task.state_dim
        )
        jl = ModelCost(task, model, noise)
        sizes: list[int] = []
        propagate = jl._propagate_chunked

        def counted(batch: np.ndarray):
            sizes.append(batch.shape[0])
            return propagate(batch)

        jl._propagate_chunked = counted
        surface = ResponseSurface(task.theta_low, task.theta_high, prior=jl, restarts=2)
        t0 = time.perf_counter()
        surface.fit(thetas, costs, np.random.default_rng(2))
        print(f"surface fit: {time.perf_counter() - t0:.2f} s")
        profile = cProfile.Profile()
        t0 = time.perf_counter()
        profile.enable()
        propose(surface, cfg.direct_maxfun)
        profile.disable()
        t_search = time.perf_counter() - t0
    print(
        f"search: {t_search:.2f} s, {jl.n_evaluations} J_L in {len(sizes)} calls, policies "
        f"per call min {min(sizes)}, median {int(np.median(sizes))}, mean "
        f"{np.mean(sizes):.1f}, max {max(sizes)} ({cfg.n_particles} particles each)"
    )
    pstats.Stats(profile).sort_stats("tottime").print_stats(10)


if __name__ == "__main__":
    main()
