"""Analysis: what a controller does on a plant.

* :mod:`.pade` -- Padé models of the delay; :mod:`.loop` -- the loop polynomial and transfer
  functions; :mod:`.stability` -- Routh and eigenvalue tests, batched;
* :mod:`.delay` -- stability and margins with the exact delay;
* :mod:`.lti` -- realisations, H2 and H-infinity norms, impulse responses;
* :mod:`.measures` -- :func:`evaluate`, the performance measures of one controller;
* :mod:`.timeresp` -- :func:`responses`, set-point and load step responses (saturation,
  anti-windup, set-point weights), Padé invariance, pole-zero maps;
* :mod:`.robustness` -- perturbation robustness and iso-performance grids, :mod:`.batch` --
  the grids' measures in one batch.
"""

from typing import TYPE_CHECKING

from .._lazy import install_lazy_exports

if TYPE_CHECKING:
    from .delay import exact_margins, exact_stable
    from .loop import controller_transfer_function, loop_transfer_function
    from .measures import MEASURE_KEYS, Evaluation, evaluate
    from .robustness import iso_performance, max_allowable_perturbation
    from .timeresp import Responses, responses

install_lazy_exports(
    __name__,
    {
        "Evaluation": ".measures",
        "MEASURE_KEYS": ".measures",
        "Responses": ".timeresp",
        "controller_transfer_function": ".loop",
        "evaluate": ".measures",
        "exact_margins": ".delay",
        "exact_stable": ".delay",
        "iso_performance": ".robustness",
        "loop_transfer_function": ".loop",
        "max_allowable_perturbation": ".robustness",
        "responses": ".timeresp",
    },
)

__all__ = [
    "MEASURE_KEYS",
    "Evaluation",
    "Responses",
    "controller_transfer_function",
    "evaluate",
    "exact_margins",
    "exact_stable",
    "iso_performance",
    "loop_transfer_function",
    "max_allowable_perturbation",
    "responses",
]
