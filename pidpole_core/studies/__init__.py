"""Studies: designs across plants and what they tell.

* :mod:`.runner` -- :func:`study`, robust designs of several plants with robustness, rules,
  tests and cost;
* :mod:`.comparison` -- :func:`compare`, one design beside SIMC, AMIGO and IMC;
* :mod:`.rules` -- :func:`fit_tuning_rules`, gains as polynomials in L/T and zeta;
* :mod:`.stats` -- hypothesis tests on the stable sets; :mod:`.report` -- the HTML report.
"""

from typing import TYPE_CHECKING

from .._lazy import install_lazy_exports

if TYPE_CHECKING:
    from .comparison import compare
    from .report import render_report
    from .rules import TuningRule, fit_tuning_rules
    from .runner import StudyConfig, StudyResult, study

install_lazy_exports(
    __name__,
    {
        "StudyConfig": ".runner",
        "StudyResult": ".runner",
        "TuningRule": ".rules",
        "compare": ".comparison",
        "fit_tuning_rules": ".rules",
        "render_report": ".report",
        "study": ".runner",
    },
)

__all__ = [
    "StudyConfig",
    "StudyResult",
    "TuningRule",
    "compare",
    "fit_tuning_rules",
    "render_report",
    "study",
]
