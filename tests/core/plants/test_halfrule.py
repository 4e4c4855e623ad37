"""The half rule on repeated and near-repeated real poles, and on a factored plant
(:func:`half_rule_of_lags`, no root finding). References: Skogestad's rule worked by hand for
1/(s+1)^n (tau1 = 1, tau2 = 1 + 1/2, theta = 1/2 + (n - 3)), his Example E4 (J. Process
Control 13, 2003: tau1 = 2, tau2 = 1.2, theta = 0.77), and the factored form of the same
plants."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pidpole_core.plants.halfrule import clustered_roots, half_rule, half_rule_of_lags


@pytest.mark.parametrize("n", range(2, 11))
def test_repeated_poles_up_to_ten(n):
    by_hand = ([1.0, 1.0], 0.0) if n == 2 else ([1.0, 1.5], 0.5 + (n - 3))
    r = half_rule(([1.0], np.poly([-1.0] * n)))
    assert r.lags == pytest.approx(by_hand[0], abs=1e-9)
    assert r.delay == pytest.approx(by_hand[1], abs=1e-9)
    assert r.plant.dc_gain == pytest.approx(1.0, rel=1e-9)
    factored = half_rule_of_lags(1.0, [1.0] * n)
    assert factored.lags == by_hand[0] and factored.delay == pytest.approx(by_hand[1])


def test_the_astrom_hagglund_batch_of_four_lags():
    # 1/((1+s)(1+a s)(1+a^2 s)(1+a^3 s)), a = 0.1, 0.2, 0.5, 1 (the last: a fourfold pole)
    for a in (0.1, 0.2, 0.5, 1.0):
        taus = [1.0, a, a**2, a**3]
        den = np.array([1.0])
        for tau in taus:
            den = np.polymul(den, [tau, 1.0])
        from_poly, factored = half_rule(([1.0], den)), half_rule_of_lags(1.0, taus)
        assert from_poly.lags == pytest.approx(factored.lags, rel=1e-8), a
        assert from_poly.delay == pytest.approx(factored.delay, rel=1e-8, abs=1e-12), a


def test_a_factored_plant_with_zeros_is_skogestads_example_e4():
    # (-0.3s+1)(0.08s+1)/((2s+1)(s+1)(0.4s+1)(0.2s+1)(0.05s+1)^3)
    r = half_rule_of_lags(1.0, [2.0, 1.0, 0.4, 0.2, 0.05, 0.05, 0.05], lead_zeros=[-0.3, 0.08])
    assert r.lags == pytest.approx([2.0, 1.2]) and r.delay == pytest.approx(0.77)


@settings(max_examples=40, deadline=None)
@given(
    root=st.floats(0.01, 100.0),
    multiplicity=st.integers(1, 8),
    others=st.lists(st.floats(0.01, 100.0), max_size=3),
)
def test_clustered_roots_give_a_repeated_root_back(root, multiplicity, others):
    # distinct roots at least 30 % apart from the repeated one and from each other
    spaced = [root]
    for q in others:
        if all(abs(q - p) > 0.3 * max(q, p) for p in spaced):
            spaced.append(q)
    poles = [-root] * multiplicity + [-q for q in spaced[1:]]
    got = sorted(clustered_roots(np.poly(poles)), key=lambda z: z.real)
    assert all(z.imag == 0 for z in got)
    want = sorted(poles)
    assert np.allclose([z.real for z in got], want, rtol=1e-6)


def test_a_slow_lead_zero_is_skogestads_rule_t2_example_e3():
    # Skogestad (2003), Example E3: 2(15s+1)/((20s+1)(s+1)(0.1s+1)^2); 20 >= 15 >= 5 theta,
    # so (15s+1)/(20s+1) ~ 15/20 (rule T2): 1.5 e^{-0.05s}/((s+1)(0.15s+1)) and
    # 1.5 e^{-0.15s}/(1.05s+1), his published models
    r = half_rule_of_lags(2.0, [20.0, 1.0, 0.1, 0.1], [15.0])
    assert r.plant.dc_gain == pytest.approx(1.5, rel=1e-12)
    assert r.lags == pytest.approx([1.0, 0.15], rel=1e-12)
    assert r.delay == pytest.approx(0.05, rel=1e-12)
    assert r.foptd == pytest.approx((1.5, 1.05, 0.15), rel=1e-12)
    # the same plant as polynomials (root finding) reduces the same
    num = 2.0 * np.poly([-1 / 15.0]) * 15.0
    den = np.poly([-1 / 20.0, -1.0, -10.0, -10.0]) * (20.0 * 0.1 * 0.1)
    p = half_rule((num, den))
    assert p.lags == pytest.approx(r.lags, rel=1e-9) and p.delay == pytest.approx(0.05, rel=1e-9)


@pytest.mark.parametrize(
    ("zero", "gain", "rule"),
    [
        (3.0, 3.0 / 2.0, "T1:"),  # T0 = 3 >= tau0 = 2 >= theta = 0.5: T0/tau0
        (3.0, 3.0 / 2.4, "T1a:"),  # T0 = 3 >= theta = 2.4 >= tau0 = 2: T0/theta
        (2.5, 1.0, "T1b:"),  # theta = 2.8 >= T0 = 2.5 >= tau0 = 2: 1
    ],
)
def test_a_zero_slower_than_every_lag_follows_rules_t1(zero, gain, rule):
    # the rules' closed forms (Skogestad 2003, eq. 10) on (T0 s + 1)/((2s+1)(s+1)(0.2s+1)):
    # the zero takes the lag 2, the second-order model's delay is the plant's alone
    delay = {"T1:": 0.5, "T1a:": 2.4, "T1b:": 2.8}[rule]
    r = half_rule_of_lags(1.0, [2.0, 1.0, 0.2], [zero], delay=delay)
    assert r.plant.dc_gain == pytest.approx(gain, rel=1e-12)
    assert r.lags == pytest.approx([1.0, 0.2], rel=1e-12) and r.delay == delay
    assert any(rule in s for s in r.steps)


@settings(max_examples=60, deadline=None)
@given(st.floats(0.06, 0.6), st.floats(-1.0, 1.0))
def test_the_zero_rules_meet_at_the_boundary_of_t2_and_t3(delay, side):
    # lags 30, 4, 1, 0.3 and a zero between 1 and 4: its neighbour is 4, the delay the other
    # lags leave the second-order model is delay + 0.3/2, so T2 meets T3 at T0 = 5 theta
    # (closed form of the rules: T2's T0/tau0 and T3's 5 theta/tau0 agree there)
    boundary = 5.0 * (delay + 0.15)
    z = boundary * (1.0 + 1e-9 * side)
    r = half_rule_of_lags(1.0, [30.0, 4.0, 1.0, 0.3], [z], delay=delay)
    assert r.plant.dc_gain == pytest.approx(boundary / 4.0, rel=1e-6)
    assert r.lags == pytest.approx([30.0, 1.15], rel=1e-6)
    assert r.delay == pytest.approx(delay + 0.15, rel=1e-6)


def test_the_zero_rules_do_not_jump_where_an_iteration_did():
    # found by a review: iterating the delay through T3's new lag jumped from gain 1 to 0.31
    below, above = (
        half_rule_of_lags(1.0, [30.0, 4.0, 1.0, 0.3], [z], delay=0.1) for z in (1.2499, 1.2501)
    )
    assert below.plant.dc_gain == pytest.approx(above.plant.dc_gain, rel=1e-3)
    assert below.delay == pytest.approx(above.delay, rel=1e-3)
    f = [half_rule_of_lags(1.0, [10.0, 1.0, 0.01], [z], 0.1).foptd for z in (0.5249, 0.5251)]
    assert f[0] == pytest.approx(f[1], rel=1e-3)


def test_two_lags_and_a_lead_zero_keep_a_second_order_model():
    # (s+1)/((10s+1)(2s+1)): T2 would take the lag 2 and leave one; the pair leaves 2 - 1
    r = half_rule(([1.0, 1.0], [20.0, 12.0, 1.0]))
    assert r.lags == pytest.approx([10.0, 1.0], rel=1e-9) and r.delay == 0.0
    assert r.plant.dc_gain == pytest.approx(1.0, rel=1e-12)
    assert any("keeps its 2 lags" in s for s in r.steps)
    # and so on both sides of T0 = 5 theta (a review found a jump there: gain 0.15 -> 1)
    side = [half_rule_of_lags(1.0, [10.0, 1.0], [z], 0.3) for z in (1.4999, 1.5001)]
    assert side[0].plant.dc_gain == pytest.approx(side[1].plant.dc_gain, rel=1e-9)
    assert side[0].lags == pytest.approx(side[1].lags, rel=1e-3)
    # a kept complex pair needs no real lag: the zero takes T2 there (no fallback)
    pair = half_rule(([0.05, 1.0], np.polymul([1.0, 1.0], [100.0, 10.0, 1.0])), delay=0.01)
    gains = [
        half_rule(([t0, 1.0], np.polymul([1.0, 1.0], [100.0, 10.0, 1.0])), 0.01).plant.dc_gain
        for t0 in (0.0499, 0.0501)
    ]
    assert gains[0] == pytest.approx(gains[1], rel=1e-2) and pair.lags == []
    # its first-order model takes T2 (one lag is enough): gain 1/2, lag 10
    assert r.foptd == pytest.approx((0.5, 10.0, 0.0))
