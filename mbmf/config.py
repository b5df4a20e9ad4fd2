"""The configuration of one trial: a frozen dataclass, one documented field per setting.

Notebook parameters and command-line options map one to one onto these fields, and the
whole configuration is stored with every result (:meth:`Config.to_dict`).
"""

from __future__ import annotations

import functools
import math
import numbers
import re
import typing
from dataclasses import asdict, dataclass, field, fields

import numpy as np

__all__ = [
    "Config",
    "KEYED_IF_CHANGED",
    "METHODS",
    "Method",
    "NEUTRAL",
    "PRESETS",
    "PRESETS_BY_VERSION",
    "RELEASED",
    "V01_SETTINGS",
    "ConfigError",
    "field_docs",
    "field_types",
    "parse_value",
    "preset_settings",
    "schedule_error",
    "setting",
]

METHODS = ("mf", "mb", "mb+mf", "mbmf", "random")
"""The methods of the paper (Section 6.1, "Baselines details"), and random search: the best
of as many executions of ``theta ~ N(0, I)`` in the box (the reference of every table: it
shows how much a method learns)."""
_LABEL = re.compile(r"^(MF|MB|MB\+MF|MBMF|Random)(?: \(([KF])=(\d+|auto)\))?$")
"""The form of a label (:attr:`Method.label`): groups method, ``"K"`` or ``"F"``, its value."""
_SETTING_OF = {"MB+MF": "K", "MBMF": "F"}
"""The one setting a method's label names."""


@dataclass(frozen=True)
class Method:
    """A method with the one setting that tells its configurations apart in the paper:
    MB+MF's switch point ``K``, MBMF's refit period ``F`` (or ``auto``, the automatic refit
    rule). What :attr:`Config.label` names, and how results frames are ordered.

    Settings a method does not use are normalised as :class:`Config` does (``F`` to 1 unless
    MBMF with a fixed period, ``K`` to 0 unless MB+MF, ``auto`` to false unless MBMF), so
    ``Method.parse(config.label) == config.method_value``.
    """

    name: str
    """One of :data:`METHODS`."""
    F: int = 1
    K: int = 0
    auto: bool = False

    def __post_init__(self) -> None:
        if self.name not in METHODS:
            raise ValueError(f"method must be one of {', '.join(METHODS)}; got {self.name!r}")
        auto = bool(self.auto) and self.name == "mbmf"
        object.__setattr__(self, "auto", auto)
        object.__setattr__(self, "F", int(self.F) if self.name == "mbmf" and not auto else 1)
        object.__setattr__(self, "K", int(self.K) if self.name == "mb+mf" else 0)

    @property
    def label(self) -> str:
        """``"MF"``, ``"MB"``, ``"MB+MF (K=5)"``, ``"MBMF (F=10)"``, ``"MBMF (F=auto)"`` or
        ``"Random"``: stored in every results frame, so never changed."""
        if self.name == "mbmf":
            return f"MBMF (F={'auto' if self.auto else self.F})"
        if self.name == "mb+mf":
            return f"MB+MF (K={self.K})"
        if self.name == "random":
            return "Random"
        return self.name.upper()

    @property
    def sort_key(self) -> tuple[int, int, float]:
        """The paper's order: MF, MB, MB+MF by ``K``, MBMF by ``F`` (``F=auto`` after the
        fixed ones), then random search (:data:`METHODS`)."""
        return METHODS.index(self.name), self.K, math.inf if self.auto else self.F

    @property
    def settings(self) -> dict[str, str | int]:
        """The :class:`Config` fields of this method: ``method`` and the one it names."""
        if self.auto:
            return {"method": self.name, "refit": "auto"}
        which = {"mb+mf": "K", "mbmf": "F"}.get(self.name)
        return {"method": self.name, **({which: getattr(self, which)} if which else {})}

    @classmethod
    def parse(cls, label: str) -> Method:
        """The method of a label (:attr:`label`), e.g. ``"MB+MF (K=5)"``.

        Raises:
            ValueError: ``label`` is not a method label.
        """
        m = _LABEL.match(label) if isinstance(label, str) else None
        if m is not None:
            family, which, value = m.groups()
            if which == _SETTING_OF.get(family) and (value != "auto" or which == "F"):
                if value == "auto":
                    return cls("mbmf", auto=True)
                return cls(family.lower(), **({which: int(value)} if which else {}))
        raise ValueError(
            f"unknown method label {label!r}; the labels are MF, MB, MB+MF (K=<k>), "
            "MBMF (F=<f>), MBMF (F=auto) and Random"
        )


KEYED_IF_CHANGED: dict[str, int | str] = {
    "surface_lengthscale_prior": 1,
    "gp_fit": "gpy",
    "model": "gp",
    "gp_refit": "warm",
    "gp_mean": "zero",
    "surface_bounds": "legacy",
    "surface_warp": "none",
    "acquisition": "ei",
    "polish": 0,
    "refit": "period",
    "refit_z": 3,
    "refit_growth": 0,
    "prior": "mean",
    "gp_stop": "budget",
    "gp_screen": 0,
    "gp_restart_growth": 0,
    "gp_kernels": "numpy",
}
"""Fields added after results were first stored, each with the value every trial had before
the field existed. A field enters a trial's store key (:func:`mbmf.results.config_key`) only
when it differs from this value, and a stored document that lacks it is read with this
value: the trials stored before a field existed keep their keys. These values are frozen:
they are not the defaults (which changed in version 0.2.0), so no key ever changes."""

V01_SETTINGS: dict[str, int | str] = {
    "gp_fit": "gpy",
    "n_particles": 20,
    "gp_refit": "warm",
    "surface_bounds": "legacy",
    "acquisition": "ei",
    "direct_maxfun": 500,
    "polish": 0,
}
"""The defaults of version 0.1 where they differ from 0.2's (0.2.0 made the ``revised``
settings the defaults): with :data:`V02_SETTINGS`, the settings of the 0.1.0 paper set."""

V02_SETTINGS: dict[str, int | str] = {"n_particles": 8, "gp_stop": "budget", "gp_restart_growth": 0}
"""The defaults of version 0.2 where they differ from 0.3.0's (0.3.0 made a model-based trial
2-2.5x cheaper, docs/method.md): with :data:`V030_SETTINGS`, the settings of the 0.2.0 paper
set."""

V030_SETTINGS: dict[str, int | str] = {"gp_kernels": "numpy"}
"""The defaults of version 0.3.0 where they differ from today's (0.3.1 evaluates the dynamics
GPs' kernel in the package's compiled loops, a model-based trial about 1.2x cheaper again,
docs/method.md): the settings of the 0.3.0 paper set."""

GP_STOP_RULES = ("budget", "progress")
"""The names of :data:`mbmf.models.gp.STOP_RULES` (``Config.gp_stop``)."""

GP_KERNELS = ("numpy", "native")
"""The values of ``Config.gp_kernels`` (:mod:`mbmf.models.kernels`)."""

NEUTRAL: dict[str, int | str] = {"n_particles": 20, "direct_maxfun": 500, **KEYED_IF_CHANGED}
"""What a field a trial does not use is set to (:func:`_normalise_unused`): its version-0.1
default, frozen like :data:`KEYED_IF_CHANGED`, so that equal trials have equal keys in every
version (e.g. the particles of a deterministic simulator model; the search settings of
random search). Fields not named here use their default, which has never changed."""

_REVISED = {
    "gp_fit": "numpy",
    "n_particles": 8,
    "gp_refit": "best",
    "surface_bounds": "standard",
    "acquisition": "logei",
    "direct_maxfun": 200,
    "polish": 600,
}

PRESETS_BY_VERSION: dict[str, dict[str, dict[str, int | str]]] = {
    "0.1.0": {
        "paper": {**V030_SETTINGS, **V02_SETTINGS, **V01_SETTINGS},
        "fast": {
            **V030_SETTINGS,
            **V02_SETTINGS,
            **V01_SETTINGS,
            "gp_fit": "numpy",
            "n_particles": 8,
            "direct_maxfun": 200,
        },
        "revised": {**V030_SETTINGS, **V02_SETTINGS, **_REVISED},
    },
    "0.2.0": {
        "paper": {**V030_SETTINGS, **V02_SETTINGS},
        "fast": {**V030_SETTINGS, **V02_SETTINGS, "direct_maxfun": 100, "polish": 200},
        "revised": {**V030_SETTINGS, **V02_SETTINGS},
        "legacy": {**V030_SETTINGS, **V02_SETTINGS, **V01_SETTINGS},
    },
    "0.3.0": {
        "paper": dict(V030_SETTINGS),
        "fast": {**V030_SETTINGS, "direct_maxfun": 100, "polish": 200},
        "revised": dict(V030_SETTINGS),
        "legacy": {**V030_SETTINGS, **V02_SETTINGS, **V01_SETTINGS},
    },
    "0.3.1": {
        "paper": {},
        "fast": {"direct_maxfun": 100, "polish": 200},
        "revised": {},
        "legacy": {**V030_SETTINGS, **V02_SETTINGS, **V01_SETTINGS},
    },
}
"""The presets as each version of the package defined them (complete settings relative to
today's :class:`Config` defaults): what the trials stored under that version ran with. A
result set is a version and a preset; :func:`preset_settings` reads it."""

PRESETS: dict[str, dict[str, int | str]] = PRESETS_BY_VERSION["0.3.1"]
"""Named sets of :class:`Config` settings of this version, applied to every method alike.

``"paper"`` is the defaults: since 0.2.0 the model-based half made right, chosen on the
design seeds (docs/method.md): dynamics GPs fitted in numpy, 8 particles for ``J_L``,
dynamics refits never worse than a fresh fit, response-surface bounds for standardised
residuals, log expected improvement with a logged fallback when it is flat, and DIRECT
(200 evaluations) followed by local polishing (600) in every policy search; since 0.3.0 a
model-based trial at 2-2.5x less compute (4 particles, the dynamics fit stopped on the
bound's progress, all-starts refits only after the data grew by a quarter; docs/performance.md);
since 0.3.1 the dynamics GPs' kernel in compiled loops (``gp_kernels="native"``, about 1.2x).
``"revised"`` is the same settings under the name the design studies used. ``"fast"`` searches with
DIRECT 100 + polish 200 (about half the compute of a model-based trial). ``"legacy"`` is
version 0.1's defaults (:data:`V01_SETTINGS`), whose model-based half could not find the
optimum even with the true simulator as its model."""

RELEASED = ("0.1.0", "0.2.0", "0.3.0")
"""Versions whose result sets are complete and frozen: their stored trials are read, never
computed by this version (whose code differs). The notebooks show the newest complete set
(:data:`mbmf.paper.FIGURES`)."""


class ConfigError(ValueError):
    """A configuration value is invalid; the message names the field."""


def preset_settings(name: str, version: str | None = None) -> dict[str, int | str]:
    """The settings of preset ``name`` (a copy) as version ``version`` defined it (default:
    this version; :data:`PRESETS_BY_VERSION`); :class:`ConfigError` names the known ones."""
    import mbmf

    version = mbmf.__version__ if version is None else version
    if version not in PRESETS_BY_VERSION:
        known = ", ".join(PRESETS_BY_VERSION)
        raise ConfigError(f"version must be one of {known}; got {version!r}")
    presets = PRESETS_BY_VERSION[version]
    if name not in presets:
        raise ConfigError(
            f"preset must be one of {', '.join(presets)} (version {version}); got {name!r}"
        )
    return dict(presets[name])


def setting(default: bool | int | float | str, doc: str):
    """A :class:`Config` field: its default and its documentation, kept together in the
    field's metadata (``dataclasses.fields(Config)[i].metadata["doc"]``) so that the command
    line, the notebooks and the docs read it at run time (:func:`field_docs`)."""
    return field(default=default, metadata={"doc": " ".join(doc.replace("``", "").split())})


@dataclass(frozen=True)
class Config:
    """One trial of one method on one task.

    Fields that a method does not use are normalised (``F`` to 1 unless the method is
    MBMF, ``K`` to 0 unless it is MB+MF) so that equal trials have equal configurations.
    """

    task: str = setting(
        "point-mass",
        """Registered task name (``mbmf.task_names()``).""",
    )
    method: str = setting(
        "mbmf",
        """``"mf"`` (BO, constant prior), ``"mb"`` (model-based policy search), ``"mb+mf"``
        (MB for ``K`` iterations, then BO on every cost seen), ``"mbmf"`` (BO with the
        model-based prior mean, Algorithm 1) or ``"random"`` (random search: every iteration
        runs a fresh ``theta ~ N(0, I)`` clipped to the box; the reference, not a learner).""",
    )
    F: int = setting(
        1,
        """MBMF: refit the dynamics model and redefine ``J_L`` every ``F`` iterations.""",
    )
    K: int = setting(
        0,
        """MB+MF: number of MB iterations before switching to BO (``1 <= K < iterations``).""",
    )
    iterations: int = setting(
        25,
        """Executions on the real system after the initial policies (the x axis of the paper's
        learning curves).""",
    )
    n_init: int = setting(
        3,
        """Initial policies ``theta ~ N(0, I)`` (Algorithm 1, line 1), the same for every method
        of a trial; they are not counted in ``iterations``.""",
    )
    n_particles: int = setting(
        4,
        """Monte-Carlo particles of the model-based cost ``J_L`` (0.1: 20; 0.2: 8). At 4 their
        Monte-Carlo error is a third of the model's error on the arm and a quarter on the point
        mass (the design-seed trials, docs/method.md).""",
    )
    direct_maxfun: int = setting(
        200,
        """DIRECT budget (evaluations) of every policy search: the acquisition (MF, MBMF,
        MB+MF after K) and the model-based cost (MB, MB+MF before K); 0.1: 500.""",
    )
    gp_max_points: int = setting(
        1000,
        """Bound on the dynamics GPs' training set (farthest-point subset beyond it, the newest
        quarter always kept).""",
    )
    gp_inducing: int = setting(
        100,
        """Inducing inputs of each sparse (VFE) dynamics GP (at least 2); 0 for exact GPs.""",
    )
    gp_restarts: int = setting(
        2,
        """Random restarts of the first dynamics-model fit (later fits warm-start).""",
    )
    gp_fit: str = setting(
        "numpy",
        """How the sparse dynamics GPs are fitted: ``"gpy"`` (GPy's optimiser, the 0.1
        default) or ``"numpy"`` (the default: the same bound, starts, bounds and L-BFGS-B
        limits, evaluated in numpy without GPy's parameter framework: 3.3-4.8x faster per fit
        in the benchmark, 13x over the model fits of the whole paper; results differ by
        optimiser path;
        :class:`mbmf.models.GPDynamics`, ``fit_backend``).""",
    )
    surface_restarts: int = setting(
        2,
        """Random restarts of each response-surface fit (besides GPy's default start; the loop
        builds a new surface every iteration).""",
    )
    surface_lengthscale_prior: int = setting(
        1,
        """1: the response surface's hyperparameters are MAP with a dimension-scaled log-normal
        prior on the lengthscale (the default, for every BO method alike); 0: plain ML-II, as
        the paper's text says (see docs/method.md).""",
    )
    model: str = setting(
        "gp",
        """Dynamics model ``f_L`` (Remark 2): ``"gp"`` (learned GPs,
        :class:`mbmf.models.GPDynamics`) or the name of a registered model
        (``mbmf.models.model_names()``, e.g. the simulator models of the model-bias study).
        Part of the store key when not ``"gp"``.""",
    )
    gp_refit: str = setting(
        "best",
        """How later dynamics fits start: ``"warm"`` (only from the previous hyperparameters, the
        0.1 behaviour) or ``"best"`` (GPy's default start, the previous hyperparameters and fresh
        random restarts, the best kept: never worse than a fresh fit; the default).""",
    )
    gp_mean: str = setting(
        "zero",
        """Prior mean of the dynamics GPs: ``"zero"`` or ``"linear"`` (a least-squares linear map
        of ``(s, a)`` to the state change; the GPs model what it leaves).""",
    )
    gp_stop: str = setting(
        "progress",
        """When each L-BFGS-B run of the numpy dynamics fit stops: ``"budget"`` (after its 200
        iterations, the 0.2 behaviour) or ``"progress"`` (also once the bound has gained less
        than 1e-4 per training point over 10 iterations; :data:`mbmf.models.gp.STOP_RULES`;
        the default since 0.3, docs/performance.md).""",
    )
    gp_screen: int = setting(
        0,
        """Numpy dynamics fit: if positive, every start runs this many iterations and only the
        best continues to the full budget; 0 (the default): every start runs it all. Screening
        lost up to 6% of a refit's likelihood in the refit study (docs/performance.md).""",
    )
    gp_restart_growth: int = setting(
        25,
        """Dynamics refits (``gp_refit="best"``): optimise all starts (GPy's default, the previous
        hyperparameters, the random restarts) only once the transitions have grown by this many
        percent since the last such refit; the refits between start from the previous
        hyperparameters alone (the default since 0.3: 25, docs/performance.md;
        ``GPDynamics(restart_growth=...)``). 0 (the 0.2 behaviour): every refit optimises all
        starts.""",
    )
    gp_kernels: str = setting(
        "native",
        """How the dynamics GPs evaluate their kernel (the exp of the SE kernel in every
        prediction of ``J_L`` and in the numpy fit's bound): ``"native"`` (the default since
        0.3.1), the package's compiled, vectorised loops (``mbmf/_native.c``): 2-3x faster
        than numpy's exp on CPUs without AVX-512, the same bits on every x86-64 CPU, a
        model-based trial about 1.2x cheaper; or ``"numpy"`` (0.3.0 and before), other
        round-off (:mod:`mbmf.models.kernels`, docs/performance.md, docs/method.md).""",
    )
    surface_bounds: str = setting(
        "standard",
        """Hyperparameter bounds of the response surface: ``"legacy"`` (the 0.1 bounds) or
        ``"standard"`` (bounds for standardised costs on the unit cube, docs/method.md; the
        default).""",
    )
    surface_warp: str = setting(
        "none",
        """Output warping of the response surface: ``"none"`` or ``"log"`` (the surface models
        ``log J``, prior ``log J_L``: costs stay positive).""",
    )
    acquisition: str = setting(
        "logei",
        """``"ei"`` (expected improvement in plain floating point, the 0.1 behaviour) or
        ``"logei"`` (log expected improvement, stable in the tails; a flat acquisition falls
        back to the posterior mean's minimiser, logged; the default).""",
    )
    polish: int = setting(
        600,
        """Evaluations of local polishing after DIRECT in every policy search (the acquisition
        and MB's ``argmin J_L``); 0: DIRECT alone (the 0.1 default).""",
    )
    refit: str = setting(
        "period",
        """MBMF: when the dynamics model is refitted and ``J_L`` redefined (Algorithm 1, lines
        12-14): ``"period"`` (every ``F`` iterations, the paper) or ``"auto"`` (after an
        iteration where the prior was wrong by more than ``refit_z`` of the errors the response
        surface expects of it, :meth:`mbmf.surface.ResponseSurface.prior_error`, or where the
        data have grown by ``refit_growth`` percent since the last fit; label
        ``MBMF (F=auto)``, ``F`` unused). Beyond the paper (its Section 7: "systematically
        finding the optimal update frequency").""",
    )
    refit_z: int = setting(
        5,
        """MBMF with ``refit="auto"``: the prior's error at the newest policy (in the standard
        deviations the response surface expects of it) above which the model is refitted.
        Chosen on design seeds 100-109 among 2, 3 and 5 (``scripts/refit_z_study.py``,
        docs/method.md).""",
    )
    refit_growth: int = setting(
        25,
        """MBMF with ``refit="auto"``: also refit once the dynamics data (transitions) have
        grown by this many percent since the model was last fitted, however right the prior
        was (0: only on the prior's error). Without it a model that is right where the
        search goes but has seen little is never refitted: on design seed 102 of the point
        mass every rollout stuck at obstacle 0 was predicted as such, and the trial ended
        there (docs/method.md).""",
    )
    prior: str = setting(
        "mean",
        """MBMF: the model's part of the response surface: ``"mean"`` (``J_L`` as its prior
        mean, Algorithm 1) or ``"distribution"`` (also the covariance of the Monte-Carlo
        particle costs of ``J_L`` added to its kernel, the paper's footnote to Section 5:
        "treat the full cost distribution as a prior"; :class:`mbmf.surface.ParticleCovariance`).
        Needs ``surface_warp="none"``.""",
    )
    seed: int = setting(
        0,
        """Trial seed: fixes the initial policies, the common random numbers and all restarts.""",
    )

    def __post_init__(self) -> None:
        from mbmf.task import task_names

        for name, kind in field_types().items():
            object.__setattr__(self, name, _checked(name, kind, getattr(self, name)))
        method = self.method.lower().replace("_", "+")
        if method not in METHODS:
            raise ConfigError(f"method must be one of {', '.join(METHODS)}; got {self.method!r}")
        object.__setattr__(self, "method", method)
        if self.task not in task_names():
            raise ConfigError(f"task must be one of {', '.join(task_names())}; got {self.task!r}")
        _at_least(self, "iterations", 1)
        _at_least(self, "n_init", 1)
        _at_least(self, "n_particles", 1)
        _at_least(self, "direct_maxfun", 1)
        _at_least(self, "gp_max_points", 2)
        _at_least(self, "gp_restarts", 0)
        _at_least(self, "gp_inducing", 0)
        _at_least(self, "surface_restarts", 0)
        if self.gp_fit not in ("gpy", "numpy"):
            raise ConfigError(f"gp_fit must be 'gpy' or 'numpy'; got {self.gp_fit!r}")
        if self.surface_lengthscale_prior not in (0, 1):
            raise ConfigError(
                f"surface_lengthscale_prior must be 0 or 1; got {self.surface_lengthscale_prior}"
            )
        _one_of(self, "gp_refit", ("warm", "best"))
        _one_of(self, "gp_mean", ("zero", "linear"))
        _one_of(self, "gp_stop", GP_STOP_RULES)
        _at_least(self, "gp_screen", 0)
        _at_least(self, "gp_restart_growth", 0)
        _one_of(self, "gp_kernels", GP_KERNELS)
        _one_of(self, "surface_bounds", ("legacy", "standard"))
        _one_of(self, "surface_warp", ("none", "log"))
        _one_of(self, "acquisition", ("ei", "logei"))
        _one_of(self, "refit", ("period", "auto"))
        _at_least(self, "refit_z", 1)
        _at_least(self, "refit_growth", 0)
        _one_of(self, "prior", ("mean", "distribution"))
        if method == "mbmf" and self.prior == "distribution" and self.surface_warp != "none":
            raise ConfigError(
                "prior='distribution' needs surface_warp='none' (the particle covariance is in "
                f"cost units); got surface_warp={self.surface_warp!r}"
            )
        _at_least(self, "polish", 0)
        from mbmf.models.registry import model_names, model_tasks

        if self.model not in model_names():
            raise ConfigError(
                f"model must be one of {', '.join(model_names())}; got {self.model!r}"
            )
        tasks = model_tasks(self.model)
        if method in ("mb", "mb+mf", "mbmf") and tasks is not None and self.task not in tasks:
            raise ConfigError(
                f"model {self.model!r} is a simulator of task {' or '.join(tasks)}; "
                f"it cannot be used on task {self.task!r}"
            )
        _at_least(self, "seed", 0)
        _at_least(self, "F", 1)
        _at_least(self, "K", 0)
        if self.gp_inducing == 1:
            raise ConfigError("gp_inducing must be 0 (exact GPs) or at least 2; got 1")
        if method == "mb+mf" and self.K < 1:
            raise ConfigError(f"K must be at least 1 for mb+mf (K=0 would be MF); got {self.K}")
        error = schedule_error(self.iterations, K=self.K if method == "mb+mf" else None)
        if error:
            raise ConfigError(error)
        _normalise_unused(self)
        if self.gp_kernels == "native":  # after the normalisation: only where a GP is learned
            from mbmf.models.kernels import require_native

            try:
                require_native()
            except RuntimeError as err:
                raise ConfigError(str(err)) from None
        if method != "mbmf" or self.refit == "auto":
            object.__setattr__(self, "F", 1)
        if method != "mb+mf":
            object.__setattr__(self, "K", 0)

    @property
    def method_value(self) -> Method:
        """The method with its setting (``K``, ``F`` or ``F=auto``): what the label names."""
        return Method(self.method, F=self.F, K=self.K, auto=self.refit == "auto")

    @property
    def label(self) -> str:
        """Human-readable method label, e.g. ``"MBMF (F=10)"`` (:attr:`Method.label`)."""
        return self.method_value.label

    @property
    def uses_model(self) -> bool:
        """Whether the method learns a dynamics model."""
        return self.method in ("mb", "mb+mf", "mbmf")

    def to_dict(self) -> dict:
        """All fields as a plain dict (stored with every result)."""
        return asdict(self)

    def replace(self, **changes) -> Config:
        """A copy with some fields changed (validated again)."""
        return Config(**{**self.to_dict(), **changes})


_KIND_NAMES = {
    bool: "a bool (True or False)",
    int: "an integer",
    float: "a number",
    str: "a string",
}


def _checked(name: str, kind: type, value):
    """``value`` as the field's type (numpy scalars to Python's), or a :class:`ConfigError`.
    A bool is not an integer here, and an integer is a number but not a bool."""
    if kind is bool:
        ok = isinstance(value, (bool, np.bool_))
    elif kind is int:
        ok = isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_))
    elif kind is float:
        ok = isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))
    else:
        ok = isinstance(value, kind)
    if not ok:
        raise ConfigError(
            f"{name} must be {_KIND_NAMES.get(kind, kind.__name__)}, got {value!r} "
            f"({type(value).__name__})"
        )
    return kind(value)


def field_types(cls: type | None = None) -> dict[str, type]:
    """Each field of the dataclass ``cls`` (default :class:`Config`) and its type, resolved
    (``bool``, ``int``, ``float`` or ``str``)."""
    return dict(_resolved_types(Config if cls is None else cls))


@functools.cache
def _resolved_types(cls: type) -> tuple[tuple[str, type], ...]:
    """:func:`field_types`, resolved once per class (every ``Config`` checks its fields)."""
    hints = typing.get_type_hints(cls)
    return tuple((f.name, hints[f.name]) for f in fields(cls))


def field_docs(cls: type | None = None) -> dict[str, str]:
    """Each field of the dataclass ``cls`` (default :class:`Config`) and its documentation
    (:func:`setting`; ``""`` for a field without)."""
    cls = Config if cls is None else cls
    return {f.name: f.metadata.get("doc", "") for f in fields(cls)}


def parse_value(name: str, text: str, cls: type | None = None):
    """The text ``text`` (a command-line value) as the value of field ``name`` of ``cls``
    (default :class:`Config`): ``"true"``/``"false"`` (also 1/0, yes/no) for a bool, digits for
    an integer; a :class:`ConfigError` names the field otherwise."""
    kinds = field_types(cls)
    if name not in kinds:
        raise ConfigError(f"no setting {name!r}; the settings are {', '.join(kinds)}")
    kind = kinds[name]
    if kind is bool:
        low = text.strip().lower()
        if low in ("true", "1", "yes"):
            return True
        if low in ("false", "0", "no"):
            return False
        raise ConfigError(f"{name} must be true or false; got {text!r}")
    if kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            raise ConfigError(f"{name} must be {_KIND_NAMES[kind]}; got {text!r}") from None
    return text


_GP_FIELDS = ("gp_max_points", "gp_inducing", "gp_restarts", "gp_fit")
"""Settings of the learned GP model (stored with their defaults when no GP is learned)."""
_NEW_GP_FIELDS = ("gp_refit", "gp_mean", "gp_stop", "gp_screen", "gp_restart_growth", "gp_kernels")
_SEARCH_FIELDS = ("surface_bounds", "surface_warp", "acquisition", "polish")
_MBMF_FIELDS = ("refit", "refit_z", "refit_growth", "prior")


def _normalise_unused(cfg: Config) -> None:
    """Set the fields a trial does not use to their neutral values (:data:`NEUTRAL`: the
    version-0.1 defaults, frozen), so that equal trials have equal store keys in every
    version: the GP settings where no GP is learned (a simulator model; MF and random
    search), the model where none is used, the search settings of random search. Only
    fields that no stored trial of version 0.1 varied are normalised where that would
    change an existing key (the GP fields of MF stay as given)."""
    defaults = {**{f.name: f.default for f in fields(cfg)}, **NEUTRAL}
    uses_model = cfg.method in ("mb", "mb+mf", "mbmf")
    unused: list[str] = []
    if not uses_model or cfg.model != "gp":
        unused += _NEW_GP_FIELDS
    if uses_model and cfg.model != "gp":
        unused += _GP_FIELDS
        from mbmf.models.registry import is_deterministic

        if is_deterministic(cfg.model):
            unused.append("n_particles")  # every particle is the same
    if not uses_model:
        unused.append("model")
    if cfg.method == "random":
        unused += _SEARCH_FIELDS
    if cfg.method != "mbmf":
        unused += _MBMF_FIELDS
    elif cfg.refit != "auto":
        unused += ["refit_z", "refit_growth"]
    for name in unused:
        object.__setattr__(cfg, name, defaults[name])


def schedule_error(
    iterations: int, *, F: int | None = None, K: int | None = None, name: str | None = None
) -> str | None:
    """What is wrong with MBMF's refit period ``F`` or MB+MF's switch point ``K`` for a
    trial of ``iterations`` iterations (``None`` if nothing): ``F`` at most ``iterations``
    (Algorithm 1 refits the model every ``F`` iterations; a larger ``F`` would never refit
    it), ``K`` below ``iterations`` (MB+MF runs MB for ``K`` iterations, then MF).

    The one rule of the command line and the notebooks' parameters (:func:`mbmf.notebook.check`);
    ``name`` is how the value is called in the message (default ``"F"`` or ``"K"``).
    :class:`Config` checks ``K`` by it, and lets ``F`` exceed ``iterations``: such a
    configuration is the first iterations of a longer trial (a stored trial's first
    iterations re-run, :mod:`mbmf.numerics`) or MBMF with a model that is not learned.
    """
    if F is not None and F > iterations:
        return (
            f"{name or 'F'} must be at most iterations ({iterations}): it is MBMF's refit "
            f"period, and a larger one would never refit the model; got {F}"
        )
    if K is not None and K >= iterations:
        return (
            f"{name or 'K'} must be smaller than iterations ({iterations}): it is MB+MF's "
            f"switch point from MB to MF; got {K}"
        )
    return None


def _one_of(cfg: Config, name: str, allowed: tuple[str, ...]) -> None:
    value = getattr(cfg, name)
    if value not in allowed:
        raise ConfigError(f"{name} must be one of {', '.join(allowed)}; got {value!r}")


def _at_least(cfg: Config, name: str, low: int) -> None:
    value = getattr(cfg, name)
    if value < low:
        raise ConfigError(f"{name} must be at least {low}; got {value}")
