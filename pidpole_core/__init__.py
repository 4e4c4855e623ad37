"""pidpole_core: robust PID design for SOPTD processes by dominant pole placement.

The numerical core (no web, queue or database imports); ``docs/method.md`` is its reference.
The public API, by topic:

* plants: :class:`SOPTD` (with python-control interop), :func:`test_bench`;
* design: :func:`design`, :class:`DesignResult`, :class:`DesignConfig`, :class:`DesignSpace`,
  :data:`PRESETS`, :func:`gains`;
* evaluation: :func:`evaluate`, :func:`exact_stable`, :func:`exact_margins`,
  :func:`loop_transfer_function`, :func:`responses`;
* robustness: :func:`max_allowable_perturbation`, :func:`iso_performance`;
* baselines and comparison: :func:`baseline_gains`, :func:`simc`, :func:`amigo`, :func:`imc`,
  :func:`compare`;
* studies and rules: :func:`study`, :func:`fit_tuning_rules`.

The packages follow a practitioner's path, each with its table of contents:

* :mod:`pidpole_core.plants` -- the model: SOPTD plants, identification from data, the half
  rule;
* :mod:`pidpole_core.tuning` -- the design: coefficient matching, sampling, the pipeline,
  targets, the centroid and its modality check, the classical rules;
* :mod:`pidpole_core.analysis` -- what a controller does: Padé models, the loop, stability,
  the exact delay, norms, measures, time responses, robustness;
* :mod:`pidpole_core.implement` -- the controller as implemented: forms, filter, discrete time;
* :mod:`pidpole_core.studies` -- across plants: studies, comparison, tuning rules, tests,
  reports;
* :mod:`pidpole_core.figures`, :mod:`pidpole_core.cli`, and :mod:`pidpole_core.choices` (the
  named options every face offers).

Module paths of earlier releases (``pidpole_core.gains``, ...) still import, with a
``DeprecationWarning`` (:mod:`pidpole_core._moved`).
"""

from importlib.metadata import PackageNotFoundError, version
from typing import TYPE_CHECKING

from . import _moved
from ._lazy import install_lazy_exports

if TYPE_CHECKING:
    from .analysis.delay import exact_margins, exact_stable
    from .analysis.loop import controller_transfer_function, loop_transfer_function
    from .analysis.measures import MEASURE_KEYS, Evaluation, evaluate
    from .analysis.robustness import iso_performance, max_allowable_perturbation
    from .analysis.timeresp import responses
    from .plants.plant import SOPTD, test_bench
    from .studies.comparison import compare
    from .studies.rules import TuningRule, fit_tuning_rules
    from .studies.runner import StudyResult, study
    from .tuning.baselines import amigo, baseline_gains, imc, simc
    from .tuning.matching import POLE_TYPES, gains
    from .tuning.pipeline import DesignConfig, DesignResult, design
    from .tuning.sampling import PRESETS, DesignSpace

#: where each public name lives: imported on first use (PEP 562), so that a command's
#: ``--help`` does not load scipy, scikit-learn and python-control
_EXPORTS = {
    "DesignConfig": ".tuning.pipeline",
    "DesignResult": ".tuning.pipeline",
    "DesignSpace": ".tuning.sampling",
    "Evaluation": ".analysis.measures",
    "MEASURE_KEYS": ".analysis.measures",
    "POLE_TYPES": ".tuning.matching",
    "PRESETS": ".tuning.sampling",
    "SOPTD": ".plants.plant",
    "StudyResult": ".studies.runner",
    "TuningRule": ".studies.rules",
    "amigo": ".tuning.baselines",
    "baseline_gains": ".tuning.baselines",
    "compare": ".studies.comparison",
    "controller_transfer_function": ".analysis.loop",
    "design": ".tuning.pipeline",
    "evaluate": ".analysis.measures",
    "exact_margins": ".analysis.delay",
    "exact_stable": ".analysis.delay",
    "fit_tuning_rules": ".studies.rules",
    "gains": ".tuning.matching",
    "imc": ".tuning.baselines",
    "iso_performance": ".analysis.robustness",
    "loop_transfer_function": ".analysis.loop",
    "max_allowable_perturbation": ".analysis.robustness",
    "responses": ".analysis.timeresp",
    "simc": ".tuning.baselines",
    "study": ".studies.runner",
    "test_bench": ".plants.plant",
}


install_lazy_exports(__name__, _EXPORTS)
_moved.install()

try:
    __version__ = version("pidpole")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0+unknown"

__all__ = [
    "MEASURE_KEYS",
    "POLE_TYPES",
    "PRESETS",
    "SOPTD",
    "DesignConfig",
    "DesignResult",
    "DesignSpace",
    "Evaluation",
    "StudyResult",
    "TuningRule",
    "__version__",
    "amigo",
    "baseline_gains",
    "compare",
    "controller_transfer_function",
    "design",
    "evaluate",
    "exact_margins",
    "exact_stable",
    "fit_tuning_rules",
    "gains",
    "imc",
    "iso_performance",
    "loop_transfer_function",
    "max_allowable_perturbation",
    "responses",
    "simc",
    "study",
    "test_bench",
]
