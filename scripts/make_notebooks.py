"""Write the notebooks of ``notebooks/`` (unexecuted) from the cells below.

    python scripts/make_notebooks.py [--trials N] [--only NAME ...]
    python -m mbmf reproduce --no-sweep      # then execute them against the stored results

The notebooks are the package's face and are committed executed; this script keeps their
structure uniform (a title, a ``parameters`` cell, one check-and-load cell, the figure, a
few sentences). Edit the cells here and rerun it rather than editing a notebook by hand.
``--trials`` is the committed default of every notebook's ``trials`` parameter: the number
of trials per configuration held by the committed results (the paper: 30).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

from mbmf.paper import FIGURES

ROOT = Path(__file__).resolve().parent.parent

IMPORTS = """\
%matplotlib inline
from mbmf import notebook, plots"""

TRIALS_NOTE = (
    "`trials` is the number of trials per configuration (seeds `seed` .. `seed + trials - 1`); "
    "the paper used 30. Trials that are not stored are computed (with a progress bar) and "
    "stored, so any setting works: `papermill {nb} out.ipynb {example}`."
)
SHOWN = 'print(notebook.shown_set(p["version"], p["preset"]))\n'
"""The first line of every notebook's description of its results: which result set it shows
(``version``, the package version the trials were computed by, and the preset)."""
COMPUTED_NOTE = (
    "Trials that are not stored are computed (with a progress bar) and stored, so any setting "
    "works: `papermill {nb} out.ipynb {example}`."
)


def _paper(figure: str, *names: str) -> dict[str, str]:
    """The notebook's default parameters ``names`` as source text: the paper's settings of
    ``figure`` (:data:`mbmf.paper.FIGURES`, which also names the saved figure)."""
    values = {n: FIGURES[figure][n] for n in names}
    return {n: repr(list(v)) if isinstance(v, tuple) else repr(v) for n, v in values.items()}


def _parameters(params: dict) -> nbformat.NotebookNode:
    cell = new_code_cell("\n".join(f"{k} = {v}" for k, v in params.items()))
    cell.metadata["tags"] = ["parameters"]
    return cell


def _load(source: str) -> nbformat.NotebookNode:
    """The cell that loads (or computes) the results: its only output is the progress bar of
    what had to be computed, which nbval does not compare."""
    cell = new_code_cell(source)
    cell.metadata["tags"] = ["nbval-ignore-output"]
    return cell


def _results_call(task: str, trials: str, seed: str = 'p["seed"]') -> str:
    return (
        f"frame = notebook.results(\n    {task}, labels, trials={trials}, "
        f'iterations=p["iterations"], seed={seed},\n    preset=p["preset"], version=p["version"], '
        'jobs=p["jobs"],\n)'
    )


def curves(fig: str, title: str, about: str, labels: str, band: bool, trials: str, *extra) -> list:
    params = {**_paper(fig, "task"), "trials": trials}
    params.update(_paper(fig, "iterations", "seed", *extra, "preset", "version"))
    params["jobs"] = "1"
    check_args = ", ".join(f"{k}={k}" for k in params)
    band_arg = "" if band else ", band=False"
    return [
        new_markdown_cell(f"# {title}\n\n{about}"),
        _parameters(params),
        new_code_cell(f"{IMPORTS}\n\np = notebook.check(\n    {check_args}\n)\nlabels = {labels}"),
        _load(_results_call('p["task"]', 'p["trials"]')),
        new_code_cell(SHOWN + "print(notebook.describe(frame))"),
        new_code_cell(
            "title = f\"{p['task']}, {p['trials']} trials per configuration\"\n"
            f"fig = plots.learning_curves(frame, labels, title=title{band_arg})\n"
            f'plots.save(fig, notebook.figure_name("{fig}", p))\n'
            "fig"
        ),
        new_markdown_cell(
            "The final best cost of each configuration (mean, standard deviation over trials, "
            "number of trials):"
        ),
        new_code_cell("notebook.final_costs(frame)"),
    ]


LEARNING = (
    "The cost of the best policy run so far against the iteration (one iteration is one "
    "execution on the real system; iteration 0 is the best of the three initial policies "
    "that every method of a trial shares)."
)
K_TITLE, F_TITLE = "switching point K of MB+MF", "prior update frequency F of MBMF"
LEARNING_CURVES = [  # figure, title, what the paper's figure shows, labels, papermill example
    (
        "fig1",
        "Figure 1: point mass, learning curves",
        "MF, MB, MB+MF (K) and MBMF (F), as the paper's Fig. 1 (Section 6.2).",
        '["MF", "MB", f"MB+MF (K={p[\'K\']})", f"MBMF (F={p[\'F\']})", "Random"]',
        "-p F 5",
    ),
    (
        "fig3",
        "Figure 3: arm push, learning curves",
        "MBMF (F), MB+MF (K), MB and MF, as the paper's Fig. 3 (Section 6.3; 20 iterations).",
        '[f"MBMF (F={p[\'F\']})", f"MB+MF (K={p[\'K\']})", "MB", "MF", "Random"]',
        "-p F 10",
    ),
]
SWEEPS = [  # figure, title, the swept parameter
    ("fig5", f"Figure 5: point mass, {K_TITLE}", "Ks"),
    ("fig6", f"Figure 6: point mass, {F_TITLE}", "Fs"),
    ("fig7", f"Figure 7: arm push, {K_TITLE}", "Ks"),
    ("fig8", f"Figure 8: arm push, {F_TITLE}", "Fs"),
]


def notebooks(trials: int) -> dict[str, list]:
    t, t_bias = str(trials), str(FIGURES["bias"]["trials"])
    nbs = {}
    for fig, title, shows, labels, example in LEARNING_CURVES:
        nbs[fig] = curves(
            fig,
            title,
            f"{LEARNING} Mean over trials with a band of one standard deviation, for {shows}"
            "\n\n" + TRIALS_NOTE.format(nb=f"notebooks/{fig}.ipynb", example=example),
            labels,
            True,
            t,
            "F",
            "K",
        )
    for fig, title, name in SWEEPS:
        what = (
            "switching points K (MB for K iterations, then BO from every cost seen)"
            if name == "Ks"
            else "model-refit periods F (the prior J_L is redefined every F iterations)"
        )
        method = "MB+MF" if name == "Ks" else "MBMF"
        nbs[fig] = curves(
            fig,
            title,
            f"{LEARNING} The mean over trials for different {what}, with MF and MB for "
            "reference, as the paper's appendix figure of the same number.\n\n"
            + TRIALS_NOTE.format(nb=f"notebooks/{fig}.ipynb", example=f"-y '{name}: [2, 8]'"),
            f'["MF", "MB", *[f"{method} ({name[0]}={{v}})" for v in p["{name}"]]]',
            False,
            t,
            name,
        )
    nbs["fig2"] = [
        new_markdown_cell(
            "# Figure 2: point mass, trajectories of the learned controllers\n\n"
            "For `panels` trials (seeds `seed` .. `seed + panels - 1`; the paper shows four), "
            "the path of the best policy that MB, MF and MBMF (F) found in `iterations` "
            "iterations, run on the real system, with the obstacles at their true positions "
            "(the learners never observe them) and the optimal trajectory: a policy search on "
            "the true simulator with `budget` rollouts (`mbmf.paper.optimal_policy`), as "
            "the paper's Fig. 2.\n\n"
            + COMPUTED_NOTE.format(nb="notebooks/fig2.ipynb", example="-p F 5")
        ),
        _parameters(
            {
                "panels": "4",
                **_paper("fig2", "iterations", "seed", "F", "budget", "preset", "version"),
                "jobs": "1",
            }
        ),
        new_code_cell(
            f"{IMPORTS}\nfrom mbmf.paper import optimal_policy\n\n"
            "p = notebook.check(\n    panels=panels, iterations=iterations, seed=seed, F=F, "
            "budget=budget,\n    preset=preset, version=version, jobs=jobs,\n)\n"
            'labels = ["MB", "MF", f"MBMF (F={p[\'F\']})"]'
        ),
        _load(
            _results_call('"point-mass"', 'p["panels"]')
            + '\noptimal = optimal_policy(\n    "point-mass", budget=p["budget"], '
            'store=notebook.result_store(p["version"]), verbose=True,\n)'
        ),
        new_code_cell(
            SHOWN + "print(notebook.describe(frame))\n"
            "print(f\"optimal policy ({p['budget']} rollouts on the true system): "
            'J = {optimal.cost:.2f}")'
        ),
        new_code_cell(
            'seeds = range(p["seed"], p["seed"] + p["panels"])\n'
            "policies = plots.best_policies(frame, labels, seeds)\n"
            "fig = plots.trajectories_figure(\n"
            '    "point-mass", policies, optimal.theta,\n'
            '    titles=[f"Trial (seed {s})" for s in seeds],\n'
            ")\n"
            'plots.save(fig, notebook.figure_name("fig2", p))\n'
            "fig"
        ),
        new_markdown_cell("The cost J of each trial's best policy (rows: trials by seed):"),
        new_code_cell('frame.groupby(["seed", "label"])["cost"].min().unstack()[labels].round(2)'),
    ]
    nbs["fig4"] = [
        new_markdown_cell(
            "# Figure 4: arm push, filmstrips\n\n"
            "`n_frames` MuJoCo frames (the paper: six), evenly spaced over one episode, of the "
            "best policy that MBMF (F) and MB found in one trial (`trial` is its seed), rendered "
            "off-screen (`MUJOCO_GL=egl`, or `osmesa`), as the paper's Fig. 4. The box (red) is "
            "to be pushed to the goal (green).\n\n"
            + COMPUTED_NOTE.format(nb="notebooks/fig4.ipynb", example="-p trial 3")
        ),
        _parameters(
            {
                **_paper("fig4", "trial", "iterations", "F", "n_frames", "preset", "version"),
                "jobs": "1",
            }
        ),
        new_code_cell(
            f"{IMPORTS}\n\n"
            "p = notebook.check(\n    trial=trial, iterations=iterations, F=F, n_frames=n_frames, "
            "preset=preset,\n    version=version, jobs=jobs,\n)\n"
            'labels = [f"MBMF (F={p[\'F\']})", "MB"]'
        ),
        _load(_results_call('"arm-push"', "1", seed='p["trial"]')),
        new_code_cell(
            SHOWN + "print(notebook.describe(frame))\n"
            'policies = plots.best_policies(frame, labels, [p["trial"]])\n'
            "for label in labels:\n"
            '    best = frame[frame["label"] == label]["cost"].min()\n'
            '    print(f"{label}: best cost J = {best:.2f}")'
        ),
        new_code_cell(
            "fig = plots.filmstrip_figure(\n"
            '    {label: policies[label][0] for label in labels}, "arm-push", '
            'n_frames=p["n_frames"]\n'
            ")\n"
            'plots.save(fig, notebook.figure_name("fig4", p))\n'
            "fig"
        ),
    ]
    for number in (1, 2):
        task, iterations = (FIGURES[f"table{number}"][k] for k in ("task", "iterations"))
        nbs[f"table{number}"] = [
            new_markdown_cell(
                f"# Table {number}: {task}, final best cost\n\n"
                f"Mean and standard deviation over trials of the best cost after "
                f"{iterations} iterations, every configuration of the paper, ours beside the "
                f"paper's Table {number}. Our simulator differs from the paper's, so the "
                "absolute numbers differ; below the table, the paper's claims checked on our "
                "results (`mbmf.analysis.claims` says how each is decided).\n\n"
                + TRIALS_NOTE.format(nb=f"notebooks/table{number}.ipynb", example="-p trials 30")
            ),
            _parameters(
                {
                    **_paper(f"table{number}", "task"),
                    "trials": t,
                    **_paper(f"table{number}", "iterations", "seed", "preset", "version"),
                    "jobs": "1",
                }
            ),
            new_code_cell(
                f"{IMPORTS}\n"
                "from mbmf.analysis import claims, model_bias, paired_differences, results_table\n"
                "from mbmf.paper import PAPER, PAPER_TRIALS\n\n"
                "p = notebook.check(\n    task=task, trials=trials, iterations=iterations, "
                "seed=seed, preset=preset,\n    version=version, jobs=jobs,\n)\n"
                'spec = PAPER[p["task"]]\n'
                'labels = ["MF", "MB"]\n'
                'labels += [f"MB+MF (K={k})" for k in spec.K if k < p["iterations"]]\n'
                'labels += [f"MBMF (F={f})" for f in spec.F]\n'
                'labels += ["Random"]  # random search: the reference row'
            ),
            _load(_results_call('p["task"]', 'p["trials"]')),
            new_code_cell(SHOWN + "print(notebook.describe(frame))"),
            new_code_cell('results_table(frame, p["task"])[["label", "ours", "n", "paper"]]'),
            new_markdown_cell(
                "Every trial's final best cost (dots) and the mean +- standard deviation (bars):"
            ),
            new_code_cell(
                'fig = plots.final_costs_figure(frame, p["task"])\n'
                f'plots.save(fig, notebook.figure_name("table{number}", p))\n'
                "fig"
            ),
            new_code_cell(
                'if p["trials"] < PAPER_TRIALS:\n'
                "    print(f\"{p['trials']} trials per configuration (the paper: {PAPER_TRIALS}): "
                'the verdicts below are provisional.")\n'
                'for claim in claims(frame, p["task"]):\n'
                '    verdict = "holds" if claim.holds else "does NOT hold"\n'
                '    print(f"{claim.claim}: {verdict} ({claim.evidence})")'
            ),
            new_markdown_cell(
                "How far the model-based cost was from the true one where the model-based "
                "methods went (`mbmf.analysis.model_bias`): over every policy proposed with "
                "a dynamics model, the error `J_L(theta') - J(theta')` (median and mean), its "
                "median size, and the share of proposals where the model was optimistic "
                "(`J_L < J`). MF has no model; MB+MF's rows are its first K (MB) iterations."
            ),
            new_code_cell('model_bias(frame).drop(columns="task").set_index("label").round(2)'),
            new_markdown_cell(
                "Each method against MB on the same seeds (`mbmf.analysis."
                "paired_differences`): trials with the same seed share their initial policies, "
                "so the per-seed difference is free of the seed-to-seed spread in the table "
                "above. `final` is the mean difference of the final best cost, `curve` that of "
                "the best cost averaged over the iterations (the area between the learning "
                "curves); `_se` are their standard errors over the seeds. Negative: better "
                "than MB."
            ),
            new_code_cell(
                'paired_differences(frame, reference="MB").drop(columns="task")'
                '.set_index("label").round(2)'
            ),
            new_markdown_cell(
                "The same iteration by iteration (`mbmf.plots.paired_figure`): each learning "
                "curve minus MB's on the same seeds, mean +- standard error. Where a band "
                "covers zero, the method and MB are not told apart by these trials."
            ),
            new_code_cell(
                'fig = plots.paired_figure(frame, p["task"], reference="MB")\n'
                f'plots.save(fig, notebook.figure_name("table{number}", p) + "-paired")\n'
                "fig"
            ),
        ]
    nbs["presets"] = [
        new_markdown_cell(
            "# The fast preset against the paper's settings\n\n"
            "Every configuration of Tables 1 and 2, run with the package's default "
            "(paper-scale) settings and with the settings of the preset `compare` "
            "(`mbmf.config.PRESETS`) on the same seeds. The fast preset fits the dynamics "
            "GPs in numpy instead of GPy's optimiser (the same bound and limits), uses 8 "
            "particles for `J_L` instead of 20 and a DIRECT budget of 200 instead of 500, for "
            "every method alike; it reproduces the whole paper in under an hour on two cores "
            "(docs/performance.md). This is version 0.1.0's result set, which holds both "
            "presets: the fast presets of versions 0.2.0, 0.3.0 and 0.3.1 (DIRECT 100 + polish "
            "200 instead of 200 + 600) are not computed, and the figure and table notebooks "
            "show 0.3.1's paper set. "
            "Trials of one method with the same seed share their "
            "initial policies, so the per-seed difference shows what the settings change "
            "beyond the seed-to-seed spread.\n\n"
            + COMPUTED_NOTE.format(nb="notebooks/presets.ipynb", example="-p trials 5")
        ),
        _parameters({"trials": t, **_paper("presets", "seed", "compare", "version"), "jobs": "1"}),
        new_code_cell(
            f"{IMPORTS}\n"
            "import pandas as pd\n\n"
            "from mbmf.analysis import claims, results_table, setting_differences\n"
            "from mbmf.config import preset_settings\n"
            "from mbmf.paper import PAPER\n\n"
            "p = notebook.check(\n    trials=trials, seed=seed, compare=compare, version=version, "
            "jobs=jobs\n)\n"
            "labels = {\n"
            '    task: ["MF", "MB", *[f"MB+MF (K={k})" for k in spec.K], '
            '*[f"MBMF (F={f})" for f in spec.F]]\n'
            "    for task, spec in PAPER.items()\n"
            "}\n"
            'print(notebook.shown_set(p["version"], f"paper and {p[\'compare\']}"))\n'
            "print(f\"{p['compare']} preset: {preset_settings(p['compare'], p['version'])}\")"
        ),
        _load(
            "frames = {\n"
            "    name: pd.concat(\n"
            "        [\n"
            "            notebook.results(\n"
            '                task, labels[task], trials=p["trials"], '
            "iterations=PAPER[task].iterations,\n"
            '                seed=p["seed"], preset=name, version=p["version"], '
            'jobs=p["jobs"],\n'
            "            )\n"
            "            for task in PAPER\n"
            "        ],\n"
            "        ignore_index=True,\n"
            "    )\n"
            '    for name in dict.fromkeys(["paper", p["compare"]])\n'
            "}"
        ),
        new_code_cell(
            "for name, frame in frames.items():\n"
            "    for task in PAPER:\n"
            "        print(f\"{name}: {notebook.describe(frame[frame['task'] == task])}\")"
        ),
        new_markdown_cell(
            "Per configuration (`mbmf.analysis.setting_differences`): `base` and `other` "
            "are the mean final best cost with the paper's settings and with the preset, "
            "`final` the mean over seeds of the per-seed difference (preset minus paper) and "
            "`final_se` its standard error, `curve` and `curve_se` the same for the best cost "
            "averaged over the iterations. Negative: the preset did better."
        ),
        new_code_cell(
            'diffs = setting_differences(frames["paper"], frames[p["compare"]])\n'
            'diffs.set_index(["task", "label"]).round(2)'
        ),
        new_code_cell(
            'fig = plots.setting_figure(diffs, base="paper", other=p["compare"])\n'
            'plots.save(fig, notebook.figure_name("presets", p))\n'
            "fig"
        ),
        new_markdown_cell(
            "The tables with the preset's settings, and the paper's claims checked on them "
            "(as in the table notebooks):"
        ),
        new_code_cell(
            "for task in PAPER:\n"
            '    table = results_table(frames[p["compare"]], task)\n'
            '    print(f"{task}:")\n'
            '    print(table[["label", "ours", "n", "paper"]].to_string(index=False))\n'
            '    for claim in claims(frames[p["compare"]], task):\n'
            '        verdict = "holds" if claim.holds else "does NOT hold"\n'
            '        print(f"  {claim.claim}: {verdict} ({claim.evidence})")'
        ),
    ]
    nbs["bias"] = [
        new_markdown_cell(
            "# When does a model-based prior help? Models of known bias\n\n"
            "MB and MBMF with dynamics models whose bias we control (`mbmf.bias`): the true "
            "simulator (`oracle`, no bias), the point mass without its cylinders "
            "(`obstacle-blind`: exact in free motion, blind to contact, the paper's story), the "
            "arm with the box's mass or friction off by a factor (`box-mass-x2`, ...), and the "
            "learned GPs (`gp`) for reference; MF and random search use no model. Design seeds "
            "(100 on), not the paper's. The bias of a model is the median of "
            "`|J_L(theta') - J(theta')|` over the policies MB and MBMF proposed with it.\n\n"
            "`tasks` are the tasks shown, `models` the models (empty: each task's default, "
            "`mbmf.bias.BIAS_MODELS`), `F` MBMF's period (0: each task's headline F, "
            "`mbmf.bias.BIAS_F`). "
            + COMPUTED_NOTE.format(nb="notebooks/bias.ipynb", example="-p trials 5")
        ),
        _parameters(
            {
                "tasks": repr(list(FIGURES["bias"]["tasks"])),
                "models": "[]",
                "F": "0",
                "trials": t_bias,
                "seed": repr(FIGURES["bias"]["seed"]),
                "preset": repr(FIGURES["bias"]["preset"]),
                "version": repr(FIGURES["bias"]["version"]),
                "jobs": "1",
            }
        ),
        new_code_cell(
            f"{IMPORTS}\n"
            "import pandas as pd\n\n"
            "from mbmf import bias\n\n"
            "p = bias.check(\n"
            "    tasks=tasks, models=models, F=F, trials=trials, seed=seed, preset=preset, "
            "version=version,\n    jobs=jobs,\n)"
        ),
        _load(
            "frame = pd.concat(\n"
            '    [bias.results(task, p) for task in p["tasks"]], ignore_index=True\n'
            ")"
        ),
        new_code_cell(
            SHOWN
            + 'for task in p["tasks"]:\n    print(notebook.describe(frame[frame["task"] == task]))'
        ),
        new_markdown_cell(
            "Final best cost per method and model (mean and standard error), the model's "
            "bias, and MBMF minus MB on the same seeds (`mbmf.bias.bias_table`):"
        ),
        new_code_cell(
            'for task in p["tasks"]:\n'
            '    print(f"{task}:")\n'
            '    table = bias.bias_table(frame[frame["task"] == task])\n'
            "    print(table.round(2).to_string(index=False))"
        ),
        new_markdown_cell(
            "On the point mass, where each trial's best policy, and the policy of its last "
            "iteration (where the method's search ended), take the mass on the true system "
            "(`mbmf.bias.point_mass_outcomes`): *held at obstacle 0* if the mass rests "
            "against that cylinder for 10 of the 50 steps or more (the failure of a model "
            "blind to the obstacles: pushing straight at the goal), else *goal* if it ends "
            "within 0.2 m of the goal. Trials per outcome, and the mean number of states "
            "the mass spends at obstacle 0:"
        ),
        new_code_cell(
            'if "point-mass" in p["tasks"]:\n'
            '    for policy in ("best", "last"):\n'
            "        outcomes = bias.point_mass_outcomes(frame, policy)\n"
            "        counts = bias.outcome_counts(outcomes)\n"
            '        counts["mean steps at obstacle 0"] = (\n'
            '            outcomes.groupby(["label", "model"])["steps_at_0"].mean().round(1)\n'
            "        )\n"
            '        print(f"the {policy} policy of each trial:")\n'
            '        print(counts.to_string(), end="\\n\\n")'
        ),
        new_code_cell(
            'fig = bias.bias_figure(frame, p["tasks"])\nplots.save(fig, bias.figure_name(p))\nfig'
        ),
        new_markdown_cell(
            "**What it shows** (the committed results: 0.3.0's paper preset, design seeds "
            "100-119; `python scripts/bias_report.py` prints these tables with the paired "
            "differences). With the true simulator MB and MBMF both reach the optimum (point "
            "mass 22.05 and 21.41, arm 18.38 and 18.39, against 21.30 and 18.46 found by a large "
            "search). With a simulator of known bias MB ends as far from the optimum as the bias "
            "takes it: on the point mass the obstacle-blind model drives its last policy into "
            "the cylinder next to the start in 20 of 20 trials (56.83); on the arm its final "
            "cost grows with the bias of the box's mass or friction (19.4-19.6 at half, 23.9 at "
            "twice). MBMF corrects the prior with the real costs: -31.08 ± 3.64 against MB with "
            "the obstacle-blind model and -4.7 with the box's mass or friction doubled, within "
            "5% of the arm's optimum in 72 of its 80 trials with a biased box (MB: 18): the "
            "paper's claim, in the controlled case. On the point mass it does not reach the "
            "optimum (25.75): its response surface, a stationary GP of the residual `J - J_L`, "
            "cannot keep 'exact in free space' and 'wrong at contact' apart, and puts the "
            "optimum far above its cost (docs/method.md, `scripts/bias_surface_check.py`). With "
            "the learned GPs MB beats MF and random search on both tasks, and MBMF does not beat "
            "MB (+1.79 ± 1.13 point mass, +0.64 ± 1.54 arm)."
        ),
    ]
    nbs["beyond"] = [
        new_markdown_cell(
            "# Beyond the paper: an automatic F, and the cost distribution as the prior\n\n"
            "Two options of MBMF that the paper leaves open, against its MBMF with a fixed "
            "period F and against MB, on the paper's seeds and settings. **MBMF (F=auto)** "
            "refits the dynamics model and redefines the prior `J_L` after an iteration where "
            "the prior was wrong at the new policy by more than `refit_z` of the errors the "
            "response surface expects of it (`mbmf.surface.ResponseSurface.prior_error`), or "
            "where the dynamics data have grown by a quarter since the last fit "
            "(`refit_growth`); `refit_z` was chosen on the design seeds 100-109 "
            "(docs/method.md). **The distribution "
            "prior** (`prior='distribution'`, at each task's headline F: 10 on the point mass, "
            "1 on the arm) adds the covariance of the Monte-Carlo particle costs of `J_L` to "
            "the surface's kernel, as the paper's footnote to Section 5 suggests. `vs_MB` and "
            "`vs_best_F` are paired differences of the final best cost (mean over the seeds, "
            "`_se` its standard error; negative: better), the best fixed F being the MBMF "
            "(F=1, 5, 10) with the lowest mean; `refits` the model refits per trial.\n\n"
            + TRIALS_NOTE.format(nb="notebooks/beyond.ipynb", example="-p refit_z 5")
        ),
        _parameters(
            {
                "trials": t,
                "seed": repr(FIGURES["beyond"]["seed"]),
                "refit_z": repr(FIGURES["beyond"]["refit_z"]),
                "preset": repr(FIGURES["beyond"]["preset"]),
                "version": repr(FIGURES["beyond"]["version"]),
                "jobs": "1",
            }
        ),
        new_code_cell(
            f"{IMPORTS}\n"
            "import pandas as pd\n\n"
            "from mbmf.analysis import beyond_table\n"
            "from mbmf.paper import HEADLINE_F, PAPER\n\n"
            "p = notebook.check(\n    trials=trials, seed=seed, refit_z=refit_z, preset=preset, "
            "version=version, jobs=jobs\n)\n"
            'run = dict(trials=p["trials"], seed=p["seed"], preset=p["preset"], '
            'version=p["version"], jobs=p["jobs"])'
        ),
        _load(
            "frames = {}\n"
            "for task, spec in PAPER.items():\n"
            '    paper_rows = ["MB", *[f"MBMF (F={f})" for f in spec.F]]\n'
            "    its = spec.iterations\n"
            "    parts = [\n"
            "        notebook.results(task, paper_rows, iterations=its, **run),\n"
            '        notebook.results(task, ["MBMF (F=auto)"], iterations=its, '
            'refit_z=p["refit_z"], **run),\n'
            "    ]\n"
            "    F = HEADLINE_F[task]\n"
            "    dist = notebook.results(\n"
            '        task, [f"MBMF (F={F})"], iterations=its, prior="distribution", **run\n'
            "    )\n"
            '    parts.append(dist.assign(label=f"MBMF (F={F}, distribution)"))\n'
            "    frames[task] = pd.concat(parts, ignore_index=True)"
        ),
        new_code_cell(
            SHOWN + "for task, frame in frames.items():\n    print(notebook.describe(frame))"
        ),
        new_code_cell(
            "for task, frame in frames.items():\n"
            '    print(f"{task}:")\n'
            "    print(beyond_table(frame).round(2).to_string(index=False))"
        ),
        new_markdown_cell(
            "The learning curves (mean over the trials) of MB, the paper's MBMF and the two "
            "options:"
        ),
        new_code_cell(
            "fig = plots.beyond_figure(frames)\n"
            'plots.save(fig, notebook.figure_name("beyond", p))\n'
            "fig"
        ),
    ]
    return nbs


EXAMPLE_DEFAULTS = {
    "trials": 5,
    "iterations": 20,
    "seed": 0,
    "F": 5,
    "preset": "fast",
    "version": "0.2.0",
}
"""The settings of the committed example run (``examples/reacher.ipynb``)."""


EXAMPLE_SHOWS = (
    "**What it shows** (the committed results: version 0.2.0, the fast preset, 5 trials, so "
    "the direction only). The final best cost, mean and standard deviation over trials: MB "
    "17.64 +- 8.97, MBMF (F=5) 29.93 +- 17.22, MF 54.27 +- 6.24, random search 61.25 +- 2.55. "
    "On this 22-parameter task the learned model carries the search: MB ends best on four of "
    "the five seeds (11.6-17.0; 33.3 on the fifth), MBMF gains much on MF but trails MB (it "
    "ends at 11.1 and 16.0 on two seeds, at 28.0-51.5 on the others), and MF, with 23 "
    "executions in 22 dimensions, ends little better than random search. At version 0.1.0 "
    "the order was the same (MB 22.1, MBMF 44.2, MF 51.2, random 61.3)."
)


def examples() -> dict[str, list]:
    """The notebooks of ``examples/``: the package on a task it did not write."""
    params = {k: repr(v) for k, v in EXAMPLE_DEFAULTS.items()}
    check_args = ", ".join(f"{k}={k}" for k in params)
    defaults = ", ".join(f"{k}={v!r}" for k, v in EXAMPLE_DEFAULTS.items())
    return {
        "reacher": [
            new_markdown_cell(
                "# Your own task: Gymnasium's Reacher-v5\n\n"
                "MF, MB and MBMF (and random search) on a stock Gymnasium environment that "
                "this package did not write: the two-joint `Reacher-v5` of MuJoCo, made into "
                "a task of Algorithm 1 by `mbmf.Task.from_env` (a fixed start, the time "
                "limit set to the horizon, the policy linear in the standardised "
                "observation; see the README's *Your own task*). The cost is the squared "
                "distance of the fingertip to the target, summed over the 50 steps of an "
                "episode. The policy has d = 2 x 11 = 22 parameters, against 6 and 8 in the "
                "paper's tasks.\n\n"
                "The trials are stored in `examples/results/`; trials that are not stored "
                "are computed (with a progress bar) and stored, so any setting works: "
                "`papermill examples/reacher.ipynb out.ipynb -p trials 10 -p preset paper`."
                " They run in this process: the task is defined here, so the workers of a "
                "parallel sweep would not know it (register it in a module they import, "
                "`mbmf.task.register_task`, for that)."
            ),
            _parameters(params),
            new_code_cell(
                "%matplotlib inline\n"
                "import numpy as np\n\n"
                "import mbmf\n"
                "from mbmf import notebook, plots\n"
                "from mbmf.paths import ROOT\n"
                "from mbmf.results import ResultStore\n"
                "from mbmf.task import register_task\n\n"
                f"p = notebook.check({check_args})\n\n\n"
                "def cost(s):  # l(s), batched (..., 10) -> (...): fingertip to target, squared\n"
                "    return 100.0 * np.sum(s[..., 8:10] ** 2, axis=-1)\n\n\n"
                'task = mbmf.Task.from_env("Reacher-v5", horizon=50, cost=cost, name="reacher")\n'
                "register_task(task.name, lambda: task)\n"
                'labels = [f"MBMF (F={p[\'F\']})", "MB", "MF", "Random"]\n'
                'print(f"{task.name}: n = {task.state_dim} state entries, m = {task.action_dim} '
                'actions, d = {task.n_params} policy parameters")'
            ),
            _load(
                'store = ResultStore(ROOT / "examples" / "results")\n'
                "frame = notebook.results(\n"
                '    task.name, labels, trials=p["trials"], iterations=p["iterations"], '
                'seed=p["seed"],\n    preset=p["preset"], version=p["version"], store=store,\n)'
            ),
            new_code_cell(SHOWN + "print(notebook.describe(frame))"),
            new_code_cell(
                "title = f\"Reacher-v5, {p['trials']} trials, {p['preset']} preset\"\n"
                "fig = plots.learning_curves(frame, labels, title=title)\n"
                f"committed = p == dict({defaults})\n"
                'plots.save(fig, "example_reacher" if committed else "example_reacher_custom")\n'
                "fig"
            ),
            new_markdown_cell(
                "The final best cost of each method (mean, standard deviation over trials, "
                "number of trials):"
            ),
            new_code_cell("notebook.final_costs(frame)"),
            new_markdown_cell(EXAMPLE_SHOWS),
        ],
        "asktell": [
            new_markdown_cell(
                "# MBMF on a system you run yourself: ask, execute, tell\n\n"
                "On a real robot every execution of a policy is an experiment the package "
                "cannot step. `mbmf.asktell.AskTell` hands out the policy to run next "
                "(`ask()`: an initial policy, or Algorithm 1's proposal) and takes the "
                "execution back (`tell(theta, states, actions)`: the visited states and the "
                "applied actions, from which it computes the cost and trains the dynamics "
                "model). Here Gymnasium's `Reacher-v5` plays the real system, stepped by "
                "hand in an explicit loop; the learner sees only the task description "
                "(`task.without_env()`: the running cost, the policy features, the bounds, "
                "the horizon, the start state).\n\n"
                "The study is saved to `examples/results/asktell-reacher.pkl` after every "
                "tell and resumed from it: stop the loop at any point (or lose the machine) "
                "and run the cell again, and it goes on where it stopped, asking the same "
                "policy it would have asked. The committed file holds the finished study, so "
                "the loop below has nothing left to do; delete the file to run it again "
                "(about a minute). Driven by the simulator's own rollouts, the same study "
                "is `run_trial`'s trial record for record (`tests/test_asktell.py`)."
            ),
            new_code_cell(
                "import numpy as np\n\n"
                "import mbmf\n"
                "from mbmf.asktell import AskTell\n"
                "from mbmf.paths import ROOT\n\n\n"
                "def cost(s):  # l(s), batched (..., 10) -> (...): fingertip to target, squared\n"
                "    return 100.0 * np.sum(s[..., 8:10] ** 2, axis=-1)\n\n\n"
                'task = mbmf.Task.from_env("Reacher-v5", horizon=50, cost=cost, name="reacher")\n'
                "robot = task.make_env()  # the 'real system' (Reacher-v5 from a fixed start)\n"
                "spec = task.without_env()  # what the learner is given"
            ),
            new_markdown_cell(
                "The user code: ten lines, the loop a robot's script would run (here "
                "`robot.step` is the experiment)."
            ),
            new_code_cell(
                'study = AskTell(ROOT / "examples" / "results" / "asktell-reacher.pkl", spec, '
                '"mbmf",\n'
                '                preset="fast", F=5, iterations=10, seed=0)\n'
                "while not study.done:\n"
                "    theta = study.ask()\n"
                "    states, actions = [robot.reset(seed=0)[0]], []\n"
                "    for _ in range(spec.horizon):\n"
                "        actions.append(spec.policy(theta, states[-1]))\n"
                "        states.append(robot.step(actions[-1])[0])\n"
                "    study.tell(theta, np.array(states), np.array(actions))"
            ),
            new_markdown_cell(
                "Every execution of the study: the initial policies (iteration 0), then "
                "MBMF's proposals, the observed cost and the best so far, the model's "
                "prediction `J_L` of the policy it proposed, and where the dynamics model "
                "was refitted (every F = 5 iterations):"
            ),
            new_code_cell(
                "import pandas as pd\n\n"
                "rows = [\n"
                '    {"iteration": r.iteration, "phase": r.phase, "cost": r.cost, '
                '"best cost": r.best_cost,\n'
                '     "J_L": r.model_cost, "refit after": r.model_refit}\n'
                "    for r in study.result.records\n"
                "]\n"
                'print(study.config.label, f"on {spec.name}: final best cost '
                '{study.result.final_cost:.2f}")\n'
                "pd.DataFrame(rows).round(2)"
            ),
        ],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--trials", type=int, default=30)
    parser.add_argument("--only", nargs="+", metavar="NAME", help="write only these notebooks")
    args = parser.parse_args()
    if args.trials < 1:
        parser.error(f"--trials must be at least 1; got {args.trials}")
    folder = ROOT / "notebooks"
    folder.mkdir(exist_ok=True)
    all_cells = notebooks(args.trials)
    known = [*all_cells, *examples()]
    unknown = sorted(set(args.only or ()) - set(known))
    if unknown:
        parser.error(f"unknown notebook(s) {', '.join(unknown)}; known: {', '.join(known)}")
    written = [(folder, name, cells) for name, cells in all_cells.items()]
    written += [(ROOT / "examples", name, cells) for name, cells in examples().items()]
    for folder, name, cells in written:
        if args.only and name not in args.only:
            continue
        for i, cell in enumerate(cells):
            cell.id = f"{name}-{i}"  # fixed ids: regenerating gives the same files
        nb = new_notebook(cells=cells)
        nb.metadata["kernelspec"] = {
            "name": "python3",
            "display_name": "Python 3 (ipykernel)",
            "language": "python",
        }
        nb.metadata["language_info"] = {"name": "python"}
        folder.mkdir(exist_ok=True)
        nbformat.write(nb, folder / f"{name}.ipynb")
        print(f"wrote {folder.name}/{name}.ipynb")


if __name__ == "__main__":
    main()
