"""The design at the plant's time scale (``box_scale="plant"``): omega_cl in units of 1/tau_s,
tau_s = (L + 2 zeta T)^(2/3) L^(1/3), makes the design time-stretch invariant. Reference: the
closed form of a time stretch (t -> a t maps L, T to a L, a T and K to K / a^2, the dc gain
unchanged; the gains of the same closed loop are Kp, Ki / a, Kd a)."""

from __future__ import annotations

from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pidpole_core import SOPTD, design
from pidpole_core.tuning.pipeline import DesignConfig
from pidpole_core.tuning.sampling import PRESETS


@settings(max_examples=20, deadline=None)
@given(
    L=st.floats(0.1, 3.0),
    T=st.floats(0.2, 3.0),
    zeta=st.floats(0.3, 3.0),
    gain=st.floats(0.1, 10.0),
    a=st.floats(-2.0, 3.0).map(lambda e: 10.0**e),  # 1e-2..1e3, log-uniform
    seed=st.integers(0, 1000),
)
def test_a_stretched_plant_gets_the_same_design_stretched(L, T, zeta, gain, a, seed):
    g = SOPTD(gain / T**2, L, T, zeta)
    stretched = SOPTD(g.K / a**2, a * L, a * T, zeta)
    assert stretched.dc_gain == pytest.approx(g.dc_gain, rel=1e-12)
    opts: dict[str, Any] = {
        "preset": "published",
        "box_scale": "plant",
        "pole_types": ["real", "mixed"],
    }
    one, other = design(g, 6000, seed, **opts), design(stretched, 6000, seed, **opts)
    assert one.counts == other.counts
    for pt in ("real", "mixed"):
        r, s = one.robust[pt], other.robust[pt]
        assert (r is None) == (s is None)
        if r is not None:
            assert s["Kp"] == pytest.approx(r["Kp"], rel=1e-7)
            assert s["Ki"] == pytest.approx(r["Ki"] / a, rel=1e-7)
            assert s["Kd"] == pytest.approx(r["Kd"] * a, rel=1e-7)


def test_a_slow_plant_keeps_samples_at_plant_scale():
    # lags 120 s and 30 s, L = 15 s: the stated box in rad/s keeps none of 1e5 samples
    slow = SOPTD.from_lags(1.0, 120.0, 30.0, L=15.0)
    absolute = design(slow, 100_000, 1, pole_types=["real"], kp_from=["s1", "s2", "s3", "s4"])
    at_plant = design(slow, 100_000, 1, box_scale="plant", pole_types=["real"])
    assert max(absolute.to_dict()["counts"]["real"].values()) == 0
    assert max(at_plant.to_dict()["counts"]["real"].values()) >= 1000  # >= 1 % of the box


def test_the_document_states_both_boxes():
    g = SOPTD.from_lags(1.0, 120.0, 30.0, L=15.0)
    cfg = DesignConfig(g, 1000, 1, PRESETS["stated"], box_scale="plant")
    doc = cfg.to_dict()
    tau = (15.0 + 150.0) ** (2 / 3) * 15.0 ** (1 / 3)  # L + 2 zeta T = L + T1 + T2
    assert cfg.time_scale == pytest.approx(tau)
    assert doc["box_scale"] == "plant" and doc["design_space"]["omega_cl"] == [1.0, 10.0]
    assert doc["absolute_design_space"]["omega_cl"] == pytest.approx([1.0 / tau, 10.0 / tau])
    assert DesignConfig.from_dict(cfg.to_record()) == cfg
