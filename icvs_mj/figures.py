"""The paper's per-run figures (section 5, Figs. 4-7 and 10-17) from one or several results.

Every ``fig_*`` function takes ``(scenario, results)`` and returns ``(fig, axes)``; nothing is saved to a
fixed path.  ``results`` is one :class:`~icvs_mj.result.RunResult` or a list of them, overlaid on the same
axes as the paper overlays ARC and LQR: each result gets a line style (and, in the per-vehicle panels, a
colour) and a label from ``meta['label']`` or ``meta['controller']`` (plus the plant when plants differ).
Vehicles keep one colour everywhere (matplotlib's tab10, the same as the Rerun recording).

:func:`run_figures` writes the PNGs of one run folder.  Figures are plain ``matplotlib.figure.Figure``
objects (no pyplot, so no global backend state and nothing to close).  The axes-level pieces
:func:`plot_trajectories` and :func:`plot_adjacent_distances` are reused by reports (Figs. 18-19 are
these two for the time-varying spacing scenarios).
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.legend import Legend
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Polygon, Rectangle

from icvs_mj.result import RunResult
from icvs_mj.scenario import Scenario

DPI = 100
#: Figure sizes in inches (pixel size = size x DPI).
SIZE_WIDE = (12.0, 6.0)
SIZE_PANELS = (12.0, 8.0)

RESULT_COLORS = ("C0", "C3", "C2", "C1", "C4", "C5", "C6", "C8", "C9")
RESULT_STYLES = ("-", "--", ":", "-.")
SAFETY_COLOR = "tab:orange"
ACTIVATION_COLOR = "tab:blue"
_COMPONENT = {"x": (0, "x", "N"), "y": (1, "y", "N"), "psi": (2, "ψ", "N·m")}

Results = RunResult | Sequence[RunResult]


def _as_list(results: Results) -> list[RunResult]:
    return [results] if isinstance(results, RunResult) else list(results)


def vehicle_color(i: int) -> str:
    return f"C{i % 10}"


def result_labels(results: Results) -> list[str]:
    """One label per result: ``meta['label']`` or the controller in capitals, the plant added when the
    results come from different plants, and ``#k`` added to labels that would otherwise repeat."""
    results = _as_list(results)
    plants = {r.meta.get("plant") for r in results}
    labels = []
    for r in results:
        lab = r.meta.get("label") or str(r.meta.get("controller", "run")).upper()
        if len(plants) > 1 and not r.meta.get("label"):
            lab = f"{lab} ({r.meta.get('plant', '?')})"
        labels.append(lab)
    for lab in set(labels):
        idx = [k for k, v in enumerate(labels) if v == lab]
        if len(idx) > 1:
            for n, k in enumerate(idx):
                labels[k] = f"{lab} #{n + 1}"
    return labels


def _style(j: int) -> str:
    return RESULT_STYLES[j % len(RESULT_STYLES)]


def _result_color(j: int) -> str:
    return RESULT_COLORS[j % len(RESULT_COLORS)]


def _result_legend(ax: Axes, labels: Sequence[str], loc: str = "upper right", colored: bool = False) -> None:
    """A legend of line styles (and colours) naming the results; nothing for a single result."""
    if len(labels) < 2:
        return
    handles = [Line2D([], [], color=_result_color(j) if colored else "0.2", ls=_style(j))
               for j in range(len(labels))]
    # a second legend as an extra artist, so it does not replace the axes' own legend
    ax.add_artist(Legend(ax, handles, list(labels), loc=loc, fontsize=8, framealpha=0.8))


def _reference_polyline(scenario: Scenario, n: int = 400) -> np.ndarray:
    from icvs_mj.control.reference import reference_polyline

    return reference_polyline(scenario.reference, n)


def _new_figure(size: tuple[float, float], **margins: float) -> Figure:
    """A figure with fixed margins (fractions of the figure): a constrained or tight layout would double
    the cost of every save."""
    fig = Figure(figsize=size, dpi=DPI)
    fig.subplots_adjust(**{"left": 0.07, "right": 0.98, "top": 0.92, "bottom": 0.08, **margins})
    return fig


# ----------------------------------------------------------------------------------------------------------
# Axes-level pieces
# ----------------------------------------------------------------------------------------------------------


def obstacle_paths(scenario: Scenario, n: int = 200) -> np.ndarray:
    """Obstacle centres (n, N_o, 2) over the horizon (static ones repeated)."""
    from icvs_mj.plants.base import obstacle_positions

    return np.asarray(obstacle_positions(scenario, np.linspace(0.0, scenario.simulation.horizon, n)))


def plot_obstacles(ax: Axes, scenario: Scenario, *, rings: bool = True) -> None:
    """Obstacles as grey discs, with their safety distance d̲_o (dashed) and activation radius d̄_o
    (dotted) about each centre."""
    apf = scenario.apf
    for k, patch in enumerate(scenario.terrain):  # friction patches (MuJoCo), under everything else
        (cx, cy), (sx, sy) = patch.center, patch.size
        ax.add_patch(Rectangle((cx - sx / 2, cy - sy / 2), sx, sy, facecolor=(0.75, 0.62, 0.42, 0.45),
                               edgecolor=(0.55, 0.45, 0.30), lw=0.8, zorder=0.5,
                               label="terrain patch (μ)" if k == 0 else None))
        ax.annotate(f"μ = {patch.friction:g}", (cx, cy), ha="center", va="center", fontsize=7, zorder=0.6)
    paths = obstacle_paths(scenario)
    for k, o in enumerate(scenario.obstacles):
        if o.moving:  # the path it takes, and where it starts (the disc below is where it is at the end)
            ax.plot(paths[:, k, 0], paths[:, k, 1], color="0.45", ls="--", lw=1, zorder=1)
            ax.add_patch(Circle(o.center, o.radius, fill=False, edgecolor="0.45", ls=":", lw=1, zorder=1))
            o = dataclasses.replace(o, center=tuple(paths[-1, k]))
        ax.add_patch(Circle(o.center, o.radius, facecolor="0.6", edgecolor="0.3", lw=1, zorder=1,
                            label="obstacle" if k == 0 else None))
        ax.annotate(f"O{k}", o.center, ha="center", va="center", fontsize=9, zorder=2)
        if rings:
            ax.add_patch(Circle(o.center, apf.do_min, fill=False, ec=SAFETY_COLOR, ls="--", lw=1, zorder=1,
                                label="safety distance $\\underline{d}_o$" if k == 0 else None))
            ax.add_patch(Circle(o.center, apf.do_max, fill=False, ec=ACTIVATION_COLOR, ls=":", lw=1.2, zorder=1,
                                label="activation radius $\\bar{d}_o$" if k == 0 else None))


def plot_trajectories(ax: Axes, scenario: Scenario, results: Results) -> Axes:
    """Fig. 4: vehicle paths (colour per vehicle, line style per result) with the obstacles, their
    d̲_o/d̄_o circles, the reference curve and its points, start markers and the final footprints."""
    results = _as_list(results)
    labels = result_labels(results)
    plot_obstacles(ax, scenario)
    ref = _reference_polyline(scenario)
    ax.plot(ref[:, 0], ref[:, 1], color="k", ls="-.", lw=1.2, label="reference $y_a(x)$", zorder=3)
    pts = np.asarray(scenario.reference.points, float)
    ax.plot(pts[:, 0], pts[:, 1], "k^", ms=5, zorder=3, label="reference points")
    n = scenario.n_vehicles
    from icvs_mj.plants.mujoco.scene import vehicle_geometry

    tray = vehicle_geometry(scenario.vehicle).outline()  # the simulated vehicle's outline
    for j, r in enumerate(results):
        q = r.arrays["q"]
        for i in range(q.shape[1]):
            c = vehicle_color(i)
            ax.plot(q[:, i, 0], q[:, i, 1], color=c, ls=_style(j), lw=1.4, zorder=4,
                    label=f"ICV {i}" if j == 0 else None)
            ok = np.flatnonzero(np.all(np.isfinite(q[:, i]), axis=1))
            if ok.size:
                ax.plot(*q[ok[0], i, :2], "o", color=c, ms=4, zorder=5)
                x, y, psi = q[ok[-1], i]
                R = np.array([[math.cos(psi), -math.sin(psi)], [math.sin(psi), math.cos(psi)]])
                ax.add_patch(Polygon(tray @ R.T + [x, y], closed=True, fc=c, ec="k", lw=0.5, alpha=0.8, zorder=6))
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, ncol=2 if n > 6 else 1)
    if len(labels) > 1:
        handles = [Line2D([], [], color="0.2", ls=_style(j)) for j in range(len(labels))]
        ax.add_artist(Legend(ax, handles, labels, loc="lower left", bbox_to_anchor=(1.01, 0.0), fontsize=8))
    return ax


def plot_adjacent_distances(ax: Axes, scenario: Scenario, results: Results) -> Axes:
    """Fig. 5: adjacent distances d_k of the ring pairs (colour per pair, line style per result) with
    the reference d_f(t) and the barrier bounds d_f ± ē."""
    results = _as_list(results)
    labels = result_labels(results)
    eb = scenario.spacing.error_bound
    for j, r in enumerate(results):
        t, d = r.arrays["t"], r.arrays["d_adj"]
        n = d.shape[1]
        for k in range(n):
            ax.plot(t, d[:, k], color=vehicle_color(k), ls=_style(j), lw=1.2,
                    label=f"$d_{{{k}{(k + 1) % n}}}$" if j == 0 else None)
    t, d_f = results[0].arrays["t"], results[0].arrays["d_f"]
    ax.plot(t, d_f, color="k", lw=1.2, label="$d_f$")
    ax.plot(t, d_f - eb, color="tab:red", ls="--", lw=1.0, label="$d_f \\pm \\bar{e}$")
    ax.plot(t, d_f + eb, color="tab:red", ls="--", lw=1.0)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("adjacent distance (m)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper right", fontsize=8, ncol=2, framealpha=0.8)
    _result_legend(ax, labels, loc="lower right")
    return ax


def plot_obstacle_distance(ax: Axes, scenario: Scenario, results: Results, k: int) -> Axes:
    """Fig. 6a-c: distance of every vehicle to obstacle k's centre, with d̲_o and d̄_o."""
    results = _as_list(results)
    for j, r in enumerate(results):
        t, d = r.arrays["t"], r.arrays["d_obs"][:, :, k]
        for i in range(d.shape[1]):
            ax.plot(t, d[:, i], color=vehicle_color(i), ls=_style(j), lw=1.2, label=f"ICV {i}" if j == 0 else None)
    ax.axhline(scenario.apf.do_min, color=SAFETY_COLOR, ls="--", lw=1, label="$\\underline{d}_o$")
    ax.axhline(scenario.apf.do_max, color=ACTIVATION_COLOR, ls=":", lw=1.2, label="$\\bar{d}_o$")
    ax.set_title(f"distance to obstacle O{k}", fontsize=10)
    ax.set_ylabel("distance (m)")
    ax.grid(True, alpha=0.3)
    return ax


def plot_activation_count(ax: Axes, scenario: Scenario, results: Results) -> Axes:
    """Fig. 6d: number of vehicles within the activation radius d̄_o of any obstacle."""
    from icvs_mj.metrics import activation_count

    results = _as_list(results)
    for j, (r, lab) in enumerate(zip(results, result_labels(results), strict=True)):
        ax.step(r.arrays["t"], activation_count(r, scenario.apf.do_max), where="post", color=_result_color(j),
                ls=_style(j), lw=1.4, label=lab)
    ax.set_ylim(-0.2, scenario.n_vehicles + 0.2)
    ax.yaxis.get_major_locator().set_params(integer=True)
    ax.set_title("vehicles within $\\bar{d}_o$", fontsize=10)
    ax.set_ylabel("count")
    ax.grid(True, alpha=0.3)
    if len(results) > 1:
        ax.legend(fontsize=8)
    return ax


# ----------------------------------------------------------------------------------------------------------
# Figures
# ----------------------------------------------------------------------------------------------------------


def fig_trajectories(scenario: Scenario, results: Results) -> tuple[Figure, Axes]:
    fig = _new_figure(SIZE_WIDE, left=0.06, right=0.83, top=0.94, bottom=0.09)
    ax = fig.add_subplot()
    plot_trajectories(ax, scenario, results)
    ax.set_title("Trajectory tracking and obstacle avoidance (Fig. 4)")
    return fig, ax


def fig_adjacent_distances(scenario: Scenario, results: Results) -> tuple[Figure, Axes]:
    fig = _new_figure(SIZE_WIDE, left=0.06, top=0.94, bottom=0.09)
    ax = fig.add_subplot()
    plot_adjacent_distances(ax, scenario, results)
    ax.set_title("Adjacent-vehicle distances (Fig. 5)")
    return fig, ax


def fig_obstacle_distances(scenario: Scenario, results: Results) -> tuple[Figure, np.ndarray]:
    """Fig. 6: one panel per obstacle (a, b, c, ...) and the activation count (d)."""
    n_o = len(scenario.obstacles)
    ncols = 2
    nrows = max(1, math.ceil((n_o + 1) / ncols))
    fig = _new_figure(SIZE_PANELS, left=0.06, bottom=0.11, top=0.93, hspace=0.22, wspace=0.15)
    axes = fig.subplots(nrows, ncols, sharex=True, squeeze=False)
    flat = axes.ravel()
    for k in range(n_o):
        plot_obstacle_distance(flat[k], scenario, results, k)
    plot_activation_count(flat[n_o], scenario, results)
    for ax in flat[n_o + 1:]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    if n_o + 1 < flat.size:  # the panel above an empty slot is the last one in its column
        flat[n_o + 1 - ncols].set_xlabel("t (s)")
        flat[n_o + 1 - ncols].xaxis.set_tick_params(labelbottom=True)
    if n_o:  # one legend for all panels, under them
        handles, labels = flat[0].get_legend_handles_labels()
        res = result_labels(results)
        if len(res) > 1:
            handles += [Line2D([], [], color="0.2", ls=_style(j)) for j in range(len(res))]
            labels += res
        fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 8), fontsize=8)
    for k, ax in enumerate(flat[:n_o + 1]):
        ax.set_title(f"({chr(ord('a') + k)}) {ax.get_title()}", fontsize=10)
    fig.suptitle("Obstacle distances and activated obstacle constraints (Fig. 6)")
    return fig, axes


def fig_per_vehicle(results: Results, columns: Sequence[tuple[str, Callable[[RunResult], np.ndarray], str]],
                    title: str) -> tuple[Figure, np.ndarray]:
    """One row per vehicle and one column per quantity; every result overlaid in each panel (colour and
    line style per result).  ``columns``: (panel title, array (K, N) of a result, y label)."""
    results = _as_list(results)
    labels = result_labels(results)
    n = results[0].n_vehicles
    fig = _new_figure(SIZE_PANELS, left=0.07, bottom=0.07, top=0.92, hspace=0.12,
                      wspace=0.18 + 0.07 * max(0, len(columns) - 2))
    axes = fig.subplots(n, len(columns), sharex=True, squeeze=False)
    for c, (name, get, ylabel) in enumerate(columns):
        for j, r in enumerate(results):
            t, v = r.arrays["t"], get(r)
            for i in range(n):
                axes[i, c].plot(t, v[:, i], color=_result_color(j), ls=_style(j), lw=1.0,
                                label=labels[j] if i == 0 else None)
        axes[0, c].set_title(name, fontsize=10)
        for i in range(n):
            ax = axes[i, c]
            ax.grid(True, alpha=0.3)
            ax.tick_params(labelsize=8)
            ax.set_ylabel(f"ICV {i}\n{ylabel}", fontsize=8)
        axes[-1, c].set_xlabel("t (s)")
    if len(results) > 1:
        axes[0, -1].legend(fontsize=8, loc="upper right", framealpha=0.8)
    fig.suptitle(title)
    return fig, axes


def fig_sliding_variables(scenario: Scenario, results: Results) -> tuple[Figure, np.ndarray]:
    return fig_per_vehicle(results, [("sliding variable β", lambda r: r.arrays["beta"], "β (rad/s)")],
                           "Sliding variables (Fig. 7)")


def fig_control(scenario: Scenario, results: Results, component: str) -> tuple[Figure, np.ndarray]:
    """Figs. 10-12: the total generalized control τ in the x, y or heading direction."""
    j, lab, unit = _COMPONENT[component]
    fig_no = 10 + j
    return fig_per_vehicle(results, [(f"τ_{lab}", lambda r: r.arrays["tau"][:, :, j], f"τ_{lab} ({unit})")],
                           f"Generalized control input, {'heading' if component == 'psi' else component}-direction "
                           f"(Fig. {fig_no})")


def fig_transformed_control(scenario: Scenario, results: Results, component: str) -> tuple[Figure, np.ndarray]:
    """Figs. 15-17: the transformed-constraint control τ_g2 (Eq. 32) in the x, y or heading direction."""
    j, lab, unit = _COMPONENT[component]
    return fig_per_vehicle(results, [(f"τ_g2,{lab}", lambda r: r.arrays["tau_g2"][:, :, j], f"({unit})")],
                           f"Transformed-constraint control, {'heading' if component == 'psi' else component}-"
                           f"direction (Fig. {15 + j})")


def fig_wheel_torques(scenario: Scenario, results: Results) -> tuple[Figure, np.ndarray]:
    return fig_per_vehicle(results, [("(a) left-wheel torque $u^L$", lambda r: r.arrays["u"][:, :, 0], "N·m"),
                                     ("(b) right-wheel torque $u^R$", lambda r: r.arrays["u"][:, :, 1], "N·m")],
                           "Mapped wheel torques (Fig. 13)")


def fig_velocities(scenario: Scenario, results: Results) -> tuple[Figure, np.ndarray]:
    return fig_per_vehicle(results, [("(a) $\\dot{x}$", lambda r: r.arrays["qd"][:, :, 0], "m/s"),
                                     ("(b) $\\dot{y}$", lambda r: r.arrays["qd"][:, :, 1], "m/s")],
                           "Vehicle velocities (Fig. 14)")


def has_slip(result: RunResult) -> bool:
    return "wheel_slip" in result.arrays


def fig_wheel_slip(scenario: Scenario, results: Results) -> tuple[Figure, np.ndarray]:
    """MuJoCo results: longitudinal slip of the u^L and u^R wheels and the lateral slip velocity (results
    without slip arrays are left out)."""
    results = [r for r in _as_list(results) if has_slip(r)]
    if not results:
        raise ValueError("no result has wheel_slip (MuJoCo results only)")
    cols = [("left-wheel slip", lambda r: r.arrays["wheel_slip"][:, :, 0], "slip"),
            ("right-wheel slip", lambda r: r.arrays["wheel_slip"][:, :, 1], "slip")]
    if all("lateral_slip" in r.arrays for r in results):
        cols.append(("lateral slip velocity", lambda r: r.arrays["lateral_slip"], "m/s"))
    return fig_per_vehicle(results, cols, "Wheel slip (MuJoCo)")


#: (file name, figure builder) of every per-run figure, in paper order.
FIGURES: tuple[tuple[str, Callable[[Scenario, list[RunResult]], tuple[Figure, object]]], ...] = (
    ("fig04_trajectories.png", fig_trajectories),
    ("fig05_adjacent_distances.png", fig_adjacent_distances),
    ("fig06_obstacle_distances.png", fig_obstacle_distances),
    ("fig07_sliding_variables.png", fig_sliding_variables),
    ("fig10_control_x.png", lambda s, r: fig_control(s, r, "x")),
    ("fig11_control_y.png", lambda s, r: fig_control(s, r, "y")),
    ("fig12_control_heading.png", lambda s, r: fig_control(s, r, "psi")),
    ("fig13_wheel_torques.png", fig_wheel_torques),
    ("fig14_velocities.png", fig_velocities),
    ("fig15_transformed_control_x.png", lambda s, r: fig_transformed_control(s, r, "x")),
    ("fig16_transformed_control_y.png", lambda s, r: fig_transformed_control(s, r, "y")),
    ("fig17_transformed_control_heading.png", lambda s, r: fig_transformed_control(s, r, "psi")),
)
SLIP_FIGURE = ("mujoco_wheel_slip.png", fig_wheel_slip)


def has_filter(result: RunResult) -> bool:
    """The result carries a safety filter's records (``filter_*``) and the controller's own τ."""
    return "filter_active" in result.arrays and "tau_nominal" in result.arrays


def fig_filter(scenario: Scenario, results: Results) -> tuple[Figure, np.ndarray]:
    """Nominal vs filtered command and when the filter acted: per vehicle ‖τ_xy‖ of the controller (dashed)
    and as applied (solid); below, the correction max_i ‖τ_i - τ_nom,i‖ at every filter call, calls where
    it acted shaded and infeasible calls (the fallback was applied) marked."""
    res = [r for r in _as_list(results) if has_filter(r)]
    fig = _new_figure((9.0, 6.0), hspace=0.35)
    axes = np.array(fig.subplots(2, 1, sharex=True))
    for j, r in enumerate(res):
        a = r.arrays
        for i in range(r.n_vehicles):
            axes[0].plot(a["t"], np.linalg.norm(a["tau_nominal"][:, i, :2], axis=-1), "--", lw=0.8,
                         color=vehicle_color(i))
            axes[0].plot(a["t"], np.linalg.norm(a["tau"][:, i, :2], axis=-1), "-", lw=1.0, color=vehicle_color(i),
                         label=f"ICV {i}" if j == 0 else None)
        ft, act = a["filter_t"], np.asarray(a["filter_active"], bool)
        axes[1].plot(ft, a["filter_correction"], lw=0.9, color=_result_color(j))
        if act.any():
            axes[1].fill_between(ft, 0, 1, where=act, transform=axes[1].get_xaxis_transform(), color="tab:orange",
                                 alpha=0.15, step="mid", label="filter acted" if j == 0 else None)
        bad = np.asarray(a["filter_infeasible"], bool)
        if bad.any():
            axes[1].plot(ft[bad], a["filter_correction"][bad], "x", ms=4, color="tab:red",
                         label="infeasible: fallback" if j == 0 else None)
    axes[0].set_ylabel("‖τ_xy‖ [N]  (dashed: nominal)")
    axes[1].set_ylabel("correction [N]")
    axes[1].set_xlabel("t [s]")
    for ax in axes:
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="upper right", fontsize=8)
    axes[0].set_title("safety filter: nominal vs applied command")
    return fig, axes


FILTER_FIGURE = ("filter_commands.png", fig_filter)


def clipped_legends(fig: Figure) -> list:
    """The legends of ``fig`` that stick out of the figure (after a draw), which a plain save would cut off."""
    box = fig.bbox
    legends = [*fig.legends, *(a for ax in fig.axes for a in [ax.get_legend(), *ax.artists] if isinstance(a, Legend))]
    out = []
    for leg in legends:
        e = leg.get_window_extent()  # the figure's own renderer (the save just drew it)
        if e.x0 < box.x0 - 0.5 or e.y0 < box.y0 - 0.5 or e.x1 > box.x1 + 0.5 or e.y1 > box.y1 + 0.5:
            out.append(leg)
    return out


def save_figure(fig: Figure, path: str | os.PathLike) -> Path:
    """Save ``fig`` as PNG at :data:`DPI` through a temporary file and a rename.  A legend that would be cut
    off (placed outside the axes without room for it) makes the figure save with a tight bounding box
    instead, so nothing drawn is ever lost."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    fig.savefig(tmp, dpi=DPI, format="png")
    if clipped_legends(fig):
        fig.savefig(tmp, dpi=DPI, format="png", bbox_inches="tight", pad_inches=0.1)
    os.replace(tmp, path)
    return path


def run_figures(folder: str | os.PathLike, scenario: Scenario, results: Results,
                only: Iterable[str] | None = None) -> list[Path]:
    """Write every per-run figure of ``results`` (one result, or several overlaid) into ``folder``;
    returns the paths written.  The slip figure is added when a result has MuJoCo slip arrays.
    ``only``: file names (from :data:`FIGURES`) to restrict the set to."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    results = _as_list(results)
    figures = list(FIGURES)
    if any(has_slip(r) for r in results):
        figures.append(SLIP_FIGURE)
    if any(has_filter(r) for r in results):
        figures.append(FILTER_FIGURE)
    if only is not None:
        wanted = set(only)
        unknown = wanted - {name for name, _ in (*FIGURES, SLIP_FIGURE, FILTER_FIGURE)}
        if unknown:
            raise ValueError(f"unknown figure(s) {sorted(unknown)}; known: {[n for n, _ in FIGURES]}")
        figures = [f for f in figures if f[0] in wanted]
    paths = []
    for name, build in figures:
        fig, _ = build(scenario, results)
        paths.append(save_figure(fig, folder / name))
        fig.clear()
    return paths
