"""The figures stay readable at any episode length and scene count: no text overprints other
text, every viewpoint is labelled, the bins are what the data has, legends sit outside the data.

Overlap is measured on the drawn figure (the text boxes matplotlib's renderer reports)."""

import io

import jax
import matplotlib.image as mpimg
import numpy as np
import pytest
from matplotlib.text import Text

from lgas_jax._src.evaluation import report
from lgas_jax._src.evaluation.evaluate import EvalResult
from lgas_jax._src.interface.plots.episode import coverage_figure, object_labels
from lgas_jax._src.interface.plots.scene import scene_figure
from lgas_jax._src.interface.plots.style import pyplot


def _texts(ax, ticks: bool = False) -> list:
    out = [t for t in ax.texts if t.get_visible() and t.get_text().strip()]
    if ticks:
        out += [t for t in ax.get_xticklabels() if t.get_text().strip()]
    return out


def _overprints(fig, texts) -> list:
    """Pairs of texts whose drawn boxes (text only, no arrow) overlap by more than 1 px."""
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    boxes = [Text.get_window_extent(t, r) for t in texts]  # the text, not the leader line
    bad = []
    for i in range(len(texts)):
        for j in range(i + 1, len(texts)):
            a, b = boxes[i], boxes[j]
            if min(a.x1, b.x1) - max(a.x0, b.x0) > 1 and min(a.y1, b.y1) - max(a.y0, b.y0) > 1:
                bad.append((texts[i].get_text(), texts[j].get_text()))
    return bad


@pytest.fixture(scope="module")
def scene():
    from lgas_jax._src.scene.scene import sample_scene

    return sample_scene(jax.random.PRNGKey(5))


def _long_episode(scene, n_views=8, per_view=3):
    """A max-length episode: every viewpoint removes per_view objects, the same few again."""
    slots = [int(k) for k in np.flatnonzero(np.asarray(scene.active))][:4]
    removed, step_view = [], []
    for v in range(n_views):
        removed += [-1] + [slots[(v + i) % len(slots)] for i in range(per_view)]
        step_view += [v] * (1 + per_view)
    cov = np.linspace(0.2, 0.79, len(removed))
    return cov, np.asarray(removed), np.asarray(step_view)


def test_coverage_figure_wraps_a_long_episode(scene):
    cov, removed, step_view = _long_episode(scene)
    labels = object_labels(scene)
    fig = coverage_figure(0.15, cov, removed, step_view, 0.8, labels, "a long title " * 12)
    try:
        axes = fig.axes
        n = cov.size + 1
        assert len(axes) == -(-n // 12) == 3  # 33 images on rows of 12
        w, h = fig.get_size_inches()
        assert w <= 14.0 and h <= 3 * 3.0 + 1.0  # the width does not grow with the episode
        ticks = [t.get_text().split("\n")[0] for ax in axes for t in ax.get_xticklabels()]
        assert ticks == [f"I{s}" for s in range(n)]
        for ax in axes:
            assert not _overprints(fig, _texts(ax, ticks=True)), _overprints(
                fig, _texts(ax, ticks=True))
        # every removal is named under its image, wrapped to the image's width
        names = [t.get_text() for ax in axes for t in ax.get_xticklabels()]
        for s, k in enumerate(removed, start=1):
            if k >= 0:
                assert names[s].replace("\n", " ").startswith(f"I{s} −{labels[int(k)]}"[:12])
        # the legend is above the first row's data, not on it
        fig.canvas.draw()
        leg = axes[0].get_legend().get_window_extent()
        assert leg.y0 >= axes[0].get_window_extent().y1 - 1
        for vi in range(8):  # every viewpoint named in some row
            assert any(t.get_text() in (f"viewpoint v{vi + 1}", f"v{vi + 1}")
                       for ax in axes for t in ax.texts)
    finally:
        pyplot().close(fig)


def test_coverage_figure_short_episode_one_row(scene):
    fig = coverage_figure(0.3, [0.5, 0.85], [-1, 3], [0, 0], 0.8, object_labels(scene))
    try:
        assert len(fig.axes) == 1 and fig.get_size_inches()[0] <= 6.0
    finally:
        pyplot().close(fig)


def test_scene_figure_labels_every_viewpoint_once_without_overprint(scene):
    """Eight viewpoints a few centimetres apart (a crowd) and repeated removals."""
    base = np.array([0.10, -0.50, 0.80, 0.90, -0.30, 0.65])
    views = np.stack([base + np.array([0.03 * (i % 3), 0.02 * i, -0.01 * (i % 2), 0, 0, 0])
                      for i in range(8)])
    v0 = np.array([0.15, 0.0, 0.76, 0.73, 0.0, 0.70])
    slots = [int(k) for k in np.flatnonzero(np.asarray(scene.active))]
    removed = [slots[0], slots[1], slots[2], slots[0], slots[1], slots[0], slots[3]]
    anchor = slots[5]
    labels = object_labels(scene)
    box = np.array([[0.45, -0.57, 0.56], [1.0, -0.04, 0.83]])
    fig = scene_figure(scene, box, views, v0, removed, anchor, labels, "title")
    try:
        ax3, ax2 = fig.axes[:2]
        names = ["v0"] + [f"v{i + 1}" for i in range(8)]
        for ax in (ax3, ax2):
            shown = [t.get_text() for t in _texts(ax) if t.get_text().startswith("v")]
            assert sorted(shown) == sorted(names), shown
            assert not _overprints(fig, _texts(ax)), _overprints(fig, _texts(ax))
        # removed objects numbered in order of first removal, the anchor "A"; the key names
        # each with its removal count, outside the plan's axes
        tags = [t.get_text() for t in _texts(ax2) if not t.get_text().startswith("v")]
        assert sorted(tags) == ["1", "2", "3", "4", "A"]
        key = [t.get_text() for t in ax2.get_legend().get_texts()]
        assert f"1: {labels[slots[0]]}, removed 3×" in key
        assert f"4: {labels[slots[3]]}, removed 1×" in key
        assert f"A: {labels[anchor]} (the anchor)" in key
        fig.canvas.draw()
        leg, plan = ax2.get_legend().get_window_extent(), ax2.get_window_extent()
        assert leg.x0 >= plan.x1 - 1
        # the 3D panel and the plan view sit close: no big gap between them
        gap = plan.x0 - ax3.get_window_extent().x1
        assert gap < 0.1 * fig.bbox.width, gap
    finally:
        pyplot().close(fig)


def _result(densities, methods=("ours", "RS-RB", "S-VB"), success=None):
    eps = []
    for m in methods:
        for i, d in enumerate(densities):
            eps.append(dict(method=m, scene=i, density=float(d),
                            success=True if success is None else bool(success[i]),
                            objects_moved=i % 3, viewpoints=1 + i % 2))
    return EvalResult(rows=[], episodes=eps, settings=dict(methods=list(methods),
                                                           n_scenes=len(densities)))


def test_density_bins_are_what_the_data_has():
    edges, idx = report.density_bins([30.0, 80.0, 55.0], 4)  # 3 scenes: 3 bins, not 4
    assert len(edges) == 4 and idx.tolist() == [0, 2, 1]
    edges, idx = report.density_bins([1.0, 1.0, 1.0, 1.0, 1.0, 2.0, 3.0], 4)  # ties
    assert np.all(np.bincount(idx) > 0) and len(edges) - 1 == len(np.unique(idx))


def test_density_figure_three_scenes():
    res = _result([30.0, 80.0, 55.0])
    png = report.density_figure_png(res)
    img = mpimg.imread(io.BytesIO(png))
    assert img.shape[1] > img.shape[0]
    fig = report.density_figure(res)
    try:
        assert "3 bins, one per distinct density" in fig._suptitle.get_text()
        ticks = [t.get_text() for t in fig.axes[0].get_xticklabels()]
        assert ticks == ["30\n(1 scene)", "55\n(1 scene)", "80\n(1 scene)"]
        # SR 100% everywhere: each method's bar has its own x, none hidden behind another
        bars = fig.axes[0].patches
        xs = sorted(round(b.get_x(), 6) for b in bars)
        assert len(bars) == 9 and len(set(xs)) == 9
        # lines told apart by marker and dash as well as colour
        styles = {(ln.get_marker(), ln.get_linestyle()) for ln in fig.axes[1].lines}
        assert len(styles) == 3
        fig.canvas.draw()
        leg = fig.legends[0].get_window_extent()
        for ax in fig.axes:
            a = ax.get_window_extent()
            assert leg.x0 >= a.x1 - 1 or leg.x1 <= a.x0 + 1, "legend over the data"
    finally:
        pyplot().close(fig)
