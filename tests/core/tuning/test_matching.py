"""Gains by coefficient matching.

References: closed forms obtained by a symbolic derivation (sympy: solve the s^0, s^5 and s^k
equations of Delta/L^3 = desired, docs/method.md §4–6) written out below by hand, the paper's three
printed misprints applied to them (docs/method.md §6 a–c), and desired polynomials rebuilt from the
placed roots with numpy.poly.
"""

import control
import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from pidpole_core import SOPTD, gains, test_bench
from pidpole_core.tuning.matching import kp_expressions

# -- closed forms (r = 3), w = 1/T ----------------------------------------------------------


def closed_ki(pt, K, L, m, zc, wc):
    zpow = {"complex": 0, "real": 4, "mixed": 2}[pt]
    return m**4 * zc**zpow * wc**6 * L**3 / (120 * K)


def closed_kd(K, L, w, zeta, m, zc, wc, printed_real=False):
    factor = (1 - 2 * m) if printed_real else (1 + 2 * m)
    return (12 / L + 2 * zeta * w - 2 * zc * wc * factor) / K


def closed_kp(pt, k, K, L, w, zeta, m, zc, wc, Ki, Kd, printed=False):
    """Kp(s_k) in terms of Ki, Kd; sympy-derived, typed out. ``printed`` applies (b), (c)."""
    if pt == "complex":
        if k == 1:
            return (
                K * Ki * L / 2
                + L**3 * m**4 * wc**5 * zc / 60
                + L**3 * m**3 * wc**5 * zc / 30
                - w**2
            ) / K
        if k == 2:
            return (
                120 * K * Kd
                + 12 * K * Ki * L**2
                - L
                * (
                    L**2 * m**4 * wc**4
                    + 8 * L**2 * m**3 * wc**4 * zc**2
                    + 4 * L**2 * m**2 * wc**4 * zc**2
                    + 2 * L**2 * m**2 * wc**4
                    - 60 * w**2
                )
                + 240 * w * zeta
            ) / (60 * K * L)
        if k == 3:
            return (
                60 * K * Kd * L
                + K * Ki * L**3
                + 4
                * L**2
                * (
                    L * m**3 * wc**3 * zc
                    + 2 * L * m**2 * wc**3 * zc**3
                    + L * m**2 * wc**3 * zc
                    + L * m * wc**3 * zc
                    - 3 * w**2
                )
                - 120 * L * w * zeta
                - 120
            ) / (12 * K * L**2)
        return (
            12 * K * Kd * L
            + L**2
            * (-4 * m**2 * wc**2 * zc**2 - 2 * m**2 * wc**2 - 8 * m * wc**2 * zc**2 + w**2 - wc**2)
            + 24 * L * w * zeta
            + 60
        ) / (K * L**2)
    if pt == "real":
        if k == 1:
            return (
                K * Ki * L / 2
                + L**3 * m**4 * wc**5 * zc**5 / 60
                + L**3 * m**3 * wc**5 * zc**3 / 30
                - w**2
            ) / K
        if k == 2:
            return (
                120 * K * Kd
                + 12 * K * Ki * L**2
                - L
                * (
                    L**2 * m**4 * wc**4 * zc**4
                    + 8 * L**2 * m**3 * wc**4 * zc**4
                    + 6 * L**2 * m**2 * wc**4 * zc**2
                    - 60 * w**2
                )
                + 240 * w * zeta
            ) / (60 * K * L)
        if k == 3:
            # the s^3 coefficient term 4 m zc wc^3 is printed as 4 m^2 zc^2 wc^4 (misprint b)
            term = 4 * m**2 * zc**2 * wc**4 if printed else 4 * m * zc * wc**3
            return (
                5 * Kd / L
                + Ki * L / 12
                + L * m**3 * wc**3 * zc**3 / (3 * K)
                + L * m**2 * wc**3 * zc**3 / K
                + L * term / (12 * K)
                - w**2 / K
                - 10 * w * zeta / (K * L)
                - 10 / (K * L**2)
            )
        return (
            12 * K * Kd * L
            + L**2 * (-6 * m**2 * wc**2 * zc**2 - 8 * m * wc**2 * zc**2 + w**2 - wc**2)
            + 24 * L * w * zeta
            + 60
        ) / (K * L**2)
    # mixed
    if k == 1:
        return (
            30 * K * Ki * L
            + L**3 * m**4 * wc**5 * zc**3
            + L**3 * m**3 * wc**5 * zc**3
            + L**3 * m**3 * wc**5 * zc
            - 60 * w**2
        ) / (60 * K)
    if k == 2:
        return (
            120 * K * Kd
            + 12 * K * Ki * L**2
            - L
            * (
                L**2 * m**4 * wc**4 * zc**2
                + 4 * L**2 * m**3 * wc**4 * zc**4
                + 4 * L**2 * m**3 * wc**4 * zc**2
                + 5 * L**2 * m**2 * wc**4 * zc**2
                + L**2 * m**2 * wc**4
                - 60 * w**2
            )
            + 240 * w * zeta
        ) / (60 * K * L)
    if k == 3:
        return (
            60 * K * Kd * L
            + K * Ki * L**3
            + 2
            * L**2
            * (
                L * m**3 * wc**3 * zc**3
                + L * m**3 * wc**3 * zc
                + 5 * L * m**2 * wc**3 * zc**3
                + L * m**2 * wc**3 * zc
                + 2 * L * m * wc**3 * zc
                - 6 * w**2
            )
            - 120 * L * w * zeta
            - 120
        ) / (12 * K * L**2)
    # the s^4 coefficient term wc^2 is printed as wc^4 (misprint c)
    last = wc**4 if printed else wc**2
    return (
        12 * K * Kd * L
        + L**2 * (-5 * m**2 * wc**2 * zc**2 - m**2 * wc**2 - 8 * m * wc**2 * zc**2 + w**2 - last)
        + 24 * L * w * zeta
        + 60
    ) / (K * L**2)


BENCH = test_bench()
SPECS = [(1.0, 1.0, 1.0), (2.5, 1.3, 0.4), (7.0, 4.2, 9.1), (0.3, 0.2, 0.05)]


@pytest.mark.parametrize("name", sorted(BENCH))
@pytest.mark.parametrize("pt", ["complex", "real", "mixed"])
@pytest.mark.parametrize("k", [1, 2, 3, 4])
@pytest.mark.parametrize("formulas", ["derived", "printed"])
def test_gains_equal_the_closed_forms(name, pt, k, formulas):
    g = BENCH[name]
    m, zc, wc = (np.array(v) for v in zip(*SPECS, strict=True))
    Kp, Ki, Kd = gains(g, m, zc, wc, pole_type=pt, kp_from=f"s{k}", formulas=formulas)
    printed = formulas == "printed"
    ki = closed_ki(pt, g.K, g.L, m, zc, wc)
    kd = closed_kd(g.K, g.L, g.omega, g.zeta, m, zc, wc, printed_real=printed and pt == "real")
    kp = closed_kp(pt, k, g.K, g.L, g.omega, g.zeta, m, zc, wc, ki, kd, printed=printed)
    np.testing.assert_allclose(Ki, ki, rtol=1e-11)
    np.testing.assert_allclose(Kd, kd, rtol=1e-11, atol=1e-11 * np.abs(12 / g.L / g.K))
    scale = np.maximum(np.abs(kp), np.abs(Ki * g.L) + np.abs(Kd / g.L) + 1 / g.K)
    np.testing.assert_allclose(Kp, kp, rtol=0, atol=1e-10 * scale.max())


def test_printed_differs_from_derived_exactly_where_the_misprints_are():
    g = BENCH["G4"]
    spec = (3.0, 2.0, 1.7)
    for pt in ("complex", "real", "mixed"):
        for k in (1, 2, 3, 4):
            d = gains(g, *spec, pole_type=pt, kp_from=f"s{k}")
            p = gains(g, *spec, pole_type=pt, kp_from=f"s{k}", formulas="printed")
            changed = [not np.isclose(a, b, rtol=1e-12) for a, b in zip(d, p, strict=True)]
            if pt == "real":  # Kd (a), and every Kp that involves Kd: Kp(s1) does not
                assert changed == [k != 1, False, True]
            elif pt == "mixed" and k == 4:  # Kp(s4) off by -wc^2 (wc^2 - 1)/K (c)
                assert changed == [True, False, False]
                wc = spec[2]
                assert p[0] - d[0] == pytest.approx(-(wc**2) * (wc**2 - 1) / g.K, rel=1e-10)
            else:
                assert changed == [False, False, False]


# -- properties ------------------------------------------------------------------------------


def desired_from_roots(pt, m, zc, wc, order):
    """Monic desired polynomial (descending) from the placed roots, numpy.poly."""
    # closed-form roots: numpy.roots is only sqrt(eps)-accurate on the double roots at zc = 1
    disc = np.sqrt(complex(zc * zc - 1.0))
    dom = [-zc * wc + wc * disc, -zc * wc - wc * disc]
    pair = [m * r for r in dom]
    real = [-m * zc * wc]
    n = order + 1
    if pt == "real":
        nd = real * n
    elif pt == "complex":
        nd = list(pair) * (n // 2) + real * (n % 2)
    else:
        pairs = (order + 3) // 4
        nd = list(pair) * pairs + real * (n - 2 * pairs)
    return np.real(np.poly(np.concatenate([dom, nd])))


plants = st.builds(
    SOPTD,
    K=st.floats(0.05, 20) | st.floats(-20, -0.05),
    L=st.floats(0.1, 10),
    T=st.floats(0.1, 10),
    zeta=st.floats(0.1, 5),
)
specs = st.tuples(st.floats(0.1, 10), st.floats(0.1, 5), st.floats(0.05, 10))


@given(
    plant=plants,
    spec=specs,
    order=st.integers(1, 7),
    pt=st.sampled_from(["complex", "real", "mixed"]),
    data=st.data(),
)
def test_gains_reproduce_the_desired_coefficients(plant, spec, order, pt, data):
    m, zc, wc = spec
    kp_from = data.draw(st.sampled_from(kp_expressions(order)[:-1]))
    Kp, Ki, Kd = gains(plant, m, zc, wc, pole_type=pt, kp_from=kp_from, pade_order=order)
    # independent Delta: python-control's Padé, numpy products, descending
    num, den = control.pade(plant.L, order)
    w = plant.omega
    spoly = np.polymul([1, 0], [1, 2 * plant.zeta * w, w * w])
    pid = plant.K * np.array([float(Kd), float(Kp), float(Ki)])
    delta = np.polyadd(np.polymul(spoly, den), np.polymul(pid, num))
    # round-off envelope: the same sums with absolute values (the coefficients are sums of
    # terms that cancel; at high order and small L they are ~1e8 times the result)
    envelope = np.polyadd(
        np.polymul(np.abs(spoly), np.abs(den)), np.polymul(np.abs(pid), np.abs(num))
    )
    envelope, delta = envelope / abs(delta[0]), delta / delta[0]
    want = desired_from_roots(pt, m, zc, wc, order)
    n = order + 3
    asc_d, asc_w, asc_e = delta[::-1], want[::-1], envelope[::-1]
    k = int(kp_from[1:])
    for power in (0, n - 1, k):
        assume(np.isfinite(asc_e[power]))
        tol = 1e-12 * (asc_e[power] + abs(asc_w[power]))
        assert abs(asc_d[power] - asc_w[power]) <= tol


@given(plant=plants, spec=specs, pt=st.sampled_from(["complex", "real", "mixed"]))
def test_lsq_is_the_least_squares_kp(plant, spec, pt):
    m, zc, wc = spec
    Kp, _Ki, _Kd = gains(plant, m, zc, wc, pole_type=pt, kp_from="lsq")
    cands = [gains(plant, m, zc, wc, pole_type=pt, kp_from=f"s{k}")[0] for k in range(1, 5)]
    # the s^k equations are a_k + Kp b_k = d_k with b_k = K c_(k-1) L^(k-1) / L^3 (monic);
    # minimise sum (b_k (Kp - Kp_k))^2 over Kp: closed-form weighted mean
    c = np.array([120.0, -60.0, 12.0, -1.0]) * plant.L ** np.arange(4)
    b = plant.K * c
    want = np.sum(b**2 * np.array(cands)) / np.sum(b**2)
    assert float(Kp) == pytest.approx(
        float(want), rel=1e-9, abs=1e-9 * max(float(abs(c)) for c in cands)
    )


def test_gains_broadcast_over_specifications():
    g = BENCH["G2"]
    Kp, Ki, Kd = gains(g, np.ones((2, 1)) * 3, np.linspace(1, 2, 5), 2.0)
    assert Kp.shape == Ki.shape == Kd.shape == (2, 5)
    scalar = gains(g, 3.0, 1.25, 2.0)
    np.testing.assert_allclose([Kp[1, 1], Ki[1, 1], Kd[1, 1]], scalar, rtol=1e-14)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"pole_type": "imaginary"}, "pole_type"),
        ({"kp_from": "s5"}, "kp_from"),
        ({"formulas": "guessed"}, "formulas"),
        ({"formulas": "printed", "pade_order": 5, "kp_from": "s1"}, "order 3"),
    ],
)
def test_gains_reject_bad_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message):
        gains(BENCH["G1"], 2.0, 1.0, 1.0, **kwargs)
