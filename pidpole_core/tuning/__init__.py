"""Design: from a plant to PID gains.

* :mod:`.matching` -- :func:`gains`, coefficient matching against the desired closed-loop
  polynomial (the pole types, the Kp expressions);
* :mod:`.sampling` -- :class:`DesignSpace`, :data:`PRESETS`, seeded sample blocks;
* :mod:`.pipeline` -- :func:`design`, the Monte Carlo design in shards (sample, match, test
  stability, then the reduction step);
* :mod:`.targets` -- robustness targets (Ms, Pm) with the true delay, for many controllers;
* :mod:`.centroid` -- the robust centroid of a stable set, :mod:`.clustering` -- its
  modality check (compiled k-means and silhouettes);
* :mod:`.baselines` -- the classical rules SIMC, AMIGO and IMC for the same plant.
"""

from typing import TYPE_CHECKING

from .._lazy import install_lazy_exports

if TYPE_CHECKING:
    from .baselines import amigo, baseline_gains, imc, simc
    from .matching import POLE_TYPES, gains
    from .pipeline import DesignConfig, DesignResult, design
    from .sampling import PRESETS, DesignSpace

install_lazy_exports(
    __name__,
    {
        "DesignConfig": ".pipeline",
        "DesignResult": ".pipeline",
        "DesignSpace": ".sampling",
        "POLE_TYPES": ".matching",
        "PRESETS": ".sampling",
        "amigo": ".baselines",
        "baseline_gains": ".baselines",
        "design": ".pipeline",
        "gains": ".matching",
        "imc": ".baselines",
        "simc": ".baselines",
    },
)

__all__ = [
    "POLE_TYPES",
    "PRESETS",
    "DesignConfig",
    "DesignResult",
    "DesignSpace",
    "amigo",
    "baseline_gains",
    "design",
    "gains",
    "imc",
    "simc",
]
