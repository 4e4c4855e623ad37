"""The plant: the SOPTD model, and how to get one from data or from a higher-order model.

* :mod:`.plant` -- :class:`SOPTD` (with python-control interop), :func:`test_bench`;
* :mod:`.identification` -- :func:`identify`, an SOPTD model from logged ``(t, u, y)``;
* :mod:`.halfrule` -- :func:`half_rule`, Skogestad's model reduction to SOPTD.
"""

from typing import TYPE_CHECKING

from .._lazy import install_lazy_exports

if TYPE_CHECKING:
    from .halfrule import HalfRule, half_rule
    from .identification import Identification, identify, read_csv
    from .plant import SOPTD, test_bench

install_lazy_exports(
    __name__,
    {
        "HalfRule": ".halfrule",
        "Identification": ".identification",
        "SOPTD": ".plant",
        "half_rule": ".halfrule",
        "identify": ".identification",
        "read_csv": ".identification",
        "test_bench": ".plant",
    },
)

__all__ = [
    "SOPTD",
    "HalfRule",
    "Identification",
    "half_rule",
    "identify",
    "read_csv",
    "test_bench",
]
