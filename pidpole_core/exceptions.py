"""The exceptions of the public functions (as :mod:`sklearn.exceptions`)."""

from __future__ import annotations

__all__ = ["OptionError"]


class OptionError(ValueError):
    """A parameter of a public function has a value it cannot take.

    ``option`` is the parameter's name as the library spells it (``pade_order``), ``problem``
    the rest of the message (``must be >= 1, got 0``): the command line names the flag that
    sets the option and the service the request's field, with no parsing of the text.

    Examples
    --------
    >>> err = OptionError("pade_order", "must be >= 1, got 0")
    >>> str(err), isinstance(err, ValueError)
    ('pade_order must be >= 1, got 0', True)
    """

    def __init__(self, option: str, problem: str) -> None:
        super().__init__(f"{option} {problem}")
        self.option = option
        self.problem = problem
