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

The building blocks (Padé polynomials, the loop polynomial, Routh, the distributed pipeline's
steps) stay in their modules: :mod:`pidpole_core.pade`, :mod:`pidpole_core.loop`,
:mod:`pidpole_core.stability`, :mod:`pidpole_core.pipeline`.
"""

from importlib.metadata import PackageNotFoundError, version
from typing import TYPE_CHECKING

from ._lazy import install_lazy_exports

if TYPE_CHECKING:
    from .baselines import amigo, baseline_gains, imc, simc
    from .compare import compare
    from .delay import exact_margins, exact_stable
    from .gains import POLE_TYPES, gains
    from .loop import controller_transfer_function, loop_transfer_function
    from .measures import MEASURE_KEYS, Evaluation, evaluate
    from .pipeline import DesignConfig, DesignResult, design
    from .plant import SOPTD, test_bench
    from .responses import responses
    from .robustness import iso_performance, max_allowable_perturbation
    from .rules import TuningRule, fit_tuning_rules
    from .sampling import PRESETS, DesignSpace
    from .study import StudyResult, study

#: where each public name lives: imported on first use (PEP 562), so that a command's
#: ``--help`` does not load scipy, scikit-learn and python-control
_EXPORTS = {
    "DesignConfig": ".pipeline",
    "DesignResult": ".pipeline",
    "DesignSpace": ".sampling",
    "Evaluation": ".measures",
    "MEASURE_KEYS": ".measures",
    "POLE_TYPES": ".gains",
    "PRESETS": ".sampling",
    "SOPTD": ".plant",
    "StudyResult": ".study",
    "TuningRule": ".rules",
    "amigo": ".baselines",
    "baseline_gains": ".baselines",
    "compare": ".compare",
    "controller_transfer_function": ".loop",
    "design": ".pipeline",
    "evaluate": ".measures",
    "exact_margins": ".delay",
    "exact_stable": ".delay",
    "fit_tuning_rules": ".rules",
    "gains": ".gains",
    "imc": ".baselines",
    "iso_performance": ".robustness",
    "loop_transfer_function": ".loop",
    "max_allowable_perturbation": ".robustness",
    "responses": ".responses",
    "simc": ".baselines",
    "study": ".study",
    "test_bench": ".plant",
}


install_lazy_exports(__name__, _EXPORTS)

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
