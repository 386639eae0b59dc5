"""Floor figures a reader can read: a long building name's title stays on the figure, and
the axes count metres from the building's south-west corner whatever its frame."""

from __future__ import annotations

import matplotlib
import pytest

matplotlib.use("Agg")

import numpy as np  # noqa: E402

from fpkit import plotting  # noqa: E402
from fpkit.buildings import Building  # noqa: E402


def _building(name: str) -> Building:
    # the frame's origin at the perimeter's first vertex, the building south-west of it
    ring = np.array([[0, 0], [-30, 0], [-30, -70], [2, -73], [0, 0]], float)
    return Building("B", name, (1, 2), None, ring)


def test_a_long_title_stays_on_the_figure_and_the_axes_start_at_zero():
    b = _building("Mohawk/McMaster Institute for Applied Health Sciences")
    x0, y0, x1, y1 = b.bounds()
    g = np.array([[x, y] for x in np.arange(x0, x1, 2.0) for y in np.arange(y0, y1, 2.0)])
    fig = plotting.heatmap_plot(g, np.full(len(g), 20.0), b, 2, prior_variance=40.0)
    fig.canvas.draw()
    ax = fig.axes[0]
    r = fig.canvas.get_renderer()
    title, page = ax.title.get_window_extent(r), fig.bbox
    assert title.x0 >= page.x0 and title.x1 <= page.x1 and title.y1 <= page.y1
    assert "Sciences" in ax.get_title()
    for axis in (ax.xaxis, ax.yaxis):
        labels = [t.get_text() for t in axis.get_ticklabels() if t.get_text()]
        values = [float(v.replace("\u2212", "-")) for v in labels]
        assert min(values) == 0 and all(v >= 0 for v in values), labels


@pytest.mark.slow
def test_a_participant_figure_draws_any_time_span_without_a_warning():
    import warnings

    import pandas as pd
    for span_h in (0.0, 0.5, 23, 25, 49, 400, 3000, 9000):
        for k in (1, 2, 20):
            t = 1.57e12 + np.linspace(0, span_h * 3.6e6, k)
            up = pd.DataFrame({"start_ms": t, "valid": [i % 2 == 0 for i in range(k)]})
            sc = pd.DataFrame({"t_ms": t + 1000, "score": np.ones(k)})
            with warnings.catch_warnings():
                warnings.simplefilter("error")
                fig = plotting.participant_figure(up, sc, "America/Toronto")
                fig.canvas.draw()
            import matplotlib.pyplot as plt
            plt.close(fig)
