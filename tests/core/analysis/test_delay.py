"""Stability and margins with the exact delay.

References: the phase condition (closed form + brentq) for an integral controller, a
brute-force argument principle on a dense frequency grid, high-order Padé models
(python-control) away from the stability boundary, and dense-grid peaks.
"""

import math

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq

from pidpole_core import PRESETS, SOPTD, design, exact_margins, exact_stable, gains, test_bench
from pidpole_core.analysis.delay import gain_crossovers
from pidpole_core.analysis.loop import loop_polynomial
from pidpole_core.analysis.stability import eigen_stable
from pidpole_core.tuning.sampling import block_samples

BENCH = test_bench()


@pytest.mark.parametrize("name", sorted(BENCH))
def test_integral_controller_critical_gain_from_the_phase_condition(name):
    # C = Ki/s: L(jw) = K Ki e^{-jwL} / (jw P(jw)); the loop is stable iff Ki < Ki_c with
    # -pi/2 - arg P(jw_c) - w_c L = -pi and Ki_c = w_c |P(jw_c)| / K  (K > 0 on the bench)
    g = BENCH[name]
    wn, z = g.omega, g.zeta

    def phase(w):
        return -math.pi / 2 - math.atan2(2 * z * wn * w, wn * wn - w * w) - w * g.L + math.pi

    w_c = brentq(phase, 1e-9, math.pi / (2 * g.L) + 10 * wn)
    ki_c = w_c * abs(complex(wn * wn - w_c * w_c, 2 * z * wn * w_c)) / g.K
    assert exact_stable(g, 0.0, ki_c * (1 - 1e-6), 0.0)
    assert not exact_stable(g, 0.0, ki_c * (1 + 1e-6), 0.0)
    assert exact_stable(g, 0.0, ki_c * 0.5, 0.0)
    assert not exact_stable(g, 0.0, -ki_c * 0.5, 0.0)  # K Ki < 0: a real positive root


def brute_force_stable(g, Kp, Ki, Kd):
    """Argument principle: Z = 3/2 - (change of arg Delta(jw) over [0, inf)) / pi."""
    w = np.concatenate([[0.0], np.geomspace(1e-7, 1e5, 600_001)])
    s = 1j * w
    delta = s * (s * s + 2 * g.zeta * g.omega * s + g.omega**2) + g.K * (
        Kd * s * s + Kp * s + Ki
    ) * np.exp(-g.L * s)
    turn = np.unwrap(np.angle(delta))
    zeros = 1.5 - (turn[-1] - turn[0]) / math.pi
    return abs(zeros) < 0.25, zeros


@settings(max_examples=60)
@given(
    name=st.sampled_from(sorted(BENCH)),
    spec=st.tuples(st.floats(0.1, 10), st.floats(0.05, 5), st.floats(0.02, 3)),
    pt=st.sampled_from(["complex", "real", "mixed"]),
    kp_from=st.sampled_from(["s1", "s2", "s3", "s4"]),
    jitter=st.tuples(*[st.floats(0.7, 1.3)] * 3),
)
def test_exact_stability_matches_a_brute_force_argument_principle(name, spec, pt, kp_from, jitter):
    g = BENCH[name]
    Kp, Ki, Kd = (
        float(x) * j
        for x, j in zip(
            gains(g, spec[0], spec[1], spec[2], pole_type=pt, kp_from=kp_from), jitter, strict=True
        )
    )
    ok, zeros = brute_force_stable(g, Kp, Ki, Kd)
    assert abs(zeros - round(zeros)) < 0.05  # the reference itself resolved the winding
    assert bool(exact_stable(g, Kp, Ki, Kd)) == ok


def test_exact_agrees_with_high_order_pade_away_from_the_boundary():
    g = BENCH["G5"]
    m, zc, wc = block_samples(PRESETS["published"], 7, 0, 20000)
    Kp, Ki, Kd = gains(g, m, zc, wc, pole_type="real", kp_from="s1")
    exact = exact_stable(g, Kp, Ki, Kd)
    lp = loop_polynomial(g, 10)
    coeffs = lp.coefficients(Kp, Ki, Kd)
    pade = eigen_stable(coeffs)
    # distance from the boundary: real part of the rightmost root of the Padé-10 loop
    rightmost = np.array([np.roots(c[::-1]).real.max() for c in coeffs])
    clear = np.abs(rightmost) > 1e-2
    assert exact.sum() > 100
    assert np.array_equal(exact[clear], pade[clear])
    assert (exact != pade).sum() <= 0.01 * exact.size  # they differ only near the boundary


def test_gain_crossovers_match_polynomial_roots():
    rng = np.random.default_rng(5)
    for g in BENCH.values():
        for Kp, Ki, Kd in rng.normal(size=(20, 3)) * [2, 0.5, 2]:
            w = gain_crossovers(g, Kp, Ki, Kd)
            w = w[np.isfinite(w)]
            # |K Nc(jw)|^2 = w^2 |P(jw)|^2 as a polynomial in w (numpy, descending)
            nc_re, nc_im = np.array([-Kd, 0, Ki]), np.array([Kp, 0])
            lhs = g.K**2 * np.polyadd(np.polymul(nc_re, nc_re), np.polymul(nc_im, nc_im))
            p_re, p_im = np.array([-1, 0, g.omega**2]), np.array([2 * g.zeta * g.omega, 0])
            rhs = np.polymul([1, 0, 0], np.polyadd(np.polymul(p_re, p_re), np.polymul(p_im, p_im)))
            r = np.roots(np.polysub(rhs, lhs))
            r = np.sort(r[(np.abs(r.imag) < 1e-7 * np.maximum(1, abs(r))) & (r.real > 0)].real)
            np.testing.assert_allclose(np.sort(w), r, rtol=1e-7)


@pytest.mark.parametrize("name", ["G1", "G4", "G8"])
def test_exact_margins_against_pade_12_and_a_dense_grid(name):
    g = BENCH[name]
    res = design(g, 30000, 3, preset="published")
    Kp, Ki, Kd = (res.robust["real"][k] for k in ("Kp", "Ki", "Kd"))
    ex = exact_margins(g, (Kp, Ki, Kd))
    assert ex["stable"] == bool(exact_stable(g, Kp, Ki, Kd))
    num, den = control.pade(g.L, 12)
    G = control.tf([g.K], [1, 2 * g.zeta / g.T, 1 / g.T**2]) * control.tf(num, den)
    C = control.tf([Kd, Kp, Ki], [1, 0])
    _, pm, _, _, wgc, _ = control.stability_margins(C * G, returnall=True)
    # gain crossovers do not depend on the delay model (|Padé| = 1): same frequencies
    k = int(np.argmin(np.abs(pm)))
    assert ex["wgc"] == pytest.approx(wgc[k], rel=1e-6)
    assert ex["Pm"] == pytest.approx(pm[k], abs=1e-3)  # Padé-12 phase error at wgc L ~ 1
    w = np.linspace(1e-5, 60, 3_000_001)
    L = (Kd * (1j * w) ** 2 + Kp * 1j * w + Ki) / (1j * w) * g.frequency_response(w)
    if ex["stable"]:
        assert ex["Ms"] >= np.abs(1 / (1 + L)).max() * (1 - 1e-12)
        assert ex["Ms"] == pytest.approx(np.abs(1 / (1 + L)).max(), rel=1e-6)
        assert ex["Mt"] == pytest.approx(max(1.0, np.abs(L / (1 + L)).max()), rel=1e-6)

    def loop(x):
        s = 1j * x
        return complex((Kd * s * s + Kp * s + Ki) / s * g.frequency_response(np.array([x]))[0])

    pc = np.flatnonzero(np.diff(np.sign(L.imag)) != 0)
    wpc = [brentq(lambda x: loop(x).imag, w[i], w[i + 1], xtol=1e-15) for i in pc]
    ratios = [1 / abs(loop(x)) for x in wpc if loop(x).real < 0]
    assert ex["Gm"] == pytest.approx(min(ratios), rel=1e-9)


def test_design_counts_exact_stability_per_sample():
    g = BENCH["G9"]
    res = design(g, 4000, 2, preset="published", stability="exact")
    assert res.to_dict()["stability"] == "exact"
    m, zc, wc = block_samples(PRESETS["published"], 2, 0, 4000)
    for (pt, kf), count in res.counts.items():
        Kp, Ki, Kd = gains(g, m, zc, wc, pole_type=pt, kp_from=kf)
        assert count == int(exact_stable(g, Kp, Ki, Kd).sum())
    with pytest.raises(ValueError, match="stability"):
        design(g, 100, 0, stability="approximate")


def test_negative_gain_plants():
    g = SOPTD(-1.0, 1.0, 1.0, 1.0)
    assert exact_stable(g, -0.5, -0.3, -0.2) and not exact_stable(g, 0.5, 0.3, 0.2)
    assert bool(exact_stable(g, -0.5, -0.3, -0.2)) == brute_force_stable(g, -0.5, -0.3, -0.2)[0]
