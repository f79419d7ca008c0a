"""The per-run figures: every file is a PNG of the expected size with something drawn; overlays work."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import SCENARIOS
from matplotlib.figure import Figure
from PIL import Image

from icvs_mj import figures
from icvs_mj.result import RunResult
from icvs_mj.runner import simulate
from icvs_mj.scenario import load_scenario

EXPECTED = [
    "fig04_trajectories.png", "fig05_adjacent_distances.png", "fig06_obstacle_distances.png",
    "fig07_sliding_variables.png", "fig10_control_x.png", "fig11_control_y.png", "fig12_control_heading.png",
    "fig13_wheel_torques.png", "fig14_velocities.png", "fig15_transformed_control_x.png",
    "fig16_transformed_control_y.png", "fig17_transformed_control_heading.png",
]
WIDE = {"fig04_trajectories.png", "fig05_adjacent_distances.png"}


@pytest.fixture(scope="module")
def runs():
    s = load_scenario(SCENARIOS / "paper.toml", ["simulation.horizon=3"])
    return s, simulate(s, "analytic", "arc"), simulate(s, "analytic", "lqr")


def mujoco_like(result: RunResult) -> RunResult:
    """The same run dressed as a MuJoCo result (slip arrays, plant name)."""
    rng = np.random.default_rng(1)
    K, n = result.t.size, result.n_vehicles
    arrays = {**result.arrays, "wheel_slip": rng.normal(0, 0.02, (K, n, 2)), "lateral_slip": rng.normal(0, 0.01, (K, n))}
    return RunResult(arrays, {**result.meta, "plant": "mujoco"}, [])


def check_png(path, size_in):
    assert path.exists() and path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", path
    with Image.open(path) as im:
        assert im.size == (round(size_in[0] * figures.DPI), round(size_in[1] * figures.DPI)), path
        px = np.asarray(im.convert("RGB"))
    assert px.var() > 0, path
    packed = (px[..., 0].astype(np.int32) << 16) | (px[..., 1].astype(np.int32) << 8) | px[..., 2]
    assert len(np.unique(packed)) > 10, path  # lines, text, patches: far more than one colour


def test_run_figures_single_result(runs, tmp_path):
    s, arc, _ = runs
    some = EXPECTED[:4] + ["fig13_wheel_torques.png"]  # the full set is drawn in the overlay test below
    paths = figures.run_figures(tmp_path, s, arc, only=some)
    assert [p.name for p in paths] == some
    assert all(p.parent == tmp_path for p in paths)
    assert not list(tmp_path.glob("*.tmp"))
    for p in paths:
        check_png(p, figures.SIZE_WIDE if p.name in WIDE else figures.SIZE_PANELS)
    assert [f[0] for f in figures.FIGURES] == EXPECTED
    with pytest.raises(ValueError, match="unknown figure"):
        figures.run_figures(tmp_path, s, arc, only=["fig99.png"])


def test_run_figures_overlay_with_mujoco_slip(runs, tmp_path):
    s, arc, lqr = runs
    mj = mujoco_like(arc)
    paths = figures.run_figures(tmp_path, s, [arc, lqr, mj])
    assert [p.name for p in paths] == [*EXPECTED, "mujoco_wheel_slip.png"]
    for p in paths:
        check_png(p, figures.SIZE_WIDE if p.name in WIDE else figures.SIZE_PANELS)
    assert figures.result_labels([arc, lqr, mj]) == ["ARC (analytic)", "LQR (analytic)", "ARC (mujoco)"]


def test_overlay_axes_content(runs):
    s, arc, lqr = runs
    n = s.n_vehicles
    assert figures.result_labels([arc, lqr]) == ["ARC", "LQR"]
    assert figures.result_labels([arc, arc]) == ["ARC #1", "ARC #2"]
    fig, ax = figures.fig_adjacent_distances(s, [arc, lqr])
    assert len(ax.lines) == 2 * n + 3  # every pair per result, d_f and its two bounds
    np.testing.assert_array_equal(ax.lines[n].get_ydata(), lqr.d_adj[:, 0])
    assert ax.lines[n].get_linestyle() == "--"
    fig, axes = figures.fig_sliding_variables(s, [arc, lqr])
    assert axes.shape == (n, 1)
    np.testing.assert_array_equal(axes[2, 0].lines[1].get_ydata(), lqr.beta[:, 2])
    fig, axes = figures.fig_wheel_torques(s, arc)
    assert axes.shape == (n, 2)
    np.testing.assert_array_equal(axes[1, 0].lines[0].get_ydata(), arc.u[:, 1, 0])
    fig, axes = figures.fig_obstacle_distances(s, [arc, lqr])
    assert sum(ax.get_visible() for ax in axes.ravel()) == len(s.obstacles) + 1
    with pytest.raises(ValueError):
        figures.fig_wheel_slip(s, [arc])


def test_reusable_axes_pieces(runs):
    s, arc, lqr = runs
    fig = Figure(figsize=(8, 3))
    ax1, ax2 = fig.subplots(1, 2)
    assert figures.plot_trajectories(ax1, s, [arc, lqr]) is ax1
    assert figures.plot_adjacent_distances(ax2, s, arc) is ax2
    paths = [line for line in ax1.lines if len(line.get_xdata()) == arc.t.size]
    assert len(paths) == 2 * s.n_vehicles
    assert len(ax1.patches) >= 3 * len(s.obstacles)  # discs and both rings


def test_no_figure_cuts_off_its_legend(runs, tmp_path):
    """Every per-run figure keeps its legends inside the figure; a legend placed outside the axes without
    room makes save_figure fall back to a tight bounding box rather than cut it off."""
    s, arc, lqr = runs
    for name, builder in figures.FIGURES:
        fig, _ = builder(s, [arc, lqr])
        figures.save_figure(fig, tmp_path / name)
        assert not figures.clipped_legends(fig), name
    fig = Figure(figsize=(4, 3), dpi=figures.DPI)
    ax = fig.subplots()
    ax.plot([0, 1], [0, 1], label="a long legend entry")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0))
    path = figures.save_figure(fig, tmp_path / "outside.png")
    assert figures.clipped_legends(fig)  # on the 4 x 3 in canvas it sticks out ...
    with Image.open(path) as im:
        assert im.size[0] > 4 * figures.DPI  # ... so the file was saved wide enough to hold it
