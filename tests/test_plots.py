"""The paper's figures and tables (mbmf.plots) on synthetic results: artists and numbers."""

from __future__ import annotations

import matplotlib
import numpy as np
import pandas as pd
import pytest
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from mbmf import analysis, paper, plots
from mbmf.config import Config
from mbmf.envs import point_mass as pm
from mbmf.envs.arm_push import REFERENCE_THETA as ARM_THETA
from mbmf.loop import TrialResult
from mbmf.results import results_frame
from tests.conftest import record

_METHODS = {"MF": ("mf", {}), "MB": ("mb", {}), "Random": ("random", {})}


def _config(task: str, label: str, seed: int) -> Config:
    """The configuration behind a paper label, e.g. ``"MB+MF (K=5)"``."""
    if label in _METHODS:
        method, extra = _METHODS[label]
    elif label.startswith("MB+MF"):
        method, extra = "mb+mf", {"K": int(label.split("=")[1][:-1])}
    else:
        method, extra = "mbmf", {"F": int(label.split("=")[1][:-1])}
    return Config(task=task, method=method, seed=seed, iterations=25, **extra)


def _trial(task: str, label: str, seed: int, costs, thetas=None) -> TrialResult:
    """A trial whose executions cost ``costs``: two initial policies, then one per iteration."""
    thetas = [(float(i),) * 8 for i in range(len(costs))] if thetas is None else thetas
    records, best = [], np.inf
    for i, (c, th) in enumerate(zip(costs, thetas, strict=True)):
        best = min(best, c)
        records.append(record(max(0, i - 1), float(c), float(best), theta=tuple(map(float, th))))
    return TrialResult(config=_config(task, label, seed), records=records)


def _random_trials(rng, labels, seeds=3, executions=6, task="point-mass") -> list[TrialResult]:
    return [
        _trial(task, label, s, rng.uniform(5, 50, size=executions))
        for label in labels
        for s in range(seeds)
    ]


def _final_costs_frame(task: str, finals: dict[str, np.ndarray]) -> pd.DataFrame:
    """Trials whose final best costs are exactly ``finals[label]``."""
    trials = [
        _trial(task, label, s, [c + 5.0, c + 1.0, c])
        for label, costs in finals.items()
        for s, c in enumerate(costs)
    ]
    return results_frame(trials)


def _exact(mean: float, std: float, n: int = 30) -> np.ndarray:
    """``n`` values with exactly this sample mean and standard deviation (ddof=1)."""
    z = np.linspace(-1.0, 1.0, n)
    z = (z - z.mean()) / z.std(ddof=1)
    return mean + std * z


def _paper_finals(task: str, **changes: tuple[float, float]) -> dict[str, np.ndarray]:
    rows = {**paper.PAPER_TABLES[task].rows, **changes}
    return {label: _exact(m, s) for label, (m, s) in rows.items()}


# ------------------------------------------------------------------ learning curves
def test_learning_curves_lines_and_bands_match_the_std():
    rng = np.random.default_rng(0)
    labels = paper.FIGURE_LABELS["fig1"]
    trials = _random_trials(rng, labels)
    frame = results_frame(trials)
    fig = plots.learning_curves(frame, labels, title="Fig. 1")
    assert isinstance(fig, Figure)
    (ax,) = fig.axes
    assert [line.get_label() for line in ax.lines] == labels
    bands = [c for c in ax.collections if isinstance(c, PolyCollection)]
    assert len(bands) == len(labels)
    for label, line, band in zip(labels, ax.lines, bands, strict=True):
        curves = np.array([t.best_costs for t in trials if t.config.label == label])
        iterations = np.arange(curves.shape[1])
        np.testing.assert_allclose(line.get_xdata(), iterations)
        np.testing.assert_allclose(line.get_ydata(), curves.mean(axis=0))
        verts = band.get_paths()[0].vertices
        for i in iterations:
            ys = verts[np.isclose(verts[:, 0], i), 1]
            np.testing.assert_allclose(ys.max() - ys.min(), 2 * curves[:, i].std(ddof=1))
    styles = {line.get_label(): (line.get_color(), line.get_linestyle()) for line in ax.lines}
    assert styles["MF"] == ("tab:blue", "-.")
    assert styles["MB"] == ("tab:green", "-")
    assert styles["MB+MF (K=5)"] == ("tab:orange", ":")
    assert styles["MBMF (F=10)"] == ("tab:red", "-")


def test_sweep_curves_without_bands_and_default_order():
    rng = np.random.default_rng(1)
    labels = paper.sweep_labels("arm-push", "F")
    assert labels == ["MF", "MB", "MBMF (F=1)", "MBMF (F=5)", "MBMF (F=10)"]
    frame = results_frame(_random_trials(rng, labels[::-1], task="arm-push"))
    fig = plots.learning_curves(frame, band=False)
    (ax,) = fig.axes
    assert [line.get_label() for line in ax.lines] == labels  # the paper's order
    assert not [c for c in ax.collections if isinstance(c, PolyCollection)]
    colors = {matplotlib.colors.to_hex(line.get_color()) for line in ax.lines}
    assert len(colors) == len(labels)


def test_learning_curves_into_given_axes_and_errors():
    rng = np.random.default_rng(2)
    frame = results_frame(_random_trials(rng, ["MF", "MB"]))
    fig = Figure()
    ax = fig.add_subplot()
    assert plots.learning_curves(frame, ["MB"], ax=ax) is fig
    assert len(ax.lines) == 1
    with pytest.raises(ValueError, match="no results"):
        plots.learning_curves(frame, ["MBMF (F=10)"])
    mixed = pd.concat([frame, results_frame(_random_trials(rng, ["MF"], task="arm-push"))])
    with pytest.raises(ValueError, match="mixes tasks"):
        plots.learning_curves(mixed)


# ------------------------------------------------------------------ Fig. 2
def test_trajectories_figure_four_panels_with_obstacles():
    rng = np.random.default_rng(3)
    methods = ["MB", "MF", "MBMF (F=10)"]
    trials = {m: [rng.uniform(-1, 1, size=8) for _ in range(4)] for m in methods}
    # a TrialResult entry is run with its best policy (here the one of cost 3.0)
    chosen = trials["MB"][0]
    thetas = [np.zeros(8), chosen, trials["MB"][1]]
    trials["MB"][0] = _trial("point-mass", "MB", 0, [9.0, 3.0, 5.0], thetas)
    fig = plots.trajectories_figure("point-mass", trials, pm.REFERENCE_THETA)
    axes = fig.axes
    assert len(axes) == 4
    assert [ax.get_title() for ax in axes] == [f"Trial {i}" for i in range(1, 5)]
    for ax in axes:
        obstacles = [p for p in ax.patches if p.get_gid() == "obstacle"]
        assert len(obstacles) == len(pm.POINT_MASS_OBSTACLES)
        for circle, (x, y, r) in zip(obstacles, pm.POINT_MASS_OBSTACLES, strict=True):
            assert isinstance(circle, Circle)
            np.testing.assert_allclose(circle.center, (x, y))
            assert circle.radius == pytest.approx(r)
        (start,) = [p for p in ax.patches if p.get_gid() == "start"]
        (goal,) = [p for p in ax.patches if p.get_gid() == "goal"]
        np.testing.assert_allclose(start.center, pm.POINT_MASS_START)
        np.testing.assert_allclose(goal.center, pm.POINT_MASS_GOAL)
        assert ax.get_xlim()[0] < -pm.POINT_MASS_ARENA_HALF_WIDTH < ax.get_xlim()[1]
        names = [line.get_label() for line in ax.lines]
        assert names == ["Optimal", *methods]
        optimal = ax.lines[0]
        assert optimal.get_linestyle() == ":" and optimal.get_color() == "red"
        np.testing.assert_allclose(optimal.get_xydata()[0], pm.POINT_MASS_START)
        assert len(optimal.get_xdata()) == pm.POINT_MASS_HORIZON + 1
    expected = plots._states(plots.make_task("point-mass"), chosen, 0)[:, :2]
    np.testing.assert_allclose(axes[0].lines[1].get_xydata(), expected)


def test_best_policies_from_a_frame():
    thetas = [(1.0,) * 8, (2.0,) * 8, (3.0,) * 8]
    frame = results_frame([_trial("point-mass", "MF", 4, [7.0, 2.0, 5.0], thetas)])
    out = plots.best_policies(frame, ["MF"], [4])
    np.testing.assert_array_equal(out["MF"][0], np.full(8, 2.0))


# ------------------------------------------------------------------ Fig. 4
def test_filmstrip_frames_and_figure():
    frames = plots.filmstrip("arm-push", ARM_THETA, n_frames=6, width=64, height=48)
    assert frames.shape == (6, 48, 64, 3) and frames.dtype == np.uint8
    for f in frames:
        assert f.std() > 5  # not blank
    assert not np.array_equal(frames[0], frames[-1])  # the arm has moved
    fig = plots.filmstrip_figure({"MBMF": frames, "MB": np.zeros(12)}, width=64, height=48)
    assert len(fig.axes) == 12
    assert all(len(ax.images) == 1 for ax in fig.axes)
    assert fig.axes[0].get_ylabel() == "MBMF" and fig.axes[6].get_ylabel() == "MB"
    np.testing.assert_array_equal(fig.axes[5].images[0].get_array(), frames[5])


# ------------------------------------------------------------------ Tables 1 and 2
def test_results_table_matches_pandas():
    rng = np.random.default_rng(4)
    labels = ["MF", "MB", "MBMF (F=1)"]
    frame = results_frame(_random_trials(rng, labels, seeds=4, task="arm-push"))
    final = frame.groupby("key").tail(1).groupby("label")["best_cost"]
    direct = final.agg(["mean", "std", "count"])
    table = analysis.results_table(frame, "arm-push", decimals=None)
    assert list(table["label"]) == list(paper.PAPER_TABLES["arm-push"].rows)
    ours = table.set_index("label")
    for label in labels:
        assert ours.at[label, "mean"] == pytest.approx(direct.at[label, "mean"], rel=1e-12)
        assert ours.at[label, "std"] == pytest.approx(direct.at[label, "std"], rel=1e-12)
        assert ours.at[label, "n"] == direct.at[label, "count"] == 4
        assert ours.at[label, "iterations"] == 25
    assert ours.at["MB+MF (K=5)", "n"] == 0 and np.isnan(ours.at["MB+MF (K=5)", "mean"])
    assert ours.at["MB", "paper_mean"] == 49.54 and ours.at["MB", "paper"] == "49.54 ± 12.13"
    rounded = analysis.results_table(frame, "arm-push").set_index("label")
    assert rounded.at["MF", "mean"] == round(direct.at["MF", "mean"], 2)
    m, s = direct.at["MF", "mean"], direct.at["MF", "std"]
    assert rounded.at["MF", "ours"] == f"{m:.2f} ± {s:.2f}"


# ------------------------------------------------------------------ claims
def _verdicts(frame: pd.DataFrame, task: str) -> dict[str, bool]:
    return {c.claim: c.holds for c in analysis.claims(frame, task)}


def test_claims_hold_on_the_papers_numbers():
    pm_claims = analysis.claims(
        _final_costs_frame("point-mass", _paper_finals("point-mass")), "point-mass"
    )
    assert [c.holds for c in pm_claims] == [True] * 5
    assert pm_claims[0] == (
        "MF is worst",
        True,
        "MF 22.83 vs the next worst, MB+MF (K=5) 11.91",
    )
    arm = _verdicts(_final_costs_frame("arm-push", _paper_finals("arm-push")), "arm-push")
    assert arm == {
        "MF is worst": True,
        "MB+MF does not beat MB (for every K)": True,
        "the best MBMF beats every baseline": True,
        "the best MBMF has a smaller spread than every baseline": True,
        "a large F (F=10) lags MB": True,
    }


def test_claims_fail_when_the_numbers_say_so():
    finals = _paper_finals(
        "point-mass",
        **{"MF": (9.0, 5.0), "MB+MF (K=20)": (9.5, 4.0), "MBMF (F=1)": (11.5, 2.62)},
    )
    verdicts = _verdicts(_final_costs_frame("point-mass", finals), "point-mass")
    assert verdicts == {
        "MF is worst": False,
        "MB+MF does not beat MB (for every K)": False,
        "the best MBMF beats every baseline": True,  # F=10 (7.50) still beats MF (9.0)
        "the best MBMF has a smaller spread than every baseline": True,
        "every F is at least as good as the best baseline": False,  # F=1 beyond MF + se
    }
    finals = _paper_finals("arm-push", **{"MBMF (F=1)": (50.0, 12.5), "MBMF (F=10)": (48.0, 10.44)})
    verdicts = _verdicts(_final_costs_frame("arm-push", finals), "arm-push")
    assert verdicts["the best MBMF beats every baseline"] is True  # F=10 48.0 < MB 49.54
    assert verdicts["a large F (F=10) lags MB"] is False
    finals = _paper_finals("arm-push", **{"MBMF (F=1)": (46.38, 10.0)})
    verdicts = _verdicts(_final_costs_frame("arm-push", finals), "arm-push")
    assert verdicts["the best MBMF has a smaller spread than every baseline"] is False


def test_at_least_as_good_means_within_one_standard_error():
    # best baseline MB 9.86 +- 4.10, F=1 with std 2.62, n = 30: se = 0.888...
    se = np.sqrt(4.10**2 / 30 + 2.62**2 / 30)
    claim = "every F is at least as good as the best baseline"
    for shift, holds in ((se - 0.01, True), (se + 0.01, False)):
        finals = _paper_finals("point-mass", **{"MBMF (F=1)": (9.86 + shift, 2.62)})
        assert _verdicts(_final_costs_frame("point-mass", finals), "point-mass")[claim] is holds


def test_claims_without_the_needed_configurations_do_not_hold():
    frame = _final_costs_frame("arm-push", {"MF": _exact(50, 5, 3), "MB": _exact(40, 5, 3)})
    out = analysis.claims(frame, "arm-push")
    assert out[0].holds is True
    assert [c.holds for c in out[1:]] == [False] * 4
    assert all(c.evidence.startswith("no results") for c in out[1:])


# ------------------------------------------------------------------ files
def test_save_writes_png_and_pdf_reproducibly(tmp_path, monkeypatch):
    monkeypatch.setenv("MBMF_FIGURES", str(tmp_path))
    rng = np.random.default_rng(5)
    fig = plots.learning_curves(results_frame(_random_trials(rng, ["MF"])))
    png, pdf = plots.save(fig, "fig1")
    assert (png, pdf) == (tmp_path / "fig1.png", tmp_path / "fig1.pdf")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert pdf.read_bytes()[:5] == b"%PDF-"
    first = (png.read_bytes(), pdf.read_bytes())
    plots.save(fig, "fig1")
    assert (png.read_bytes(), pdf.read_bytes()) == first
    with pytest.raises(ValueError):
        plots.save(fig, "../fig1")


def test_one_configuration_per_label():
    rng = np.random.default_rng(6)
    trials = _random_trials(rng, ["MF"], seeds=2)
    other = trials[0].config.replace(n_particles=7)
    trials.append(TrialResult(config=other, records=trials[0].records))
    with pytest.raises(ValueError, match="share the label"):
        plots.learning_curves(results_frame(trials))


def test_final_costs_figure_dots_and_bars_match_the_table():
    finals = {"MF": np.array([30.0, 40.0, 50.0]), "MB": np.array([10.0, 12.0, 14.0])}
    frame = _final_costs_frame("point-mass", finals)
    fig = plots.final_costs_figure(frame, "point-mass")
    (ax,) = fig.axes
    dots = [c for c in ax.collections if c.get_offsets().shape[0] == 3]
    assert len(dots) == 2
    for collection, label in zip(dots, ["MF", "MB"], strict=True):
        ys = np.sort(collection.get_offsets()[:, 1])
        np.testing.assert_array_equal(ys, finals[label])
    bars = [line for line in ax.lines if line.get_marker() == "_"]
    # Per configuration: the mean, then the caps at mean - std and mean + std.
    assert [float(b.get_ydata()[0]) for b in bars] == [40.0, 30.0, 50.0, 12.0, 10.0, 14.0]
    assert [t.get_text() for t in ax.get_xticklabels()] == ["MF", "MB"]
    assert ax.get_title() == "point-mass: final best cost per trial (3 trials)"
    again = plots.final_costs_figure(frame, "point-mass")
    np.testing.assert_array_equal(
        again.axes[0].collections[0].get_offsets(), ax.collections[0].get_offsets()
    )


def test_paired_figure_lines_are_mean_differences_and_bands_their_se():
    rng = np.random.default_rng(7)
    labels = ["MF", "MB", "MB+MF (K=5)", "MBMF (F=1)", "MBMF (F=10)"]
    trials = _random_trials(rng, labels, seeds=4)
    frame = results_frame(trials)
    fig = plots.paired_figure(frame, "point-mass", reference="MB")
    assert [[line.get_label() for line in ax.lines[1:]] for ax in fig.axes] == [
        ["MF"],
        ["MB+MF (K=5)"],
        ["MBMF (F=1)", "MBMF (F=10)"],
    ]
    mb = np.array([t.best_costs for t in trials if t.config.label == "MB"])  # seeds 0-3
    for ax in fig.axes:
        assert list(ax.lines[0].get_ydata()) == [0.0, 0.0]  # the reference
        bands = [c for c in ax.collections if isinstance(c, PolyCollection)]
        for line, band in zip(ax.lines[1:], bands, strict=True):
            mine = np.array([t.best_costs for t in trials if t.config.label == line.get_label()])
            d = mine - mb
            np.testing.assert_allclose(line.get_ydata(), d.mean(axis=0))
            verts = band.get_paths()[0].vertices
            ys = verts[np.isclose(verts[:, 0], 2), 1]
            np.testing.assert_allclose(ys.max() - ys.min(), 2 * d[:, 2].std(ddof=1) / np.sqrt(4))
    with pytest.raises(ValueError, match="shares a seed"):
        plots.paired_figure(frame, "point-mass", reference="MB+MF (K=7)")


def test_saved_figures_do_not_depend_on_the_last_bits(tmp_path, monkeypatch):
    """Another CPU computes the plotted statistics with other last bits (a reduction in
    another order: relative differences of 1e-16 to 1e-12 after a few operations): data
    1e-12 apart give byte-identical files, because what is plotted is rounded
    (round_plotted); without the rounding they differ, so the test can fail."""
    import matplotlib.pyplot as plt

    rng = np.random.default_rng(11)
    y = rng.uniform(10, 50, 30)
    nudged = y * (1 + 1e-12 * rng.uniform(-1, 1, y.size))

    def files(values, rounded=True):
        if not rounded:
            monkeypatch.setattr(plots, "round_plotted", lambda fig: None)
        fig, ax = plt.subplots()
        x = np.arange(values.size)
        ax.plot(x, values)  # a line
        ax.scatter(x, values / 2)  # markers
        ax.fill_between(x, values - 1, values + 1, alpha=0.2)  # a band
        ax.bar(x, values / 4)  # bars
        png, pdf = plots.save(fig, "nudge", folder=tmp_path)
        plt.close(fig)
        return png.read_bytes(), pdf.read_bytes()

    assert files(y) == files(nudged)
    assert files(y, rounded=False)[1] != files(nudged, rounded=False)[1]


def test_a_saved_figure_looks_the_same_rounded():
    """Rounding to PLOTTED_DIGITS moves nothing visibly: the PNG of a real figure is the
    same with and without it."""
    rng = np.random.default_rng(12)
    frame = results_frame(_random_trials(rng, ["MF", "MB"], seeds=4))
    import io

    def png(rounded):
        fig = plots.paired_figure(frame, "point-mass", reference="MB")
        if rounded:
            plots.round_plotted(fig)
        out = io.BytesIO()
        fig.savefig(out, format="png", dpi=100, metadata={"Software": None})
        return out.getvalue()

    assert png(True) == png(False)
