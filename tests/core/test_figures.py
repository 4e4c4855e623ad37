from typing import Any, cast

import numpy as np
import pytest

from pidpole_core import SOPTD, design, test_bench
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


def _title(fig):
    return cast(Any, fig)._suptitle  # the artist (get_suptitle gives only its text)


def _texts(fig):
    return {t.get_text() for t in fig.findobj(lambda a: hasattr(a, "get_text"))}


def _inside(fig, artist):
    # the artist's drawn box within the figure's, in pixels
    fig.canvas.draw()
    box, frame = artist.get_window_extent(), fig.bbox
    return box.x0 >= frame.x0 - 1 and box.x1 <= frame.x1 + 1 and box.y1 <= frame.y1 + 1


def test_the_responses_title_of_an_identified_model_fits_and_an_unstable_loop_is_said():
    model = SOPTD(5.339957672973645, 2.79667428285456, 0.9598727047093426, 15.827199689142743)
    fig = plot_responses(model, {"robust": (1.03, 0.0848, 1.41), "too hot": (20.0, 20.0, 20.0)})
    assert _inside(fig, _title(fig)), _title(fig).get_text()
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert labels == ["robust", "too hot: UNSTABLE"]


def test_the_region_legend_says_kept_for_a_target_and_sits_in_a_free_corner():
    res = design(G, 50_000, 1, preset="published", max_ms=1.6)
    fig = plot_region(res.stable_points("real"), res.robust["real"], "G5 real",
                      samples_label="kept samples (Ms <= 1.6)")  # fmt: skip
    legend = fig.axes[0].get_legend()
    assert legend.get_texts()[0].get_text() == "kept samples (Ms <= 1.6)"
    assert legend._loc == 2  # upper left of the 3-D panel, away from the projections
    assert _inside(fig, legend)


def test_the_contours_title_names_the_plant_and_the_gains():
    fig = plot_contours(iso_performance(G, GAINS, n=4), "Ms", plant=G, gains=GAINS)
    title = _title(fig).get_text()
    assert str(G) in title and "Kp 0.9, Ki 0.45, Kd 1.1" in title, title
    assert _inside(fig, _title(fig))


def test_the_fit_figure_names_the_logs_columns_and_time_unit():
    from pidpole_core.figures import plot_identification
    from pidpole_core.plants.identification import identify

    t = np.arange(0.0, 60.0, 0.5)
    u = (t >= 5).astype(float)
    y = 2.0 * (1 - np.exp(-np.clip(t - 7.0, 0, None) / 8.0))
    fig = plot_identification(identify(t, u, y, structure="foptd"), "steptest",
                              columns={"time": "time_s", "input": "CV", "output": "PV"},
                              time_unit="min")  # fmt: skip
    ylabels = [ax.get_ylabel() for ax in fig.axes]
    assert ylabels == ["PV", "CV", "residual"]
    assert fig.axes[2].get_xlabel() == "time_s (min from the first row)"
    assert "measured PV" in _texts(fig)
