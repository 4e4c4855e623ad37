"""Implementation: the controller as a plant runs it.

* :mod:`.forms` -- parallel, standard (ISA) and series forms, the derivative filter, discrete
  time (:func:`convert`, :func:`discretize`).
"""

from typing import TYPE_CHECKING

from .._lazy import install_lazy_exports

if TYPE_CHECKING:
    from .forms import convert, discretize, standard_form

install_lazy_exports(
    __name__, {"convert": ".forms", "discretize": ".forms", "standard_form": ".forms"}
)

__all__ = ["convert", "discretize", "standard_form"]
