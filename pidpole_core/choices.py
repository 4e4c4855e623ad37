"""The named choices of every operation, declared once, in a module that loads nothing.

The library validates against these tuples, the command line offers them as ``choices``, and
the service's request models spell them as ``Literal`` types that a test holds equal to them
(``tests/test_options.py``), so a new choice is added here and nowhere else.
"""

from __future__ import annotations

# design (pidpole_core.tuning)
#: closed-loop pole types of the design (docs/method.md §5)
POLE_TYPES = ("complex", "real", "mixed")
#: coefficient-matching variants: derived, or the paper's printed closed forms
FORMULAS = ("derived", "printed")
#: Kp expressions the paper compares (``lsq`` and s5.. at higher Padé orders are opt-in)
DEFAULT_KP_FROM = ("s1", "s2", "s3", "s4")
#: "pade": Routh on the Padé loop polynomial; "exact": the loop with e^{-Ls}
STABILITY_MODES = ("pade", "exact")
#: named design boxes (:data:`pidpole_core.tuning.sampling.PRESETS`)
PRESET_NAMES = ("stated", "published")
#: the unit of the box's omega_cl: rad/s, or 1/tau with tau the plant's time scale
BOX_SCALES = ("absolute", "plant")

# identification (pidpole_core.plants)
#: model structures :func:`pidpole_core.plants.identification.identify` fits: the best by
#: the information criterion, or one lag, two real lags, an underdamped pair
STRUCTURES = ("auto", "foptd", "overdamped", "underdamped")
#: delimiters of a log (:mod:`pidpole_core.plants.logs`)
LOG_DELIMITERS = (",", ";", "tab", "whitespace")
#: units of a log's numeric time column
LOG_TIME_UNITS = ("s", "ms", "min", "h")

# implementation (pidpole_core.implement)
#: discretisations of :func:`pidpole_core.implement.forms.convert`
DISCRETIZATIONS = ("tustin", "backward", "forward")
#: time units of the standard-form parameters
TIME_UNITS = ("s", "min")

# analysis (pidpole_core.analysis)
#: anti-windup schemes of :func:`pidpole_core.analysis.timeresp.responses`
ANTI_WINDUP = ("back-calculation", "conditional", "none")

# studies (pidpole_core.studies)
#: what a fitted tuning rule's gains are scaled by (:mod:`pidpole_core.studies.rules`)
SCALINGS = ("none", "K", "dc_gain")
#: how the term set of a tuning rule is chosen
TERM_CHOICES = ("auto", "stated", "linear", "best")
#: the generated code's default name (``pidpole export --name``): the C struct and functions;
#: the ST block upper-cased, the Python class in CamelCase
EXPORT_NAME = "pidpole_pid"
