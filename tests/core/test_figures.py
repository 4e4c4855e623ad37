import pytest

from pidpole_core import design, test_bench
from pidpole_core.analysis.robustness import iso_performance
from pidpole_core.figures import plot_contours, plot_pole_zero, plot_region, plot_responses, save

G = test_bench()["G5"]
GAINS = (0.9, 0.45, 1.1)


def _check(path, suffix):
    data = path.read_bytes()
    assert len(data) > 5000
    if suffix == ".png":
        assert data[:8] == b"\x89PNG\r\n\x1a\n"
    else:
        assert b"<svg" in data[:2000]


@pytest.mark.parametrize("suffix", [".png", ".svg"])
def test_every_figure_is_written(tmp_path, suffix):
    res = design(G, 20000, 1, preset="published")
    figures = {
        "responses": plot_responses(G, {"a": GAINS, "b": (0.5, 0.3, 0.2)}, t_end=30),
        "pade_responses": plot_responses(G, {"a": GAINS}, pade_order=5, t_end=30),
        "pole_zero": plot_pole_zero(G, GAINS, orders=range(1, 4)),
        "region": plot_region(res.stable_points("real"), res.robust["real"], "G5 real"),
        "contours": plot_contours(iso_performance(G, GAINS, n=4), "Jinfd"),
    }
    for name, fig in figures.items():
        path = save(fig, tmp_path / f"{name}{suffix}")
        _check(path, suffix)


def test_bad_extension(tmp_path):
    with pytest.raises(ValueError, match="png"):
        save(plot_pole_zero(G, GAINS, orders=[1]), tmp_path / "x.gif")
