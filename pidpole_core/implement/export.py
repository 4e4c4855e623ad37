"""The controller as code a plant runs: C, IEC 61131-3 Structured Text and Python, generated
from one definition, :class:`DiscretePid` (docs/method.md §18).

The discrete controller, per sample (``e = r - y``; ``s -> z`` by ``method`` on each term, so
that with ``b = c = 1`` and no limits it is exactly :func:`~.forms.discretize`'s ``C(z)``):

* proportional ``P = Kp (b r - y)``;
* integral ``I += ci0 e + ci1 e_prev`` (backward: ``ci0 = Ki Ts``; forward: ``ci1 = Ki Ts``;
  tustin: both ``Ki Ts / 2``);
* derivative of ``x = c r - y`` through ``Kd s/(Tf s + 1)``: ``D = ad D + bd (x - x_prev)``
  (backward ``ad = Tf/(Tf + Ts)``, ``bd = Kd/(Tf + Ts)``; forward ``1 - Ts/Tf``, ``Kd/Tf``;
  tustin ``(2 Tf - Ts)/(2 Tf + Ts)``, ``2 Kd/(2 Tf + Ts)``);
* ``v = P + I + D``, ``u = v`` clipped to ``u_limits``; anti-windup ``back-calculation``
  (``I += Ts/Tt (u - v)``), ``conditional`` (the integral's increment is undone while it would
  drive ``u`` further into the limit) or ``none``;
* tracking (manual mode, bumpless transfer): ``u`` is the given value (clipped) and
  ``I = u - P - D``, so that returning to automatic starts from it.

The first sample takes ``e_prev = e`` and ``x_prev = x`` (no kick from an unknown past). A
sample whose set point or measurement is not a finite number (a failed sensor's NaN) holds the
last command and leaves the state as it was, so the next good sample goes on from there (before
any command: 0 within the limits); in manual mode the tracked value is still the command (a
failed tracked value holds the last one), and the next good sample takes the integral from
that command, so that a return to automatic across a failed reading is bumpless too. The
back-calculation's sampled correction ``I += (Ts/Tt) (u - v)`` converges only for ``Ts/Tt <
2`` (it alternates above 1): a tracking time below ``Ts/2`` is refused, one below ``Ts`` warned
of; the default, ``sqrt(Ti Td)`` (``Ti`` for a PI) as the time responses take it, is at least
``Ts``.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..choices import ANTI_WINDUP, DISCRETIZATIONS, EXPORT_NAME
from ..exceptions import OptionError
from .forms import filter_time, standard_form

__all__ = ["DEFAULT_NAME", "EXPORT_FORMATS", "DiscretePid", "check_name", "export_code"]

EXPORT_FORMATS = ("c", "st", "python")
#: the generated code's name (C struct and functions; the ST block and the Python class take
#: it upper-cased and in CamelCase): two controllers in one program need two names
DEFAULT_NAME = EXPORT_NAME
#: a letter, then letters, digits and single underscores, not at the end: valid in C, in
#: Python and as an IEC 61131-3 identifier (which allows neither "__" nor a trailing "_")
_NAME = re.compile(r"[A-Za-z](?:_?[A-Za-z0-9])*")
_MATH = (
    "acos asin atan atan2 ceil cos cosh exp fabs floor fmod frexp ldexp log log10 modf pow sin "
    "sinh sqrt tan tanh acosh asinh atanh cbrt copysign erf erfc exp2 expm1 fdim fma fmax fmin "
    "hypot ilogb lgamma llrint llround log1p log2 logb lrint lround nan nearbyint nextafter "
    "nexttoward remainder remquo rint round scalbln scalbn tgamma trunc"
).split()
#: what the name must not be (compared case-blind: IEC 61131-3 identifiers are): C's keywords,
#: main and <math.h>'s names, IEC 61131-3's keywords, types and standard functions and blocks,
#: and the generated code's own variables
_RESERVED = frozenset(
    w.lower()
    for w in (
        "auto break case char const continue default do double else enum extern float for goto "
        "if inline int long register restrict return short signed sizeof static struct switch "
        "typedef union unsigned void volatile while main isfinite isnan isinf isnormal signbit "
        "fpclassify NAN INFINITY HUGE_VAL HUGE_VALF HUGE_VALL math_errhandling "
        "ACTION ARRAY OF AT CASE CONFIGURATION CONSTANT EN ENO EXIT FALSE F_EDGE FOR TO BY DO "
        "FUNCTION FUNCTION_BLOCK INITIAL_STEP NOT MOD AND OR XOR PROGRAM WITH R_EDGE READ_ONLY "
        "READ_WRITE REPEAT UNTIL RESOURCE ON RETAIN NON_RETAIN RETURN STEP STRUCT TASK "
        "TRANSITION FROM TRUE TYPE VAR THEN ELSIF WHILE BOOL SINT INT DINT LINT USINT UINT UDINT "
        "ULINT REAL LREAL TIME DATE TIME_OF_DAY TOD DATE_AND_TIME DT STRING WSTRING BYTE WORD "
        "DWORD LWORD ABS SQRT LN LOG EXP SIN COS TAN ASIN ACOS ATAN ADD MUL SUB DIV MOVE SEL MAX "
        "MIN LIMIT MUX GT GE EQ LE LT NE LEN LEFT RIGHT MID CONCAT INSERT DELETE REPLACE FIND "
        "SHL SHR ROR ROL SR RS TP TON TOF CTU CTD CTUD R_TRIG F_TRIG "
        "setpoint measurement track track_value u kp b c ci0 ci1 ad bd kb u_min u_max "
        "conditional i_state d_state e_prev x_prev started e x pr d inc i v p"
    ).split()
    + [f + suffix for f in _MATH for suffix in ("", "f", "l")]
)


@dataclass(frozen=True)
class DiscretePid:
    """The sampled PID of the module docstring; :meth:`step` is the reference every generated
    code is tested against.

    Examples
    --------
    >>> pid = DiscretePid.design((1.0, 0.5, 0.2), Ts=0.1, N=10)
    >>> state = pid.initial_state()
    >>> round(pid.step(state, 1.0, 0.0), 6)   # P 1 + I 0.05 (tustin, e_prev = e) + D 0
    1.05
    """

    Kp: float
    Ki: float
    Kd: float
    Tf: float
    Ts: float
    method: str = "tustin"
    b: float = 1.0
    c: float = 1.0
    u_min: float = -math.inf
    u_max: float = math.inf
    anti_windup: str = "back-calculation"
    Tt: float = math.inf

    @classmethod
    def design(
        cls,
        gains: Sequence[float],
        *,
        Ts: float,
        N: float | None = None,
        Tf: float | None = None,
        method: str = "tustin",
        setpoint_weights: Sequence[float] = (1.0, 1.0),
        u_limits: Sequence[float] | None = None,
        anti_windup: str = "back-calculation",
        tracking_time: float | None = None,
    ) -> DiscretePid:
        """The discrete controller of parallel ``gains``, checked: the options of
        :func:`~.forms.convert` and of :func:`~pidpole_core.analysis.timeresp.responses`."""
        kp, ki, kd = (float(g) for g in gains)
        if not all(math.isfinite(g) for g in (kp, ki, kd)):
            raise OptionError("gains", "must be finite numbers")
        if method not in DISCRETIZATIONS:
            raise OptionError("method", f"must be one of {', '.join(DISCRETIZATIONS)}")
        if not (math.isfinite(Ts) and Ts > 0):
            raise OptionError("Ts", "must be a positive sample time")
        tf = filter_time(kp, kd, N, Tf)
        if method == "forward" and kd != 0 and tf == 0:
            raise ValueError(
                "forward Euler of an unfiltered derivative is not causal: give a filter"
            )
        b, c = (float(v) for v in setpoint_weights)
        if not (math.isfinite(b) and math.isfinite(c)):
            raise OptionError("setpoint_weights", "must be finite numbers")
        lo, hi = (
            (-math.inf, math.inf) if u_limits is None else (float(u_limits[0]), float(u_limits[1]))
        )
        if not lo < hi:
            raise OptionError("u_limits", "must be LO < HI")
        if anti_windup not in ANTI_WINDUP:
            raise OptionError("anti_windup", f"must be one of {', '.join(ANTI_WINDUP)}")
        if tracking_time is None:
            # sqrt(Ti Td) (Åström & Hägglund), Ti for a PI, as the time responses take it;
            # no faster than one sample (a pure I controller's Ti is 0)
            from ..analysis.timeresp import default_tracking_time

            tt = max(default_tracking_time((kp, ki, kd)), float(Ts))
        else:
            tt = float(tracking_time)
            if not tt > 0:
                raise OptionError("tracking_time", "must be > 0")
            if anti_windup == "back-calculation" and not tt > Ts / 2.0:
                raise OptionError(
                    "tracking_time",
                    f"must be > Ts/2 = {Ts / 2:.4g}: the sampled back-calculation diverges "
                    "for Ts/Tt >= 2",
                )
        return cls(kp, ki, kd, tf, float(Ts), method, b, c, lo, hi, anti_windup, tt)

    @property
    def warnings(self) -> list[str]:
        """What a reader of the code should know of its settings."""
        out = []
        kb = self.back_calculation
        if kb > 1.0 and (math.isfinite(self.u_min) or math.isfinite(self.u_max)):
            out.append(
                f"tracking time Tt = {self.Tt:.4g} s below Ts = {self.Ts:.4g} s: the "
                "back-calculation alternates in sign while saturated (Ts/Tt > 1); Tt >= Ts "
                "settles it without ringing"
            )
        return out

    # -- the coefficients --------------------------------------------------------------

    @property
    def integral(self) -> tuple[float, float]:
        """``(ci0, ci1)``: the integral's increment is ``ci0 e + ci1 e_prev``."""
        k = self.Ki * self.Ts
        return {"backward": (k, 0.0), "forward": (0.0, k), "tustin": (0.5 * k, 0.5 * k)}[
            self.method
        ]

    @property
    def derivative(self) -> tuple[float, float]:
        """``(ad, bd)``: ``D = ad D_prev + bd (x - x_prev)``."""
        tf, ts, kd = self.Tf, self.Ts, self.Kd
        if kd == 0:
            return 0.0, 0.0
        if self.method == "backward":
            return tf / (tf + ts), kd / (tf + ts)
        if self.method == "forward":
            return 1.0 - ts / tf, kd / tf
        return (2 * tf - ts) / (2 * tf + ts), 2 * kd / (2 * tf + ts)

    @property
    def back_calculation(self) -> float:
        """``Ts / Tt`` of back-calculation (0 for the other modes or without integral)."""
        if self.anti_windup != "back-calculation" or not math.isfinite(self.Tt) or self.Ki == 0:
            return 0.0
        return self.Ts / self.Tt

    # -- the reference step ------------------------------------------------------------

    def initial_state(self) -> dict[str, float]:
        hold = min(max(0.0, self.u_min), self.u_max)
        return {"I": 0.0, "D": 0.0, "e_prev": 0.0, "x_prev": 0.0, "started": 0.0, "u": hold,
                "resync": 0.0}  # fmt: skip

    def step(
        self, state: dict[str, float], setpoint: float, measurement: float,
        track: bool = False, track_value: float = 0.0,
    ) -> float:  # fmt: skip
        """One sample: the actuator command, ``state`` updated in place."""
        if track and not math.isfinite(track_value):
            return state["u"]  # a failed manual value: hold the last command
        if not (math.isfinite(setpoint) and math.isfinite(measurement)):
            if track:  # manual mode goes on without the loop; the next good sample takes
                # the integral from the command (bumpless even when it is automatic)
                state["u"] = min(max(track_value, self.u_min), self.u_max)
                state["started"], state["resync"] = 0.0, 1.0
            return state["u"]  # a failed reading: hold the last command, keep the state
        ci0, ci1 = self.integral
        ad, bd = self.derivative
        e = setpoint - measurement
        x = self.c * setpoint - measurement
        if not state["started"]:
            state["e_prev"], state["x_prev"], state["started"] = e, x, 1.0
        p = self.Kp * (self.b * setpoint - measurement)
        d = ad * state["D"] + bd * (x - state["x_prev"])
        inc = ci0 * e + ci1 * state["e_prev"]
        i = state["I"] + inc
        if track:
            u = min(max(track_value, self.u_min), self.u_max)
            i = u - p - d
        elif state["resync"]:  # back from manual across a failed reading: from its command
            u = state["u"]
            i = u - p - d
        else:
            v = p + i + d
            u = min(max(v, self.u_min), self.u_max)
            if self.anti_windup == "back-calculation":
                i += self.back_calculation * (u - v)
            elif self.anti_windup == "conditional" and (u < v or u > v) and inc * (v - u) > 0:
                i -= inc  # saturated, and the increment pushed further in: undone
        state["I"], state["D"], state["e_prev"], state["x_prev"] = i, d, e, x
        state["u"], state["resync"] = u, 0.0
        return u

    def simulate(
        self,
        setpoints: ArrayLike,
        measurements: ArrayLike,
        track: ArrayLike | None = None,
        track_values: ArrayLike | None = None,
    ) -> np.ndarray:
        """``u`` for each row of ``(setpoint, measurement)`` (and, when given, of the tracking
        flag and value: manual mode), from the initial state."""
        state = self.initial_state()
        r, y = np.asarray(setpoints, dtype=float), np.asarray(measurements, dtype=float)
        flags = np.zeros(r.size, bool) if track is None else np.asarray(track, dtype=bool)
        values = np.zeros(r.size) if track_values is None else np.asarray(track_values, float)
        return np.array([
            self.step(state, float(a), float(b), bool(f), float(v))
            for a, b, f, v in zip(r, y, flags, values, strict=True)
        ])  # fmt: skip

    def to_dict(self) -> dict[str, Any]:
        ci0, ci1 = self.integral
        ad, bd = self.derivative
        return {
            "parallel": {"Kp": self.Kp, "Ki": self.Ki, "Kd": self.Kd},
            "standard": standard_form(self.Kp, self.Ki, self.Kd),
            "Tf": self.Tf, "Ts": self.Ts, "method": self.method,
            "setpoint_weights": [self.b, self.c],
            "u_limits": [self.u_min, self.u_max], "anti_windup": self.anti_windup,
            "tracking_time": self.Tt,
            "coefficients": {"ci0": ci0, "ci1": ci1, "ad": ad, "bd": bd,
                             "kb": self.back_calculation},
        }  # fmt: skip


# -- code ----------------------------------------------------------------------------------


def _lit(v: float) -> str:
    """A C/ST/Python literal that reads back as exactly ``v`` (infinities as the largest
    double: a limit nobody reaches), always with a decimal point (IEC 61131-3's real literal
    has one: ``5.0e-12``, never ``5e-12``)."""
    if math.isinf(v):
        return ("-" if v < 0 else "") + "1.7976931348623157e308"
    text = repr(float(v))
    mantissa, e, exponent = text.partition("e")
    if "." not in mantissa:
        mantissa += ".0"
    return mantissa + e + exponent


def _safe(text: str) -> str:
    """``text`` on one line that cannot end a comment of any of the three languages: control
    characters are spaces, ``*/`` ``(*`` ``*)`` and C's trigraphs (``??/``) are split."""
    flat = "".join(ch if ch.isprintable() else " " for ch in text)
    for seq, cut in (("*/", "* /"), ("/*", "/ *"), ("(*", "( *"), ("*)", "* )"), ("??", "? ?")):
        while seq in flat:
            flat = flat.replace(seq, cut)
    return flat


def _header(
    pid: DiscretePid,
    comment: str,
    plant: str | None,
    command: str | None,
    units: str = "s",
    proportional_band: bool = False,
    notes: Sequence[str] = (),
) -> list[str]:
    from .. import __version__
    from .forms import convert

    try:
        std = convert(pid.Kp, pid.Ki, pid.Kd, units=units, proportional_band=proportional_band)
        st = std["standard"] or {}
    except ValueError:  # no standard form: Kp = 0 (an I controller)
        st = {}
    unit = "min" if units == "min" else "s"
    band = f", PB = {st['PB']!r} %" if proportional_band and "PB" in st else ""
    lines = [  # no text of the user's on the first two lines: Python reads them for a coding
        "pidpole PID controller, generated: do not edit; regenerate with the command below.",
        f"parallel: Kp = {pid.Kp!r}, Ki = {pid.Ki!r} (1/s), Kd = {pid.Kd!r} (s)",
        f"plant: {_safe(plant) if plant else 'not given'}",
        f"standard: Kc = {st.get('Kc')!r}, Ti = {st.get('Ti')!r} {unit}, "
        f"Td = {st.get('Td')!r} {unit}{band}"
        if st
        else "standard: none (the standard form needs Kp != 0)",
        f"derivative filter Tf = {pid.Tf!r} s; sample time Ts = {pid.Ts!r} s; "
        f"discretization: {pid.method}",
        f"set-point weights b = {pid.b!r}, c = {pid.c!r}; actuator limits "
        f"[{pid.u_min!r}, {pid.u_max!r}]; anti-windup: {pid.anti_windup}"
        + (f", tracking time Tt = {pid.Tt!r} s" if pid.anti_windup == "back-calculation" else ""),
        f"pidpole {__version__}" + (f"; made by: {_safe(command)}" if command else ""),
        f"call the step once every Ts = {pid.Ts!r} s; at start-up (or leaving manual) call it "
        "in tracking mode with the actuator's present value for a bumpless start",
        "a set point or measurement that is not a finite number holds the last command",
        *(f"warning: {_safe(w)}" for w in [*notes, *pid.warnings]),
    ]
    return [f"{comment} {line}".rstrip() for line in lines]


def _c(pid: DiscretePid, name: str, head_lines: list[str]) -> str:
    ci0, ci1 = pid.integral
    ad, bd = pid.derivative
    cond = "1" if pid.anti_windup == "conditional" else "0"
    head = "\n".join(["/*", *head_lines, " */"])
    guard = f"{name.upper()}_H"
    hold = _lit(min(max(0.0, pid.u_min), pid.u_max))
    return f"""{head}
#ifndef {guard}
#define {guard}

#include <math.h>

/* Coefficients and state of one controller: no allocation, no globals. */
typedef struct {{
    double kp, b, c, ci0, ci1, ad, bd, kb, u_min, u_max;
    int conditional;
    double i, d, e_prev, x_prev, u;
    int started, resync;
}} {name};

static inline void {name}_init({name} *p)
{{
    p->kp = {_lit(pid.Kp)};
    p->b = {_lit(pid.b)};
    p->c = {_lit(pid.c)};
    p->ci0 = {_lit(ci0)};
    p->ci1 = {_lit(ci1)};
    p->ad = {_lit(ad)};
    p->bd = {_lit(bd)};
    p->kb = {_lit(pid.back_calculation)};
    p->u_min = {_lit(pid.u_min)};
    p->u_max = {_lit(pid.u_max)};
    p->conditional = {cond};
    p->i = 0.0;
    p->d = 0.0;
    p->e_prev = 0.0;
    p->x_prev = 0.0;
    p->u = {hold};
    p->started = 0;
    p->resync = 0;
}}

/* One sample. With track != 0 the output is track_value (limited) and the integral follows
   it, so that the return to automatic is bumpless. A set point or measurement that is not a
   finite number holds the last command (tracking: the tracked value) and leaves the state as
   it was; compile without -ffast-math, which removes these checks. Returns the command. */
static inline double {name}_update({name} *p, double setpoint, double measurement,
                                   int track, double track_value)
{{
    double e, x, pr, d, inc, i, v, u;
    if (track && !isfinite(track_value)) {{
        return p->u;
    }}
    if (!isfinite(setpoint) || !isfinite(measurement)) {{
        if (track) {{
            u = track_value < p->u_min ? p->u_min : track_value;
            p->u = u > p->u_max ? p->u_max : u;
            p->started = 0;
            p->resync = 1;
        }}
        return p->u;
    }}
    e = setpoint - measurement;
    x = p->c * setpoint - measurement;
    if (!p->started) {{
        p->e_prev = e;
        p->x_prev = x;
        p->started = 1;
    }}
    pr = p->kp * (p->b * setpoint - measurement);
    d = p->ad * p->d + p->bd * (x - p->x_prev);
    inc = p->ci0 * e + p->ci1 * p->e_prev;
    i = p->i + inc;
    if (track) {{
        u = track_value < p->u_min ? p->u_min : (track_value > p->u_max ? p->u_max : track_value);
        i = u - pr - d;
    }} else if (p->resync) {{
        u = p->u;
        i = u - pr - d;
    }} else {{
        v = pr + i + d;
        u = v < p->u_min ? p->u_min : (v > p->u_max ? p->u_max : v);
        i += p->kb * (u - v);
        if (p->conditional && (u < v || u > v) && inc * (v - u) > 0.0) {{
            i -= inc;
        }}
    }}
    p->i = i;
    p->d = d;
    p->e_prev = e;
    p->x_prev = x;
    p->u = u;
    p->resync = 0;
    return u;
}}

static inline double {name}_step({name} *p, double setpoint, double measurement)
{{
    return {name}_update(p, setpoint, measurement, 0, 0.0);
}}

#endif /* {guard} */
"""


def _st(pid: DiscretePid, name: str, head_lines: list[str]) -> str:
    ci0, ci1 = pid.integral
    ad, bd = pid.derivative
    head = "\n".join(f"(* {line[3:]} *)" for line in head_lines)
    cond = "TRUE" if pid.anti_windup == "conditional" else "FALSE"
    big = _lit(1.7976931348623157e308)
    # NaN is the one value unequal to itself; an infinity is beyond the largest LREAL
    bad = " OR ".join(f"({v} <> {v}) OR (ABS({v}) > {big})" for v in ("setpoint", "measurement"))
    bad_track = f"(track_value <> track_value) OR (ABS(track_value) > {big})"
    return f"""{head}
FUNCTION_BLOCK {name.upper()}
VAR_INPUT
    setpoint : LREAL;
    measurement : LREAL;
    track : BOOL;
    track_value : LREAL;
END_VAR
VAR_OUTPUT
    u : LREAL := {_lit(min(max(0.0, pid.u_min), pid.u_max))};
END_VAR
VAR
    kp : LREAL := {_lit(pid.Kp)};
    b : LREAL := {_lit(pid.b)};
    c : LREAL := {_lit(pid.c)};
    ci0 : LREAL := {_lit(ci0)};
    ci1 : LREAL := {_lit(ci1)};
    ad : LREAL := {_lit(ad)};
    bd : LREAL := {_lit(bd)};
    kb : LREAL := {_lit(pid.back_calculation)};
    u_min : LREAL := {_lit(pid.u_min)};
    u_max : LREAL := {_lit(pid.u_max)};
    conditional : BOOL := {cond};
    i_state : LREAL := 0.0;
    d_state : LREAL := 0.0;
    e_prev : LREAL := 0.0;
    x_prev : LREAL := 0.0;
    started : BOOL := FALSE;
    resync : BOOL := FALSE;
    e : LREAL;
    x : LREAL;
    pr : LREAL;
    d : LREAL;
    inc : LREAL;
    i : LREAL;
    v : LREAL;
END_VAR

IF track AND ({bad_track}) THEN
    u := u; (* a failed manual value: the last command holds *)
ELSIF {bad} THEN
    IF track THEN
        u := LIMIT(u_min, track_value, u_max);
        started := FALSE;
        resync := TRUE;
    END_IF;
ELSE
    e := setpoint - measurement;
    x := c * setpoint - measurement;
    IF NOT started THEN
        e_prev := e;
        x_prev := x;
        started := TRUE;
    END_IF;
    pr := kp * (b * setpoint - measurement);
    d := ad * d_state + bd * (x - x_prev);
    inc := ci0 * e + ci1 * e_prev;
    i := i_state + inc;
    IF track THEN
        u := LIMIT(u_min, track_value, u_max);
        i := u - pr - d;
    ELSIF resync THEN
        i := u - pr - d;
    ELSE
        v := pr + i + d;
        u := LIMIT(u_min, v, u_max);
        i := i + kb * (u - v);
        IF conditional AND (u <> v) AND (inc * (v - u) > 0.0) THEN
            i := i - inc;
        END_IF;
    END_IF;
    i_state := i;
    d_state := d;
    e_prev := e;
    x_prev := x;
    resync := FALSE;
END_IF;
END_FUNCTION_BLOCK
"""


def _python(pid: DiscretePid, name: str, head_lines: list[str]) -> str:
    ci0, ci1 = pid.integral
    ad, bd = pid.derivative
    head = "\n".join(head_lines)
    cond = "True" if pid.anti_windup == "conditional" else "False"
    cls = "".join(part[:1].upper() + part[1:] for part in name.split("_") if part)
    doc = '"""'
    return f"""{head}
{doc}A pidpole PID controller: ``{cls}().step(setpoint, measurement) -> u``.{doc}

import math


class {cls}:
    {doc}The sampled PID above; ``track(setpoint, measurement, value)`` is manual mode with a
    bumpless return. An input that is not a finite number holds the last command.{doc}

    KP = {_lit(pid.Kp)}
    B = {_lit(pid.b)}
    C = {_lit(pid.c)}
    CI0 = {_lit(ci0)}
    CI1 = {_lit(ci1)}
    AD = {_lit(ad)}
    BD = {_lit(bd)}
    KB = {_lit(pid.back_calculation)}
    U_MIN = {_lit(pid.u_min)}
    U_MAX = {_lit(pid.u_max)}
    CONDITIONAL = {cond}

    def __init__(self):
        self.i = 0.0
        self.d = 0.0
        self.e_prev = 0.0
        self.x_prev = 0.0
        self.u = min(max(0.0, self.U_MIN), self.U_MAX)
        self.started = False
        self.resync = False

    def _update(self, setpoint, measurement, track, track_value):
        if track and not math.isfinite(track_value):
            return self.u
        if not (math.isfinite(setpoint) and math.isfinite(measurement)):
            if track:
                self.u = min(max(track_value, self.U_MIN), self.U_MAX)
                self.started, self.resync = False, True
            return self.u
        e = setpoint - measurement
        x = self.C * setpoint - measurement
        if not self.started:
            self.e_prev, self.x_prev, self.started = e, x, True
        pr = self.KP * (self.B * setpoint - measurement)
        d = self.AD * self.d + self.BD * (x - self.x_prev)
        inc = self.CI0 * e + self.CI1 * self.e_prev
        i = self.i + inc
        if track:
            u = min(max(track_value, self.U_MIN), self.U_MAX)
            i = u - pr - d
        elif self.resync:
            u = self.u
            i = u - pr - d
        else:
            v = pr + i + d
            u = min(max(v, self.U_MIN), self.U_MAX)
            i += self.KB * (u - v)
            if self.CONDITIONAL and (u < v or u > v) and inc * (v - u) > 0:
                i -= inc
        self.i, self.d, self.e_prev, self.x_prev, self.u = i, d, e, x, u
        self.resync = False
        return u

    def step(self, setpoint, measurement):
        {doc}One sample: the actuator command.{doc}
        return self._update(setpoint, measurement, False, 0.0)

    def track(self, setpoint, measurement, value):
        {doc}Manual mode: the command is ``value`` (limited); the integral follows it.{doc}
        return self._update(setpoint, measurement, True, value)
"""


def check_name(name: str) -> str:
    """``name`` if it can name the generated code in C, IEC 61131-3 and Python (its class in
    CamelCase), else :class:`OptionError`."""
    import keyword

    if not (len(name) <= 32 and _NAME.fullmatch(name)):
        raise OptionError(
            "name",
            "must be a letter, then letters, digits and single underscores (not at the end), "
            "at most 32 characters",
        )
    cls = "".join(part[:1].upper() + part[1:] for part in name.split("_"))
    if name.lower() in _RESERVED or keyword.iskeyword(cls) or keyword.iskeyword(name):
        raise OptionError("name", f"{name!r} is a reserved word of C, IEC 61131-3 or Python")
    return name


def export_code(
    pid: DiscretePid,
    format: str,
    *,
    plant: str | None = None,
    command: str | None = None,
    name: str = DEFAULT_NAME,
    units: str = "s",
    proportional_band: bool = False,
    notes: Sequence[str] = (),
) -> str:
    """The controller ``pid`` as source code: ``format`` ``"c"`` (a C99 header), ``"st"`` (an
    IEC 61131-3 function block) or ``"python"`` (a module), each opened by a comment saying
    what it is and how it was made. ``name`` names the C struct and functions (``name_init``,
    ``name_step``), the ST block (upper-cased) and the Python class (CamelCase), so that two
    controllers live in one program; ``units`` and ``proportional_band`` state the standard
    form in the comment as :func:`~.forms.convert` does (the code works in seconds); ``notes``
    are warnings for the header (a controller that is not certified, say).

    Examples
    --------
    >>> code = export_code(DiscretePid.design((1.0, 0.5, 0.2), Ts=0.1, N=10), "st")
    >>> "FUNCTION_BLOCK PIDPOLE_PID" in code
    True
    >>> "void tic101_init(tic101 *p)" in export_code(
    ...     DiscretePid.design((1.0, 0.5, 0.2), Ts=0.1, N=10), "c", name="tic101")
    True
    """
    makers = {"c": _c, "st": _st, "python": _python}
    if format not in makers:
        raise OptionError("format", f"must be one of {', '.join(EXPORT_FORMATS)}")
    check_name(name)
    if units not in ("s", "min"):
        raise OptionError("units", "must be s or min")
    comment = {"c": " *", "st": "(*", "python": "#"}[format]
    head = _header(pid, comment, plant, command, units, proportional_band, notes)
    return makers[format](pid, name, head)
