"""Second-order-plus-time-delay (SOPTD) process models (docs/method.md §1).

The canonical form is

    G(s) = K / (s^2 + 2 zeta w s + w^2) * exp(-L s),   w = 1/T

so the DC gain is ``G(0) = K / w^2 = K T^2``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from .._types import ComplexArray, FloatArray
from ..exceptions import OptionError

if TYPE_CHECKING:
    import control

__all__ = ["SOPTD", "test_bench"]


def _check_finite(name: str, value: float) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise OptionError(name, f"must be a real number, got {value!r}") from None
    if not math.isfinite(value):
        raise OptionError(name, f"must be finite, got {value!r}")
    return value


@dataclass(frozen=True)
class SOPTD:
    """A second-order-plus-time-delay plant ``K / (s^2 + 2 zeta s/T + 1/T^2) e^{-Ls}``.

    Parameters
    ----------
    K : float
        Gain factor (non-zero). Note ``G(0) = K T^2``, not ``K``.
    L : float
        Dead time, ``L >= 0``.
    T : float
        Lag (inverse natural frequency), ``T > 0``.
    zeta : float
        Open-loop damping ratio, ``zeta > 0``.
    name : str or None
        Optional label, e.g. ``"G1"``.
    label : str or None
        Optional class label, e.g. ``"lag-dominant, underdamped"``.

    Examples
    --------
    >>> g = SOPTD.from_lags(1.0, 10.0, 4.0, L=2.0)
    >>> round(g.K * 40, 12), round(g.T ** 2, 12), round(g.zeta * 2 * g.T, 12)
    (1.0, 40.0, 14.0)
    >>> round(g.dc_gain, 12)
    1.0
    """

    K: float
    L: float
    T: float
    zeta: float
    name: str | None = None
    label: str | None = None
    #: the first-order model ``(k, Tf, Lf)`` of the plant this model stands for, when one is
    #: known (the half rule's of a higher-order plant, an FOPTD fit's own): the rules that need
    #: one (AMIGO, IMC, SIMC PI) use it rather than reducing this model a second time
    foptd: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        K = _check_finite("K", self.K)
        L = _check_finite("L", self.L)
        T = _check_finite("T", self.T)
        zeta = _check_finite("zeta", self.zeta)
        if K == 0.0:
            raise OptionError("K", "must be non-zero")
        if L < 0.0:
            raise OptionError("L", f"must be >= 0, got {L}")
        if T <= 0.0:
            raise OptionError("T", f"must be > 0, got {T}")
        if zeta <= 0.0:
            raise OptionError("zeta", f"must be > 0, got {zeta}")
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "L", L)
        object.__setattr__(self, "T", T)
        object.__setattr__(self, "zeta", zeta)
        if self.foptd is not None:
            try:
                k, Tf, Lf = (float(v) for v in self.foptd)
            except (TypeError, ValueError):
                raise OptionError("foptd", "must be (k, Tf, Lf)") from None
            if not (math.isfinite(k) and k != 0 and math.isfinite(Tf) and Tf > 0):
                raise OptionError("foptd", f"needs k != 0 and Tf > 0, got {self.foptd}")
            if not (math.isfinite(Lf) and Lf >= 0):
                raise OptionError("foptd", f"needs Lf >= 0, got {self.foptd}")
            if (k > 0) != (K > 0):
                raise OptionError("foptd", f"its gain {k:g} must have the plant's sign (K {K:g})")
            object.__setattr__(self, "foptd", (k, Tf, Lf))

    # -- alternative constructors -------------------------------------------------------
    @classmethod
    def from_polynomial(
        cls,
        b: float,
        a2: float,
        a1: float,
        a0: float,
        L: float,
        name: str | None = None,
        label: str | None = None,
    ) -> SOPTD:
        """Plant ``b / (a2 s^2 + a1 s + a0) e^{-Ls}``.

        ``K = b/a2``, ``w^2 = a0/a2``, ``2 zeta w = a1/a2``; the denominator must have
        positive coefficients (a stable, non-degenerate second-order lag).

        Examples
        --------
        >>> g = SOPTD.from_polynomial(1.0, 9.0, 2.4, 1.0, L=1.0)
        >>> round(g.T, 12), round(g.zeta, 12)
        (3.0, 0.4)
        """
        b, a2, a1, a0 = (
            _check_finite(n, v) for n, v in zip("b a2 a1 a0".split(), (b, a2, a1, a0), strict=True)
        )
        if a2 == 0.0:
            raise ValueError("a2 must be non-zero (the plant must be second order)")
        if a0 / a2 <= 0.0 or a1 / a2 <= 0.0:
            raise ValueError(
                "a2, a1 and a0 must have the same sign (positive damping and frequency)"
            )
        w = math.sqrt(a0 / a2)
        return cls(K=b / a2, L=L, T=1.0 / w, zeta=(a1 / a2) / (2.0 * w), name=name, label=label)

    @classmethod
    def from_lags(
        cls,
        k: float,
        T1: float,
        T2: float,
        L: float,
        name: str | None = None,
        label: str | None = None,
    ) -> SOPTD:
        """Plant ``k / ((1 + T1 s)(1 + T2 s)) e^{-Ls}`` with ``T1, T2 > 0``.

        Examples
        --------
        >>> g = SOPTD.from_lags(1.0, 1.0, 1.0, L=1.0)
        >>> g.K, g.T, g.zeta
        (1.0, 1.0, 1.0)
        """
        T1 = _check_finite("T1", T1)
        T2 = _check_finite("T2", T2)
        if T1 <= 0.0 or T2 <= 0.0:
            raise ValueError("T1 and T2 must be > 0")
        return cls.from_polynomial(k, T1 * T2, T1 + T2, 1.0, L, name=name, label=label)

    # -- derived quantities ------------------------------------------------------------
    @property
    def omega(self) -> float:
        """Natural frequency ``w = 1/T``."""
        return 1.0 / self.T

    @property
    def dc_gain(self) -> float:
        """Steady-state gain ``G(0) = K T^2``."""
        return self.K * self.T**2

    @property
    def denominator(self) -> FloatArray:
        """Coefficients of ``s^2 + 2 zeta w s + w^2``, ascending powers."""
        w = self.omega
        return np.array([w * w, 2.0 * self.zeta * w, 1.0])

    def frequency_response(self, omega: ArrayLike) -> ComplexArray:
        """Exact ``G(j omega)``, delay included."""
        s = 1j * np.asarray(omega, dtype=float)
        w = self.omega
        g: ComplexArray = self.K * np.exp(-self.L * s) / (s * s + 2.0 * self.zeta * w * s + w * w)
        return g

    def to_dict(self) -> dict[str, Any]:
        """``{"name", "K", "L", "T", "zeta"}`` as the documents hold a plant, and ``"foptd":
        {"dc_gain", "T", "L"}`` when the plant carries a first-order model."""
        out: dict[str, Any] = {
            "name": self.name, "K": self.K, "L": self.L, "T": self.T, "zeta": self.zeta
        }  # fmt: skip
        if self.foptd is not None:
            out["foptd"] = dict(zip(("dc_gain", "T", "L"), self.foptd, strict=True))
        return out

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> SOPTD:
        """Inverse of :meth:`to_dict` (an optional ``label`` is kept too)."""
        f = d.get("foptd")
        foptd = None if not f else (f["dc_gain"], f["T"], f["L"])
        return cls(
            d["K"], d["L"], d["T"], d["zeta"], name=d.get("name"), label=d.get("label"),
            foptd=foptd,
        )  # fmt: skip

    def with_delay(self, L: float) -> SOPTD:
        """The same plant with the delay ``L`` (its first-order model's delay no shorter than
        ``L``: the delay floor of :mod:`.delay_floor` applies to both)."""
        foptd = self.foptd
        if foptd is not None:
            foptd = (foptd[0], foptd[1], max(foptd[2], L))
        return SOPTD(self.K, L, self.T, self.zeta, self.name, self.label, foptd)

    @classmethod
    def from_transfer_function(cls, sys: Any, delay: float = 0.0) -> SOPTD:
        """The SOPTD model of a higher-order plant by Skogestad's half rule.

        ``sys`` is a python-control ``TransferFunction`` or descending ``(num, den)``; the
        plant's own dead time is ``delay``. See :func:`pidpole_core.plants.halfrule.half_rule` for
        the
        rules and the cases they do not cover (which raise ``ValueError``).

        Examples
        --------
        >>> g = SOPTD.from_transfer_function(([1.0], [0.4, 1.4, 1.0]), delay=0.5)
        >>> round(g.dc_gain, 12), round(g.L, 12), round(g.T ** 2, 12)
        (1.0, 0.5, 0.4)
        """
        from .halfrule import half_rule

        return half_rule(sys, delay).plant

    # -- python-control interop ---------------------------------------------------------
    def to_transfer_function(self, pade_order: int | None = None) -> control.TransferFunction:
        """The plant as a python-control ``TransferFunction``.

        python-control has no delay element, so with ``pade_order=None`` this is the
        delay-free part ``K / (s^2 + 2 zeta s/T + 1/T^2)`` (the delay is ``self.L``); with an
        order ``r`` the delay is replaced by its order-``r`` Padé approximant
        (:func:`pidpole_core.analysis.pade.pade_polynomials`, the model the design uses).

        Examples
        --------
        >>> g = SOPTD(1.0, 1.0, 1.0, 1.0).to_transfer_function()
        >>> g.num[0][0].tolist(), g.den[0][0].tolist()
        ([1.0], [1.0, 2.0, 1.0])
        >>> float(SOPTD(1.0, 1.0, 1.0, 1.0).to_transfer_function(3).dcgain())
        1.0
        """
        import control

        from ..analysis.pade import pade_polynomials

        den = self.denominator[::-1]  # descending, as python-control takes it
        plant = control.tf([self.K], list(den))
        if pade_order is None:
            return plant
        num, pden = pade_polynomials(self.L, pade_order)
        return plant * control.tf(list(num[::-1]), list(pden[::-1]))

    def __str__(self) -> str:
        w = self.omega
        head = f"{self.name}: " if self.name else ""
        den = f"s^2 + {2 * self.zeta * w:.6g}s + {w * w:.6g}"
        return f"{head}{self.K:.6g} e^(-{self.L:.6g}s) / ({den})"


# name, class, (b, a2, a1, a0), L  -- docs/method.md §1 test bench, as the polynomials are printed.
_TEST_BENCH: tuple[tuple[str, str, tuple[float, float, float, float], float], ...] = (
    ("G1", "lag-dominant, underdamped", (1, 9, 2.4, 1), 1),
    ("G2", "lag-dominant, critically damped", (1, 1, 2, 1), 0.8),
    ("G3", "lag-dominant, overdamped", (1, 40, 14, 1), 2),  # (1+10s)(1+4s)
    ("G4", "balanced, underdamped", (0.5, 1, 1.2, 1), 1),
    ("G5", "balanced, critically damped", (1, 1, 2, 1), 1),  # (1+s)^2
    ("G6", "balanced, overdamped", (1, 9, 24, 1), 3),
    ("G7", "delay-dominant, underdamped", (1, 3.2158, 3.1614, 3.0568), 1.2755),
    ("G8", "delay-dominant, critically damped", (1, 1, 2, 1), 10),  # (s+1)^2
    ("G9", "delay-dominant, overdamped", (1, 0.12, 1.33, 1.24), 2),
)


def test_bench() -> dict[str, SOPTD]:
    """The nine test-bench plants G1..G9 of docs/method.md §1, keyed by name.

    Examples
    --------
    >>> bench = test_bench()
    >>> sorted(bench)[:3], bench["G1"].label
    (['G1', 'G2', 'G3'], 'lag-dominant, underdamped')
    >>> round(bench["G7"].T, 4), round(bench["G7"].zeta, 4)
    (1.0257, 0.5042)
    """
    return {
        name: SOPTD.from_polynomial(b, a2, a1, a0, L, name=name, label=label)
        for name, label, (b, a2, a1, a0), L in _TEST_BENCH
    }


# pytest would otherwise collect the public ``test_bench`` function when imported in tests.
test_bench.__test__ = False  # type: ignore[attr-defined]
