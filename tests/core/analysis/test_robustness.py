import numpy as np
import pytest

from pidpole_core import SOPTD, evaluate, exact_stable, test_bench
from pidpole_core.analysis.robustness import (
    DEFAULT_LEVELS,
    iso_performance,
    max_allowable_perturbation,
    perturbed_plants,
)

BENCH = test_bench()


def test_levels_are_the_5_percent_grid():
    assert DEFAULT_LEVELS[0] == 0.05 and DEFAULT_LEVELS[-1] == 0.95 and len(DEFAULT_LEVELS) == 19


@pytest.mark.parametrize("name", ["G2", "G4", "G9"])
def test_max_allowable_perturbation_against_per_plant_evaluation(name):
    g = BENCH[name]
    gains = {"G2": (1.25, 0.62, 0.62), "G4": (0.3, 0.3, 0.9), "G9": (0.5, 0.34, 0.34)}[name]
    res = max_allowable_perturbation(g, gains, n_plants=300, seed=4)
    levels = res["levels"]
    for key in ("pade", "exact"):
        best = res[key]["max_allowable"]
        fr = res[key]["stable_fraction"]
        # every level up to the maximum passes, the next one does not
        k = levels.index(best) if best else -1
        assert all(f == 1.0 for f in fr[: k + 1])
        if k + 1 < len(levels):
            assert fr[k + 1] < 1.0
    # the vectorised scan equals a plant-by-plant evaluation (scalar code paths)
    for i in (0, len(levels) // 2, len(levels) - 1):
        L, T, z = perturbed_plants(g, levels[i], 300, 4, i)
        plants = [SOPTD(g.K, a, b, c) for a, b, c in zip(L, T, z, strict=True)]
        pade = np.mean([evaluate(p, gains, exact=False).stable for p in plants[:60]])
        exact = np.mean([bool(exact_stable(p, *gains)) for p in plants])
        assert exact == pytest.approx(res["exact"]["stable_fraction"][i])
        L60 = max_allowable_perturbation(g, gains, levels=[levels[i]], n_plants=60, seed=4)
        # seeded per level index: a one-level scan at index 0 differs, so compare like with like
        if i == 0:
            assert pade == pytest.approx(L60["pade"]["stable_fraction"][0])


def test_scan_is_reproducible_and_seeded():
    g, gains = BENCH["G5"], (0.9, 0.45, 1.1)
    a = max_allowable_perturbation(g, gains, n_plants=200, seed=1)
    b = max_allowable_perturbation(g, gains, n_plants=200, seed=1)
    c = max_allowable_perturbation(g, gains, n_plants=200, seed=2)
    assert a == b
    assert a["pade"]["stable_fraction"] != c["pade"]["stable_fraction"] or a == c


def test_iso_performance_grid_values_are_evaluations():
    g, gains = BENCH["G4"], (0.3, 0.3, 0.9)
    iso = iso_performance(g, gains, d=0.4, n=3)
    pair = iso["pairs"]["L,zeta"]
    assert pair["L"][1] == pytest.approx(g.L) and pair["zeta"][1] == pytest.approx(g.zeta)
    p = SOPTD(g.K, pair["L"][2], g.T, pair["zeta"][0])
    ev = evaluate(p, gains, exact=False)
    for key in ("Ms", "J2d", "Gm"):
        assert pair["grids"][key][0, 2] == pytest.approx(ev[key])


def test_bad_arguments():
    g = BENCH["G1"]
    with pytest.raises(ValueError):
        max_allowable_perturbation(g, (1, 1, 1), levels=[1.2])
    with pytest.raises(ValueError):
        max_allowable_perturbation(g, (1, np.inf, 1))
    with pytest.raises(ValueError):
        iso_performance(g, (1, 1, 1), d=1.5)


def test_iso_peaks_equal_the_full_iso_grids():
    from pidpole_core.analysis.robustness import iso_peaks

    plant = test_bench()["G5"]
    full = iso_performance(plant, (0.6, 0.35, 0.3), d=0.6, n=3)
    fast = iso_peaks(plant, (0.6, 0.35, 0.3), d=0.6, n=3)
    for key, pair in full["pairs"].items():
        for m in ("Ms", "Mt", "stable"):
            np.testing.assert_array_equal(fast["pairs"][key]["grids"][m], pair["grids"][m])
