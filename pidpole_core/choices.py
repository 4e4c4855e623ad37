"""Named choices of the public functions, in a module that loads nothing: the command line's
parser offers them without importing the numerics behind them."""

from __future__ import annotations

#: anti-windup schemes of :func:`pidpole_core.analysis.timeresp.responses`
ANTI_WINDUP = ("back-calculation", "conditional", "none")
#: what a fitted tuning rule's gains are scaled by (:mod:`pidpole_core.studies.rules`)
SCALINGS = ("none", "K", "dc_gain")
#: how the term set of a tuning rule is chosen
TERM_CHOICES = ("auto", "stated", "linear", "best")
