"""Design to a robustness target: Ms and Pm with the true delay, decided per sample.

References: the rigorous one-controller measures with the exact delay
(:func:`pidpole_core.analysis.delay.exact_margins`, what ``evaluate`` reports: closed-form
crossovers and
a guaranteed peak search), applied to a subsample of the kept and of the rejected samples.
"""

import numpy as np
import pytest

import pidpole_core.tuning.pipeline.reduction as reduction
from pidpole_core import design, evaluate, test_bench
from pidpole_core.analysis.delay import exact_margins
from pidpole_core.tuning.targets import peak_sensitivity, phase_margins, within_targets

BENCH = test_bench()
TOL = 1e-6  # relative: the vectorised peak against the guaranteed one


@pytest.mark.parametrize("name", ["G1", "G5", "G8", "G9"])
def test_vectorised_peaks_and_margins_match_the_one_controller_measures(name):
    g = BENCH[name]
    pts = design(g, 50_000, 2, preset="published").stable_points("real")
    pick = pts[np.random.default_rng(0).choice(len(pts), min(40, len(pts)), replace=False)]
    P, Q, D = pick[:, 3], pick[:, 4], pick[:, 5]
    ok = within_targets(g, P, Q, D)  # exact-delay stability alone
    ms, pm = (
        peak_sensitivity(g, P[ok], Q[ok], D[ok], eps=0.05),
        phase_margins(g, P[ok], Q[ok], D[ok]),
    )
    for k, i in enumerate(np.flatnonzero(ok)):
        ref = exact_margins(g, (P[i], Q[i], D[i]))
        assert ref["stable"]
        if ref["Ms"] < 1.0 / 0.95:  # below what eps = 0.05 guarantees, the tail bound
            continue
        if ref["Ms"] > 20.0:
            # an almost unstable loop's resonance is too narrow to pin down on a grid; what a
            # target needs is that it is seen to be far above any target a design would set
            assert ms[k] > 20.0, (name, i, ref["Ms"])
            continue
        assert ms[k] == pytest.approx(ref["Ms"], rel=TOL), (name, i)
        assert pm[k] == pytest.approx(ref["Pm"], abs=1e-6), (name, i)
    for i in np.flatnonzero(~ok):
        assert not exact_margins(g, (P[i], Q[i], D[i]))["stable"]


@pytest.mark.parametrize(("name", "max_ms", "min_pm"), [("G5", 1.6, None), ("G9", 2.0, 45.0)])
def test_design_keeps_exactly_the_samples_that_meet_the_targets(name, max_ms, min_pm):
    g = BENCH[name]
    plain = design(g, 50_000, 3, preset="published", pole_types=["real"])
    kept = design(g, 50_000, 3, preset="published", pole_types=["real"], max_ms=max_ms,
                  min_pm=min_pm)  # fmt: skip
    kf = plain.selected["real"]
    every = plain.stable_points("real", kf)
    chosen = kept.stable_points("real", kf)
    assert 0 < len(chosen) < len(every) and kept.counts["real", kf] == len(chosen)
    assert kept.robust["real"]["n_stable"] == len(chosen)
    chosen_rows = {tuple(r) for r in chosen}
    rng = np.random.default_rng(1)
    for row in every[rng.choice(len(every), min(60, len(every)), replace=False)]:
        ref = exact_margins(g, tuple(row[3:]))
        meets = ref["stable"] and ref["Ms"] <= max_ms * (1 + TOL)
        if min_pm is not None:
            meets = meets and ref["Pm"] >= min_pm - 1e-6
        near = ref["stable"] and abs(ref["Ms"] / max_ms - 1) < 10 * TOL
        assert near or meets == (tuple(row) in chosen_rows), (row, ref)
    robust = kept.robust["real"]
    ev = evaluate(g, (robust["Kp"], robust["Ki"], robust["Kd"]))
    assert ev.exact["stable"] and ev.exact["Ms"] <= max_ms * (1 + TOL)
    assert robust["robust_source"] in ("centroid", "nearest_kept_point")


def test_targets_do_not_depend_on_the_split():
    g = BENCH["G4"]
    one = design(g, 200_000, 5, preset="published", max_ms=1.8).to_dict()
    three = design(g, 200_000, 5, preset="published", max_ms=1.8, shards=3).to_dict()
    one.pop("timing"), three.pop("timing")
    assert one == three


def test_a_centroid_that_misses_the_target_gives_way_to_the_nearest_kept_point(monkeypatch):
    monkeypatch.setattr(reduction, "_meets_targets", lambda config, summary: False)
    g = BENCH["G5"]
    res = design(g, 50_000, 1, preset="published", pole_types=["real"], max_ms=1.6)
    robust = res.robust["real"]
    assert robust["robust_source"] == "nearest_kept_point"
    pts = res.stable_points("real")[:, 3:]
    c = robust["centroid"]
    centre = np.array([c["Kp"], c["Ki"], c["Kd"]])
    np.testing.assert_allclose(centre, pts.mean(axis=0), rtol=1e-12)
    nearest = pts[np.argmin(((pts - centre) ** 2).sum(axis=1))]
    assert [robust["Kp"], robust["Ki"], robust["Kd"]] == nearest.tolist()
    assert robust["measures"]["Ms"] == evaluate(g, tuple(nearest))["Ms"]


@pytest.mark.parametrize(("kwargs", "message"), [({"max_ms": 1.0}, "max_ms"),
                                                 ({"min_pm": 200}, "min_pm")])  # fmt: skip
def test_bad_targets_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        design(BENCH["G5"], 1000, 0, **kwargs)
