"""The exceptions of the public functions (as :mod:`sklearn.exceptions`)."""

from __future__ import annotations

__all__ = ["DataError", "OptionError"]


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


class DataError(ValueError):
    """Logged data that cannot be used: ``column`` names the series (``t``, ``u``, ``y`` as
    :func:`pidpole_core.plants.identification.identify` takes them), ``problem`` what is wrong.

    Examples
    --------
    >>> str(DataError("u", "the input is constant"))
    'u: the input is constant'
    """

    def __init__(self, column: str, problem: str) -> None:
        super().__init__(f"{column}: {problem}")
        self.column = column
        self.problem = problem
