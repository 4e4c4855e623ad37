"""The PID controller as it is implemented: forms, derivative filter, discrete time
(docs/method.md §18).

* parallel ``Kp + Ki/s + Kd s`` (what the design returns);
* standard (ISA) ``Kc (1 + 1/(Ti s) + Td s)``: ``Kc = Kp``, ``Ti = Kp/Ki``, ``Td = Kd/Kp``;
* series (interacting) ``Kc' (1 + 1/(Ti' s)) (1 + Td' s)``, which exists only when its zeros are
  real, ``Ti >= 4 Td``: ``Ti' = Ti/2 (1 + r)``, ``Td' = Ti/2 (1 - r)``, ``Kc' = Kc/2 (1 + r)``
  with ``r = sqrt(1 - 4 Td/Ti)``;
* the derivative filter of MATLAB's PIDF, ``Kp + Ki/s + Kd s/(Tf s + 1)``, given as ``Tf`` or as
  ``N`` with ``Tf = Td / N``;
* discrete coefficients for a sample time ``Ts``: ``C(z) = (b0 + b1 z^-1 + b2 z^-2) /
  (1 + a1 z^-1 + a2 z^-2)`` by Tustin (``s = 2/Ts (z-1)/(z+1)``), backward Euler
  (``s = (z-1)/(Ts z)``) or forward Euler (``s = (z-1)/Ts``), and the difference equations in
  position form (``u[k]``) and velocity form (``du[k] = u[k] - u[k-1]``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..choices import DISCRETIZATIONS, TIME_UNITS
from ..exceptions import OptionError

__all__ = [
    "DISCRETIZATIONS",
    "convert",
    "discretize",
    "filter_time",
    "from_series",
    "from_standard",
    "implementable",
    "series_form",
    "standard_form",
    "to_series",
    "to_standard",
]

#: seconds per time unit of the reported times
_UNITS = dict(zip(TIME_UNITS, (1.0, 60.0), strict=True))


def to_standard(Kp: float, Ki: float, Kd: float) -> tuple[float, float, float]:
    """``(Kc, Ti, Td)`` of a parallel PID (``Ti`` is infinite without integral action).

    Examples
    --------
    >>> to_standard(2.0, 0.5, 1.0)
    (2.0, 4.0, 0.5)
    """
    if Kp == 0:
        raise ValueError("the standard form needs Kp != 0 (Kc = Kp)")
    return float(Kp), (Kp / Ki if Ki != 0 else math.inf), Kd / Kp


def standard_form(Kp: float, Ki: float, Kd: float) -> dict[str, float] | None:
    """``{"Kc", "Ti", "Td"}`` of a parallel PID, ``None`` when ``Kp = 0`` (no standard form)."""
    if Kp == 0:
        return None
    Kc, Ti, Td = to_standard(Kp, Ki, Kd)
    return {"Kc": Kc, "Ti": Ti, "Td": Td}


def implementable(standard: Any, pi: bool = False) -> bool:
    """Whether a standard form ``{"Kc", "Ti", "Td"}`` has every parameter positive (``Td = 0``
    allowed for a PI): a PID a plant's controller block can be set to.

    Examples
    --------
    >>> implementable({"Kc": 1.0, "Ti": 2.0, "Td": 0.5}), implementable(standard_form(-1, 1, 1))
    (True, False)
    """
    if standard is None:
        return False
    kc, ti, td = standard["Kc"], standard["Ti"], standard["Td"]
    return bool(kc > 0 and ti > 0 and (td > 0 or (pi and td == 0)))


def series_form(Kp: float, Ki: float, Kd: float) -> dict[str, float] | None:
    """``{"Kc", "Ti", "Td"}`` of the series form (:func:`to_series`), ``None`` where it does
    not exist (``Kp = 0``, ``Ti <= 0`` or complex zeros).

    Examples
    --------
    >>> {k: round(v, 12) for k, v in series_form(7.0 / 3.0, 1.0 / 3.0, 2.0).items()}
    {'Kc': 2.0, 'Ti': 6.0, 'Td': 1.0}
    """
    if Kp == 0:
        return None
    try:
        Kc, Ti, Td = to_series(*to_standard(Kp, Ki, Kd))
    except ValueError:
        return None
    return {"Kc": Kc, "Ti": Ti, "Td": Td}


def filter_time(Kp: float, Kd: float, N: float | None = None, Tf: float | None = None) -> float:
    """The derivative filter's ``Tf`` from ``N`` (``Tf = Td / N``, ``Td = Kd / Kp``) or as given;
    0 without a filter."""
    if N is not None and Tf is not None:
        raise ValueError("give the filter as N or as Tf, not both")
    if N is not None:
        if not N > 0:
            raise OptionError("N", "must be > 0")
        if Kp == 0 or Kd / Kp <= 0:
            raise ValueError("a filter given as N needs Td = Kd/Kp > 0")
        return Kd / Kp / N
    if Tf is not None and not (math.isfinite(Tf) and Tf >= 0):
        raise OptionError("Tf", "must be a finite number >= 0")
    return float(Tf or 0.0)


def from_standard(Kc: float, Ti: float, Td: float) -> tuple[float, float, float]:
    """``(Kp, Ki, Kd)`` of a standard-form PID (``Ti = inf``: no integral action)."""
    if Ti == 0:
        raise OptionError("Ti", "must be non-zero")
    return float(Kc), (Kc / Ti if math.isfinite(Ti) else 0.0), Kc * Td


def to_series(Kc: float, Ti: float, Td: float) -> tuple[float, float, float]:
    """``(Kc', Ti', Td')`` of the series form; ``ValueError`` when ``Ti < 4 Td`` (complex
    zeros: no series form exists).

    Examples
    --------
    >>> from_series(2.0, 6.0, 1.0) == (7.0 / 3.0, 7.0, 6.0 / 7.0)
    True
    >>> [round(v, 12) for v in to_series(7.0 / 3.0, 7.0, 6.0 / 7.0)]
    [2.0, 6.0, 1.0]
    """
    if not math.isfinite(Ti):
        return float(Kc), math.inf, float(Td)  # PD: the series form is the same
    if Ti <= 0:
        raise ValueError(f"the series form needs Ti > 0, got {Ti:.6g}")
    disc = 1.0 - 4.0 * Td / Ti
    if disc < 0:
        raise ValueError(
            f"no series form: Ti = {Ti:.6g} < 4 Td = {4.0 * Td:.6g} (the zeros are complex)"
        )
    r = math.sqrt(disc)
    return Kc * (1.0 + r) / 2.0, Ti * (1.0 + r) / 2.0, Ti * (1.0 - r) / 2.0


def from_series(Kc: float, Ti: float, Td: float) -> tuple[float, float, float]:
    """``(Kc, Ti, Td)`` (standard form) of a series-form PID ``(Kc', Ti', Td')``."""
    if not math.isfinite(Ti):
        return float(Kc), math.inf, float(Td)
    return Kc * (1.0 + Td / Ti), Ti + Td, Ti * Td / (Ti + Td)


def _filtered_tf(Kp: float, Ki: float, Kd: float, Tf: float) -> tuple[np.ndarray, np.ndarray]:
    """Descending ``num, den`` in ``s`` of ``Kp + Ki/s + Kd s/(Tf s + 1)``."""
    num = np.array([Kp * Tf + Kd, Kp + Ki * Tf, Ki])
    den = np.array([Tf, 1.0, 0.0])
    return num, den


def discretize(
    Kp: float, Ki: float, Kd: float, Tf: float, Ts: float, method: str = "tustin"
) -> tuple[list[float], list[float]]:
    """``(b, a)`` of ``C(z) = (b0 + b1 z^-1 + b2 z^-2) / (1 + a1 z^-1 + a2 z^-2)``, ``a[0] = 1``.

    Examples
    --------
    >>> b, a = discretize(1.0, 0.5, 0.0, 0.0, 0.1, "backward")   # PI: Kp + Ki Ts z/(z-1)
    >>> [round(v, 12) for v in b], a
    ([1.05, -1.0, 0.0], [1.0, -1.0, 0.0])
    """
    if method not in DISCRETIZATIONS:
        raise OptionError("method", f"must be one of {', '.join(DISCRETIZATIONS)}, got {method!r}")
    if not (Ts > 0 and math.isfinite(Ts)):
        raise OptionError("Ts", "must be a positive sample time")
    if method == "forward" and Tf == 0 and Kd != 0:
        raise ValueError("forward Euler of an unfiltered derivative is not causal: give a filter")
    num, den = _filtered_tf(Kp, Ki, Kd, Tf)
    # s = p(z) / q(z), p and q of degree 1 (descending in z)
    p, q = {
        "tustin": (np.array([2.0, -2.0]), np.array([Ts, Ts])),
        "backward": (np.array([1.0, -1.0]), np.array([Ts, 0.0])),
        "forward": (np.array([1.0, -1.0]), np.array([0.0, Ts])),
    }[method]

    def in_z(poly: np.ndarray) -> np.ndarray:  # poly(s) q(z)^2, descending in z
        out = np.zeros(3)
        for k, c in enumerate(poly):  # c s^(2-k)
            term = np.array([1.0])
            for _ in range(2 - k):
                term = np.polymul(term, p)
            for _ in range(k):
                term = np.polymul(term, q)
            out = np.polyadd(out, c * term)
        return np.concatenate([np.zeros(3 - out.size), out])

    bz, az = in_z(num), in_z(den)
    # descending in z of degree 2 is ascending in z^-1 once divided by z^2; a zero leading
    # coefficient (forward Euler without a filter) is one power of z less in both
    shift = int(np.flatnonzero(az != 0)[0])
    if np.any(bz[:shift] != 0):
        raise ValueError("the discrete controller is not causal for this method and filter")
    az = np.concatenate([az[shift:], np.zeros(shift)])
    bz = np.concatenate([bz[shift:], np.zeros(shift)])
    return [float(v) for v in bz / az[0]], [float(v) for v in az / az[0]]


def convert(
    Kp: float,
    Ki: float,
    Kd: float,
    *,
    N: float | None = None,
    Tf: float | None = None,
    Ts: float | None = None,
    method: str = "tustin",
    units: str = "s",
    proportional_band: bool = False,
) -> dict[str, Any]:
    """Every form of the PID ``(Kp, Ki, Kd)`` (gains per second, ``Kd`` in seconds).

    ``N`` or ``Tf`` (seconds) adds the derivative filter ``Tf = Td / N``; ``Ts`` (seconds) the
    discrete coefficients by ``method``. ``units="min"`` reports ``Ti``, ``Td`` and ``Tf`` in
    minutes; ``proportional_band`` adds ``PB = 100 / Kc`` (percent) to the standard form.

    Returns ``{"parallel", "standard", "series" (None without one), "series_note", "Tf",
    "units", "discrete" (None without Ts), "warnings"}``; ``discrete`` holds ``Ts``,
    ``method``, ``b``, ``a``, the controller's ``poles`` (``[re, im]``), and the difference
    equations ``position`` and ``velocity``; ``warnings`` says when a pole is outside the unit
    circle, or on it other than the integrator's ``z = 1``, or the filter is faster than half
    the sample period.

    Examples
    --------
    >>> doc = convert(1.0, 1.0, 1.0, N=10)
    >>> doc["standard"], doc["Tf"]
    ({'Kc': 1.0, 'Ti': 1.0, 'Td': 1.0}, 0.1)
    >>> doc["series"] is None, doc["series_note"].startswith("no series form")
    (True, True)
    """
    values = (Kp, Ki, Kd, *(v for v in (N, Tf, Ts) if v is not None))
    if not all(math.isfinite(float(v)) for v in values):
        raise ValueError("gains, N, Tf and Ts must be finite")
    if units not in _UNITS:
        raise OptionError("units", f"must be one of {', '.join(_UNITS)}, got {units!r}")
    scale = _UNITS[units]
    Kc, Ti, Td = to_standard(Kp, Ki, Kd)
    standard: dict[str, float] = {"Kc": Kc, "Ti": Ti / scale, "Td": Td / scale}
    if proportional_band:
        standard["PB"] = 100.0 / Kc
    try:  # the series form scales with the time unit: convert in the reported unit
        s_kc, s_ti, s_td = to_series(Kc, Ti / scale, Td / scale)
        series: dict[str, float] | None = {"Kc": s_kc, "Ti": s_ti, "Td": s_td}
        note = "real zeros: the series form exists"
    except ValueError as exc:
        series, note = None, str(exc)
    tf = filter_time(Kp, Kd, N, Tf)
    doc: dict[str, Any] = {
        "parallel": {"Kp": float(Kp), "Ki": float(Ki), "Kd": float(Kd)},
        "standard": standard,
        "series": series,
        "series_note": note,
        "Tf": tf / scale,
        "units": units,
        "discrete": None,
    }
    doc["warnings"] = []
    if Ts is not None:
        with np.errstate(all="ignore"):  # overflow is refused below, not warned of
            b, a = discretize(Kp, Ki, Kd, tf, float(Ts), method)
        if not all(math.isfinite(v) for v in (*b, *a)):
            raise OptionError(
                "Ts", f"gives non-finite coefficients at {float(Ts):.4g}: choose another"
            )
        poles = np.roots(a) if any(a[1:]) else np.array([])
        doc["discrete"] = {
            "Ts": float(Ts) / scale,
            "method": method,
            "b": b,
            "a": a,
            "poles": [[float(z.real), float(z.imag)] for z in poles],
            "position": _position(b, a),
            "velocity": _velocity(b, a),
        }
        zeros = np.roots(b) if len(b) > 1 and any(b[1:]) else np.array([])
        doc["warnings"] = _discrete_warnings(poles, zeros, tf, float(Ts), method)
    return doc


def _discrete_warnings(
    poles: np.ndarray, zeros: np.ndarray, Tf: float, Ts: float, method: str
) -> list[str]:
    """What is wrong with the discrete controller: a pole outside the unit circle, or on it
    other than the integrator's ``z = 1``, and a filter faster than the sampling. A pole that
    a zero cancels (a PI written as a second-order difference equation) is no pole."""
    out = []
    for z in poles:
        r = abs(complex(z))
        if abs(complex(z) - 1.0) < 1e-9:
            continue  # the integrator
        if zeros.size and np.min(np.abs(zeros - z)) < 1e-9 * max(1.0, r):
            continue
        where = f"{complex(z).real:.4g}" + (f"{complex(z).imag:+.4g}j" if abs(z.imag) > 0 else "")
        if r > 1.0 + 1e-9:
            fix = (
                f"forward Euler needs Ts < 2 Tf (here Ts {Ts:.4g}, Tf {Tf:.4g}): use tustin "
                "or backward, or a smaller Ts"
                if method == "forward"
                else "choose a smaller Ts"
            )
            out.append(f"unstable: the discrete controller has a pole at z = {where}; {fix}")
        elif r > 1.0 - 1e-9:
            why = (
                f"forward Euler at Ts = 2 Tf (Ts {Ts:.4g}, Tf {Tf:.4g}); use tustin or "
                "backward, or a smaller Ts"
                if method == "forward" and Tf > 0
                else "a derivative without a filter; add a filter (filter_n or filter_tf)"
            )
            out.append(
                f"rings at the Nyquist frequency: a pole at z = {where} on the unit circle ({why})"
            )
    if 0.0 < Tf < Ts / 2.0:
        out.append(
            f"the derivative filter Tf = {Tf:.4g} is faster than half the sample period "
            f"({Ts / 2:.4g}): sampled at Ts it cannot act; choose Tf >= Ts / 2"
        )
    return out


def _equation(lhs: str, terms: list[tuple[float, str]]) -> str:
    """``lhs = c1 x1 + c2 x2 ...`` with the signs written as operators, zero terms left out."""
    out = ""
    for c, name in terms:
        if c == 0:
            continue
        sign = "-" if c < 0 else "+"
        value = "" if abs(c) == 1 else f"{abs(c):.10g} "
        out += f" {sign} {value}{name}" if out else f"{'-' if c < 0 else ''}{value}{name}"
    return f"{lhs} = {out or '0'}"


def _lagged(coefficients: list[float], name: str, start: int) -> list[tuple[float, str]]:
    return [(c, f"{name}[k-{k}]" if k else f"{name}[k]") for k, c in enumerate(coefficients, start)]


def _position(b: list[float], a: list[float]) -> str:
    """``u[k] = -a1 u[k-1] - a2 u[k-2] + b0 e[k] + b1 e[k-1] + b2 e[k-2]``, as text."""
    return _equation("u[k]", _lagged([-v for v in a[1:]], "u", 1) + _lagged(b, "e", 0))


def _velocity(b: list[float], a: list[float]) -> str | None:
    """With the integrator's pole at ``z = 1`` (``1 + a1 + a2 = 0``): ``du[k] = -c1 du[k-1] +
    b0 e[k] + b1 e[k-1] + b2 e[k-2]`` with ``c1 = a1 + 1``; ``None`` without integral action."""
    if abs(1.0 + a[1] + a[2]) > 1e-9 * (1.0 + abs(a[1]) + abs(a[2])):
        return None
    c1 = a[1] + 1.0
    return _equation("du[k]", _lagged([-c1], "du", 1) + _lagged(b, "e", 0))
