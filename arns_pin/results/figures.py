"""Figures of a scenario's runs (PNG), the analogues of the paper's Fig. 6-8 and diagnostics.

Each ``fig_*`` function takes ``{run name: SimResult}`` and returns a
:class:`matplotlib.figure.Figure` (or ``None`` when it has nothing to show);
:func:`write_figures` saves them all. The figures are drawn with the object-oriented API on
an Agg canvas (no pyplot, no display, safe in worker threads), and a long log is drawn from
the samples that show at the figure's pixel resolution (:func:`envelope`: each pixel column's
first, smallest and largest sample, so its peaks stay).

- ``fig6_momentum.png``: ``|L_g|`` and its components [N m s] over time, and the relative drift
  ``|h - h_ref| / |h_ref|`` of the centroidal momentum (paper Fig. 6).
- ``fig7_attitude.png``: base angle [rad] and base rate [rad/s] of every planner run (planar:
  signed yaw and yaw rate; otherwise the angle ``|log3(R_c^T R)|`` since capture and ``|omega_B|``),
  joint angles [rad] and rates [rad/s] of the ARNS (VFF-RLS, RLS), oracle and free runs
  (paper Fig. 7a-f).
- ``fig8_tracking.png``: joint tracking error ``e = q - q_d`` [rad], one panel per joint, one line
  per controller run (runs named ``PLANNER+CONTROLLER``; every run if there is none) (Fig. 8).
- ``coupling_error.png``: relative error of the base-attitude map ``A = -H_w^-1 H_wphi`` and of
  ``[H_w H_wphi]`` against Pinocchio's truth, log scale, for the estimating runs.
- ``estimator.png``: forgetting factor ``lambda(k)`` and ``trace P`` of the estimating runs.
- ``ssade_convergence.png``: best fitness per generation, per joint ELM, with the SSADE stage
  (1: exploration, 2: balance, 3: exploitation), when a run's ``meta["optimizer"]`` exists.
- ``wheel_momentum.png``: each reaction wheel's ``J_s Ω / h_max`` [-] over time, one panel per
  wheel and one line per run, the limits ±1 dashed, and each run's time at the limit in the
  legend (:mod:`arns_pin.results.wheel_log`), for runs with wheels.
"""

from __future__ import annotations

import gc
import multiprocessing
import os
import re
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .. import registry
from ..sim.result import SimResult
from .metrics import base_attitude, relative_errors
from .wheel_log import momentum_fraction, time_at_limit, wheel_names

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "FIGURES",
    "draw_figure",
    "envelope",
    "execute_forked",
    "figure_cost",
    "fig6_momentum",
    "fig7_attitude",
    "fig8_tracking",
    "fig_coupling_error",
    "fig_estimator",
    "fig_ssade_convergence",
    "fig_wheel_momentum",
    "frozen_heap",
    "plain_power",
    "fit_layout",
    "save_figure",
    "write_figures",
]

#: Floor of the log-scale plots (a drift of exactly 0 would not show) [-].
LOG_FLOOR = 1e-18
#: Runs shown in the joint panels of Fig. 7, in this order (the paper's VFF-RLS and RLS first).
FIG7_PLANNERS = ("arns_vffrls", "arns_rls", "rns_oracle", "free")
DPI = 110


def envelope(t: np.ndarray, y: np.ndarray, columns: int) -> np.ndarray:
    """The samples of the curve ``y(t)`` that draw it at ``columns`` columns: indices into
    ``t`` (N,) [s] (ascending) and ``y`` (N,), sorted.

    ``[t[0], t[-1]]`` is cut into ``columns`` equal spans; of each span the first sample, the
    smallest and the largest finite ``y`` and, if any, a non-finite one (the curve's gap)
    are kept, and the last sample. Drawn with at least as many pixel columns as ``columns``,
    the curve shows the same: every column keeps its extremes (its peaks) and its gaps. A
    curve of at most ``4 * columns`` samples is kept whole."""
    n = t.size
    if n <= 4 * columns:
        return np.arange(n)
    span = float(t[-1] - t[0]) or 1.0
    column = np.minimum(((t - t[0]) * (columns / span)).astype(np.int64), columns - 1)
    starts = np.flatnonzero(np.diff(column, prepend=-1))
    counts = np.diff(np.append(starts, n))
    finite = np.isfinite(y)
    low, high = np.where(finite, y, np.inf), np.where(finite, y, -np.inf)
    kept = [starts, [n - 1]]
    for values, reduce in ((low, np.minimum), (high, np.maximum)):
        extreme = np.repeat(reduce.reduceat(values, starts), counts)
        hit = np.flatnonzero(values == extreme)  # the extreme of its span
        kept.append(hit[np.diff(column[hit], prepend=-1) != 0])  # its first sample there
    gaps = np.flatnonzero(~finite)
    kept.append(gaps[np.diff(column[gaps], prepend=-1) != 0])
    return np.unique(np.concatenate(kept))


def _curve(ax, t: np.ndarray, y: np.ndarray, plot: Callable | None = None, **style) -> None:
    """``(plot or ax.plot)(t, y, **style)``, of the samples that draw it at the figure's
    pixel resolution (:func:`envelope`, a column per pixel of the figure's width)."""
    keep = envelope(t, y, int(ax.figure.get_figwidth() * DPI))
    (plot or ax.plot)(t[keep], y[keep], **style)


def _new_figure(width: float, height: float) -> Figure:
    """An empty ``width`` x ``height`` [in] figure on an Agg canvas, without a layout engine
    (:func:`fit_layout` places its axes once, before it is saved)."""
    # matplotlib is imported where a figure is drawn, not with this module: the process that
    # runs the simulations and only hands the drawing to a forked one never loads it (~25 MB).
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=DPI)
    FigureCanvasAgg(fig)
    return fig


def _planner(name: str, result: SimResult) -> str:
    return str(result.meta.get("planner") or name.partition("+")[0].partition("@")[0])


def _is_estimating(name: str, result: SimResult) -> bool:
    return registry.estimates_coupling(_planner(name, result))


def joint_name(result: SimResult, j: int) -> str:
    """The URDF's name of arm joint ``j`` (``joint j+1`` for logs that do not carry names)."""
    names = result.meta.get("joint_names") or []
    return str(names[j]) if j < len(names) else f"joint {j + 1}"


def _joints(result: SimResult) -> np.ndarray:
    """Arm joint positions (N, n) [rad]: multi-turn, continuous joints unwrapped."""
    return result.joint_positions


def _is_planar(attitudes: dict[str, np.ndarray]) -> bool:
    """Every base rotation vector (N, 3) [rad] is about z (the paper's planar robot)."""
    for rot in attitudes.values():
        scale = max(float(np.abs(rot[:, 2]).max()), 1e-9)
        if float(np.abs(rot[:, :2]).max()) > 1e-6 * scale + 1e-12:
            return False
    return True


#: With more runs than this, a legend goes outside its axes, to the right.
LEGEND_INSIDE_MAX = 5


def _legend(ax, **kwargs) -> None:
    handles, _ = ax.get_legend_handles_labels()
    if not handles:
        return
    if len(handles) > LEGEND_INSIDE_MAX and "loc" not in kwargs:
        kwargs.update(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    ax.legend(fontsize="small", **kwargs)


def _colours(names) -> dict:
    """One distinct colour per run (``tab10``, or ``tab20`` beyond 10 runs)."""
    names = list(names)
    if len(names) <= 10:
        return {name: f"C{i}" for i, name in enumerate(names)}
    import matplotlib

    cmap = matplotlib.colormaps["tab20"]
    return {name: cmap(i % 20) for i, name in enumerate(names)}


def fig6_momentum(results: dict[str, SimResult]) -> Figure:
    """Total angular momentum ``|L_g|``, its components, and the momentum drift (paper Fig. 6)."""
    fig = _new_figure(9.0, 8.0)
    ax_norm, ax_comp, ax_drift = fig.subplots(3, 1, sharex=True)
    colours = _colours(results)
    styles = ("-", "--", ":")
    for name, r in results.items():
        L = r.momentum[:, 3:6]
        _curve(ax_norm, r.t, np.linalg.norm(L, axis=1), color=colours[name], label=name)
        for i in range(3):
            _curve(ax_comp, r.t, L[:, i], color=colours[name], ls=styles[i])
        ref = np.maximum(np.linalg.norm(r.momentum_ref, axis=1), 1e-12)
        drift = np.linalg.norm(r.momentum - r.momentum_ref, axis=1) / ref
        _curve(ax_drift, r.t, np.maximum(drift, LOG_FLOOR), ax_drift.semilogy,
               color=colours[name], label=name)
    for i, axis in enumerate("xyz"):  # one legend entry per component; colours as above
        ax_comp.plot([], [], color="k", ls=styles[i], label=f"$L_{axis}$")
    peak = max(float(np.linalg.norm(r.momentum[:, 3:6], axis=1).max()) for r in results.values())
    ax_norm.set_ylim(0.0, 1.15 * peak if peak > 0 else 1.0)
    ax_norm.ticklabel_format(axis="y", useOffset=False)
    ax_norm.set_ylabel(r"$|L_g|$ [N m s]")
    ax_norm.set_title("Total angular momentum about the system CoM (world axes)")
    ax_comp.set_ylabel(r"$L_g$ components [N m s]")
    ax_drift.set_ylabel(r"$|h - h_{ref}| / |h_{ref}|$ [-]")
    ax_drift.set_xlabel("time [s]")
    _legend(ax_norm)
    _legend(ax_comp, ncol=3, title="component (colour: run)")
    if len(results) <= LEGEND_INSIDE_MAX:  # otherwise the legend of the top panel serves
        _legend(ax_drift)
    for ax in (ax_norm, ax_comp, ax_drift):
        ax.grid(True, alpha=0.3)
    return fig


def _fig7_runs(results: dict[str, SimResult]) -> list[str]:
    chosen = []
    for planner in FIG7_PLANNERS:
        for name, r in results.items():
            if _planner(name, r) == planner and "+" not in name and name not in chosen:
                chosen.append(name)
                break
    return chosen or list(results)[:4]


def fig7_attitude(results: dict[str, SimResult]) -> Figure:
    """Base angle and rate, joint angles and rates of the planner runs (paper Fig. 7).

    Panels (a) and (b) show every planner run (runs without ``+CONTROLLER``; every run if there
    is none); the joint panels show ``arns_vffrls``, ``arns_rls``, ``rns_oracle`` and ``free``.
    """
    results = {name: r for name, r in results.items() if "+" not in name} or results
    attitudes = {name: base_attitude(r) for name, r in results.items()}
    planar = _is_planar(attitudes)
    joint_runs = _fig7_runs(results)
    ncols = max(2, len(joint_runs))
    fig = _new_figure(3.6 * ncols, 9.5)
    grid = fig.add_gridspec(3, 2 * ncols)
    ax_angle = fig.add_subplot(grid[0, :ncols])
    ax_rate = fig.add_subplot(grid[0, ncols:])
    colours = _colours(results)
    for name, r in results.items():
        rot = attitudes[name]
        omega = r.v[:, 3:6]
        if planar:
            angle, rate = rot[:, 2], omega[:, 2]
        else:
            angle, rate = np.linalg.norm(rot, axis=1), np.linalg.norm(omega, axis=1)
        _curve(ax_angle, r.t, angle, color=colours[name], label=name)
        _curve(ax_rate, r.t, rate, color=colours[name], label=name)
    ax_angle.set_title("(a) base angle" + (" (yaw)" if planar else " since capture"))
    ax_angle.set_ylabel(r"$\theta_0$ [rad]" if planar else r"$|\log_3(R_c^T R)|$ [rad]")
    ax_rate.set_title("(b) base angular velocity" + (" (z)" if planar else " (norm)"))
    ax_rate.set_ylabel(r"$\omega_{0}$ [rad/s]" if planar else r"$|\omega_B|$ [rad/s]")
    for ax in (ax_angle, ax_rate):
        ax.set_xlabel("time [s]")
        ax.grid(True, alpha=0.3)
    if len(results) > LEGEND_INSIDE_MAX:  # one legend, outside (b), for both panels
        _legend(ax_rate)
    else:
        _legend(ax_angle)
        _legend(ax_rate)
    letters = "cdefghijkl"
    for col, name in enumerate(joint_runs):
        r = results[name]
        span = slice(2 * col, 2 * col + 2)
        ax_q = fig.add_subplot(grid[1, span])
        ax_v = fig.add_subplot(grid[2, span])
        q, qdot = _joints(r), r.v[:, 6:]
        for j in range(r.n_joints):
            _curve(ax_q, r.t, q[:, j], color=f"C{j}", label=joint_name(r, j))
            _curve(ax_v, r.t, qdot[:, j], color=f"C{j}", label=joint_name(r, j))
        ax_q.set_title(f"({letters[2 * col]}) joint angles: {name}", fontsize="medium")
        ax_v.set_title(f"({letters[2 * col + 1]}) joint rates: {name}", fontsize="medium")
        ax_q.set_ylabel(r"$q$ [rad]")
        ax_v.set_ylabel(r"$\dot q$ [rad/s]")
        ax_v.set_xlabel("time [s]")
        for ax in (ax_q, ax_v):
            ax.grid(True, alpha=0.3)
            _legend(ax)
    return fig


def _controller_runs(results: dict[str, SimResult]) -> list[str]:
    with_controller = [name for name in results if "+" in name]
    return with_controller or list(results)


def fig8_tracking(results: dict[str, SimResult]) -> Figure:
    """Joint tracking error ``e = q - q_d`` per joint and controller run (paper Fig. 8)."""
    names = _controller_runs(results)
    n = max(results[name].n_joints for name in names)
    fig = _new_figure(9.0, 2.6 * n + 0.6)
    axes = np.atleast_1d(fig.subplots(n, 1, sharex=True))
    colours = _colours(names)
    for name in names:
        r = results[name]
        e = _joints(r) - r.q_d
        for j in range(r.n_joints):
            _curve(axes[j], r.t, e[:, j], color=colours[name], label=name)
    for j, ax in enumerate(axes):
        ax.set_title(f"({'abcdefghij'[j % 10]}) tracking error of "
                     f"{joint_name(next(iter(results.values())), j)}",
                     fontsize="medium")
        ax.set_ylabel(f"$e_{j + 1} = q_{j + 1} - q_{{d,{j + 1}}}$ [rad]")
        ax.grid(True, alpha=0.3)
        _legend(ax)
    axes[-1].set_xlabel("time [s]")
    return fig


def fig_coupling_error(results: dict[str, SimResult]) -> Figure | None:
    """Relative errors of the believed coupling against Pinocchio's truth, after capture.

    The estimating runs are drawn solid; the others (``free`` believes the nominal model) dashed
    in the attitude-map panel as a reference. ``None`` without an estimating run.
    """
    estimating = [name for name, r in results.items() if _is_estimating(name, r)]
    if not estimating:
        return None
    fig = _new_figure(9.0, 6.5)
    ax_map, ax_H = fig.subplots(2, 1, sharex=True)
    colours = _colours(results)
    for name, r in results.items():
        map_error, H_error = relative_errors(r)
        t = r.t[r.after_capture]
        solid = name in estimating
        finite = np.isfinite(map_error)
        if solid or (np.any(finite) and np.nanmax(map_error) > 0.0):
            _curve(ax_map, t, np.maximum(map_error, LOG_FLOOR), ax_map.semilogy,
                   color=colours[name], ls="-" if solid else "--",
                   label=name if solid else f"{name} (ref.)")
        if solid:
            _curve(ax_H, t, np.maximum(H_error, LOG_FLOOR), ax_H.semilogy,
                   color=colours[name], label=name)
    ax_map.set_title(r"Attitude map $A = -H_w^{-1} H_{w\phi}$ believed by the planner")
    ax_map.set_ylabel(r"$|\hat A - A|_F / |A|_F$ [-]")
    ax_H.set_title(r"Estimated coupling $[\hat H_w\ \hat H_{w\phi}]$")
    ax_H.set_ylabel(r"$|\hat H - H|_F / |H|_F$ [-]")
    ax_H.set_xlabel("time [s]")
    for ax in (ax_map, ax_H):
        ax.grid(True, alpha=0.3)
        _legend(ax)
    return fig


def fig_estimator(results: dict[str, SimResult]) -> Figure | None:
    """Forgetting factor ``lambda(k)`` (Eq. 26) and ``trace P`` of the estimating runs."""
    estimating = [
        name for name, r in results.items()
        if _is_estimating(name, r) and np.any(np.isfinite(r.forgetting_factor))
    ]
    if not estimating:
        return None
    fig = _new_figure(9.0, 6.5)
    ax_lam, ax_P = fig.subplots(2, 1, sharex=True)
    colours = _colours(results)
    for name in estimating:
        r = results[name]
        keep = np.isfinite(r.forgetting_factor) & np.isfinite(r.trace_P)
        t, lam, trace = r.t[keep], r.forgetting_factor[keep], r.trace_P[keep]
        _curve(ax_lam, t, lam, color=colours[name], label=name)
        positive = bool(np.all(trace > 0.0))
        _curve(ax_P, t, trace, ax_P.semilogy if positive else ax_P.plot,
               color=colours[name], label=name)
    ax_lam.set_title(r"Forgetting factor $\lambda(k)$")
    ax_lam.set_ylabel(r"$\lambda$ [-]")
    ax_P.set_title(r"Covariance trace $\mathrm{tr}\,P(k)$")
    ax_P.set_ylabel(r"$\mathrm{tr}\,P$ [-] (scaled regressor units)")
    ax_P.set_xlabel("time [s]")
    for ax in (ax_lam, ax_P):
        ax.grid(True, alpha=0.3)
        _legend(ax)
    return fig


STAGE_COLOURS = {1: "#6baed6", 2: "#fdae6b", 3: "#74c476"}
STAGE_NAMES = {1: "stage 1 (explore)", 2: "stage 2 (balance)", 3: "stage 3 (exploit)"}


def _stage_segments(gens: np.ndarray, stages: np.ndarray) -> list[tuple[int, float, float]]:
    """``(stage, first generation - 0.5, width)`` of each run of equal consecutive stages."""
    segments = []
    start = 0
    for k in range(1, stages.size + 1):
        if k == stages.size or stages[k] != stages[start]:
            segments.append((int(stages[start]), gens[start] - 0.5,
                             float(gens[k - 1] - gens[start] + 1)))
            start = k
    return segments


def fig_ssade_convergence(results: dict[str, SimResult]) -> Figure | None:
    """Best fitness per generation per joint ELM, with the SSADE stage; ``None`` without data.

    The fitness is the validation RMS of the joint's ELM [rad/s^2]
    (:func:`arns_pin.control.elm.elm_population_fitness`). Under each joint's fitness panel a
    strip shows, for every run that records stages (SSADE), the stage of each generation
    (Eq. 38: 1 explore, 2 balance, 3 exploit) as colour.
    """
    runs = {
        name: r.meta["optimizer"] for name, r in results.items()
        if isinstance(r.meta.get("optimizer"), dict) and r.meta["optimizer"].get("joints")
    }
    if not runs:
        return None
    n = max(len(opt["joints"]) for opt in runs.values())
    staged = [name for name, opt in runs.items() if any(_has_stages(j) for j in opt["joints"])]
    strip = 0.35 * max(len(staged), 1)
    fig = _new_figure(9.0, (2.4 + strip) * n + 0.8)
    ratios = [h for _ in range(n) for h in (2.4, strip)] if staged else [1.0] * n
    grid = fig.add_gridspec(len(ratios), 1, height_ratios=ratios)
    colours = _colours(runs)
    for j in range(n):
        ax = fig.add_subplot(grid[2 * j if staged else j])
        ax_stage = fig.add_subplot(grid[2 * j + 1], sharex=ax) if staged else None
        _plot_joint_convergence(ax, ax_stage, runs, staged, colours, j)
        ax.set_title(f"joint {j + 1} ELM: best fitness per generation", fontsize="medium")
        ax.set_ylabel("best fitness\n(validation RMS) [rad/s$^2$]", fontsize="small")
        ax.grid(True, alpha=0.3)
        _legend(ax, loc="upper right")
        if ax_stage is None:
            ax.set_xlabel("generation [-]")
            continue
        _label_stage_strip(ax, ax_stage, staged, with_legend=j == 0)
    return fig


def _has_stages(joint: dict) -> bool:
    """Whether a joint's optimizer history records SSADE stages (PSO and DE record stage 0)."""
    return any(int(x) in STAGE_NAMES for x in joint.get("stage_history", []))


def _plot_joint_convergence(ax, ax_stage, runs: dict, staged: list[str], colours: dict,
                            j: int) -> None:
    """Joint ``j``'s best-fitness curve of every run on ``ax``, its SSADE stages on ``ax_stage``."""
    log = True
    for name, opt in runs.items():
        joints = opt["joints"]
        if j >= len(joints):
            continue
        best = np.asarray(joints[j].get("best_history", []), dtype=float)
        stages = np.asarray(joints[j].get("stage_history", []), dtype=float)
        if best.size == 0:
            continue
        log &= bool(np.all(best > 0.0))
        ax.plot(np.arange(best.size), best, color=colours[name], lw=1.6,
                label=f"{name} ({opt.get('method', '?')})")
        if name in staged and ax_stage is not None and stages.size:
            # best_history starts with the initial population (generation 0), stage_history
            # with the first generation: stage_history[i] is the stage of generation i + 1.
            gens = np.arange(stages.size) + (1 if stages.size == best.size - 1 else 0)
            row = staged.index(name)
            for stage, left, width in _stage_segments(gens, stages):
                ax_stage.broken_barh([(left, width)], (row - 0.4, 0.8),
                                     color=STAGE_COLOURS.get(stage, "#bbbbbb"))
    if log:
        ax.set_yscale("log")


def _label_stage_strip(ax, ax_stage, staged: list[str], *, with_legend: bool) -> None:
    ax.tick_params(labelbottom=False)
    ax_stage.set_yticks(range(len(staged)), [f"{name} stage [-]" for name in staged],
                        fontsize="x-small")
    ax_stage.set_ylim(len(staged) - 0.5, -0.5)
    ax_stage.set_xlabel("generation [-]")
    if with_legend:
        for stage, label in STAGE_NAMES.items():
            ax_stage.bar(0, 0, color=STAGE_COLOURS[stage], label=label)
        ax_stage.legend(fontsize="x-small", ncol=3, loc="lower right",
                        bbox_to_anchor=(1.0, 1.0), frameon=False)


def _limit_label(name: str, seconds: float, result: SimResult, j: int) -> str:
    """``RUN T s at the limit``, with the loop's own count (every plant step,
    ``meta["wheels"]["time_at_limit_s"]``) where it differs from the log's by a log step."""
    label = f"{name} {seconds:.2f} s at the limit"
    loop = (result.meta.get("wheels") or {}).get("time_at_limit_s") or []
    step = float(np.max(np.diff(result.t), initial=0.0))
    if j < len(loop) and abs(float(loop[j]) - seconds) > step + 1e-9:
        label += f" (loop's count {float(loop[j]):.2f} s)"
    return label


#: Below this peak ``|J_s Ω| / h_max`` of every run the wheel figure's y axis is symmetric-log,
#: so that a spin-up far from the limits shows beside them.
WHEEL_SYMLOG_BELOW = 0.1


def _wheel_axis_scale(ax, peak: float) -> str:
    """Linear within ±1.15, or symmetric-log (linear within a tenth of ``peak``) when ``peak``
    < :data:`WHEEL_SYMLOG_BELOW`; the title's note on the scale."""
    ax.set_ylim(-1.15, 1.15)
    if not peak < WHEEL_SYMLOG_BELOW:
        return ""
    linear = 10.0 ** np.floor(np.log10(max(peak, 1e-12)) - 1.0)
    ax.set_yscale("symlog", linthresh=linear)
    ax.set_ylim(-1.5, 1.5)
    return f" (symmetric log scale, linear within ±{linear:.0e})"


def fig_wheel_momentum(results: dict[str, SimResult]) -> Figure | None:
    """Each wheel's momentum fraction ``J_s Ω / h_max`` [-] per run, the limits ±1, and the
    peak and the time at the limit by the log (:func:`~.wheel_log.time_at_limit`) in the
    legend; ``None`` without wheels.
    """
    fractions = {name: momentum_fraction(r) for name, r in results.items()}
    fractions = {name: f for name, f in fractions.items() if f is not None}
    if not fractions:
        return None
    k = max(f.shape[1] for f in fractions.values())
    fig = _new_figure(9.0, 2.4 * k + 0.8)
    axes = np.atleast_1d(fig.subplots(k, 1, sharex=True))
    colours = _colours(results)
    for name, fraction in fractions.items():
        r = results[name]
        at_limit_s = time_at_limit(r.t, fraction)
        peaks = np.abs(fraction).max(axis=0, initial=0.0)
        for j in range(fraction.shape[1]):
            label = _limit_label(f"{name}: peak {peaks[j]:.3g},", float(at_limit_s[j]), r, j)
            _curve(axes[j], r.t, fraction[:, j], color=colours[name], gid=name, label=label)
    names = max((wheel_names(results[n]) for n in fractions), key=len)
    peak = max(float(np.abs(f).max(initial=0.0)) for f in fractions.values())
    for j, ax in enumerate(axes):
        for bound in (1.0, -1.0):
            ax.axhline(bound, color="k", ls="--", lw=0.9, gid="limit")
        scale = _wheel_axis_scale(ax, peak)
        ax.set_title(f"({'abcdefghij'[j % 10]}) reaction wheel {names[j]}{scale}",
                     fontsize="medium")
        ax.set_ylabel(r"$J_s \Omega / h_{max}$ [-]")
        ax.grid(True, alpha=0.3)
        _legend(ax, loc="lower left")
    axes[-1].set_xlabel("time [s]")
    return fig


#: File name -> figure function, in the order written.
FIGURES: dict[str, Callable[[dict[str, SimResult]], Figure | None]] = {
    "fig6_momentum.png": fig6_momentum,
    "fig7_attitude.png": fig7_attitude,
    "fig8_tracking.png": fig8_tracking,
    "coupling_error.png": fig_coupling_error,
    "estimator.png": fig_estimator,
    "ssade_convergence.png": fig_ssade_convergence,
    "wheel_momentum.png": fig_wheel_momentum,
}


#: Relative drawing cost of each figure (measured: Fig. 7's ten panels take the longest), so a
#: pool draws the longest first.
_DRAW_COST = {"fig7_attitude.png": 2.2, "ssade_convergence.png": 1.3}


def figure_cost(filename: str) -> float:
    """A figure's expected drawing cost, relative (:data:`_DRAW_COST`; 1 if not listed)."""
    return _DRAW_COST.get(filename, 1.0)


def draw_figure(filename: str, results: dict[str, SimResult], out: Path) -> Path | None:
    """Draw one figure of :data:`FIGURES` into ``out`` (which exists); ``None`` without data."""
    return _draw(filename, results, out)


def _draw(filename: str, results: dict[str, SimResult], out: Path) -> Path | None:
    fig = FIGURES[filename](results)
    if fig is None:
        return None
    path = out / filename
    save_figure(fig, path)
    return path


#: Space kept between an axes' decorations and the figure's edge or the next axes [in].
LAYOUT_PAD = 4.0 / 72.0
#: zlib level of the PNGs: 3 encodes in ~0.6 of the time of matplotlib's 6 (paper_planar's
#: figures), the files ~4 % larger (1: no faster, ~8 % larger).
PNG_COMPRESS_LEVEL = 3


def _decorations(ax, renderer):
    """``(box, extent, beside)``: the axes' box, the box of it and its decorations [px], and
    the right edge of a legend beside it (outside, to the right; ``-inf`` if none) [px]; the
    ticks and the title then kept as measured (:func:`_freeze_ticks`, :func:`_pin_title`).

    A legend beside the axes widens the right margin only: it may hang lower than its axes
    (13 runs), and counted in the gap below it would shrink every row to make room."""
    from matplotlib.transforms import Bbox

    legend = ax.get_legend()
    if legend is None or not legend.get_in_layout():
        legend = None
    beside, bbox = -np.inf, None
    if legend is not None:
        # Measured once: the tight box below would place it again (for ``loc="best"`` a search
        # over the axes' lines), so it is left out there and its box joined here, as the
        # tight box joins it (a union: the order does not matter).
        bbox = legend.get_window_extent(renderer)
        if bbox.x0 >= ax.bbox.x1:
            beside = bbox.x1
        legend.set_in_layout(False)
    try:
        tight = ax.get_tightbbox(renderer, for_layout_only=True)
    finally:
        if legend is not None:
            legend.set_in_layout(True)
        _freeze_ticks(ax)
        _pin_title(ax)
    if beside == -np.inf and bbox is not None and bbox._is_finite() and (
            bbox.width != 0 or bbox.height != 0):
        tight = Bbox.union([tight, bbox])
    return ax.bbox, tight, beside


def _pin_title(ax) -> None:
    """Keep the title where it stands: at each draw matplotlib places it anew, above the y
    axis' offset text if that is in the way (so an axis with offset text keeps that)."""
    if ax.get_title() and not ax.yaxis.get_offset_text().get_text():
        ax.set_title(ax.get_title(), y=1.0, fontsize=ax.title.get_fontsize())


def _freeze_ticks(ax) -> None:
    """Keep the ticks the axes have now: their labels were measured, and a locator picks
    ticks by the axis' length (``nbins="auto"``), which the layout then changes."""
    from matplotlib.ticker import FixedLocator

    for axis in (ax.xaxis, ax.yaxis):
        axis.set_major_locator(FixedLocator(axis.get_majorticklocs()))
        axis.set_minor_locator(FixedLocator(axis.get_minorticklocs()))


@contextmanager
def _ticks_kept(fig: Figure) -> Iterator[None]:
    """Each axis of ``fig`` updates its ticks once while inside, and then hands out that list.

    A measurement asks an axis for its ticks ~9 times (its own box, each of its two spines'
    boxes, the label alignment of it and of its siblings), and each time matplotlib locates
    the ticks and formats their labels anew (``Axis._update_ticks``), though nothing they
    depend on (limits, size, locator, formatter) changes until the layout moves the axes.
    Without that private method (another matplotlib) it measures as before."""
    kept = []
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            update = getattr(type(axis), "_update_ticks", None)
            if update is None or "_update_ticks" in vars(axis):
                continue
            axis._update_ticks = _once(update.__get__(axis))
            kept.append(axis)
    try:
        yield
    finally:
        for axis in kept:
            del axis._update_ticks


def _once(update: Callable[[], list]) -> Callable[[], list]:
    """``update`` called the first time, its list (a copy) returned every time."""
    ticks: list[list] = []

    def once() -> list:
        if not ticks:
            ticks.append(update())
        return list(ticks[0])

    return once


def _overhangs(fig: Figure) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """How far the decorations of the axes (tick labels, labels, title, legend) reach past the
    axes boxes [in], per grid edge: ``(left of column c, right of column c, above row r,
    below row r)``, the largest over the axes on that edge."""
    grid = fig.axes[0].get_subplotspec().get_gridspec()
    nrows, ncols = grid.get_geometry()
    left, right = np.zeros(ncols), np.zeros(ncols)
    top, bottom = np.zeros(nrows), np.zeros(nrows)
    renderer = fig.canvas.get_renderer()
    with _ticks_kept(fig):
        boxes = [_decorations(ax, renderer) for ax in fig.axes]
    for ax, (box, tight, beside) in zip(fig.axes, boxes):
        rows, cols = ax.get_subplotspec().rowspan, ax.get_subplotspec().colspan
        left[cols.start] = max(left[cols.start], box.x0 - tight.x0)
        right[cols.stop - 1] = max(right[cols.stop - 1], tight.x1 - box.x1, beside - box.x1)
        top[rows.start] = max(top[rows.start], tight.y1 - box.y1)
        bottom[rows.stop - 1] = max(bottom[rows.stop - 1], box.y0 - tight.y0)
    return tuple(np.maximum(x, 0.0) / fig.dpi for x in (left, right, top, bottom))


def _edges(size: float, ratios, before: np.ndarray, after: np.ndarray) -> np.ndarray:
    """The ``(start, end)`` [in] of each cell along one side of ``size`` [in]: the margins and
    the gap between neighbours as wide as the decorations there reach (``before`` and ``after``
    each cell, [in]) plus :data:`LAYOUT_PAD`, the rest shared by ``ratios``."""
    n = before.size
    ratios = np.ones(n) if ratios is None else np.asarray(ratios, dtype=float)
    gaps = np.concatenate([[before[0]], after[:-1] + before[1:], [after[-1]]]) + LAYOUT_PAD
    cells = max(size - gaps.sum(), 0.1 * size) * ratios / ratios.sum()
    starts = np.cumsum(gaps[:-1]) + np.concatenate([[0.0], np.cumsum(cells[:-1])])
    return np.stack([starts, starts + cells], axis=1)


def fit_layout(fig: Figure) -> None:
    """Place the axes of ``fig`` (one grid) so that their decorations fit, in one measurement.

    The decorations of every axes are measured once where the axes stand, and each margin of
    the figure and each gap between rows or columns of the grid is made as wide as the
    largest overhang there plus :data:`LAYOUT_PAD` (the grid's height and width ratios kept).
    matplotlib's constrained layout measures them twice and solves for the gaps: ~1/4 of
    paper_planar's figure time, this ~1/6. A moved axes keeps its decorations: its ticks are
    kept as measured, and a legend beside it moves with its edge."""
    if not fig.axes:
        return
    left, right, top, bottom = _overhangs(fig)
    grid = fig.axes[0].get_subplotspec().get_gridspec()
    width, height = fig.get_size_inches()
    columns = _edges(width, grid.get_width_ratios(), left, right)
    rows = _edges(height, grid.get_height_ratios(), top, bottom)  # from the top
    for ax in fig.axes:
        spec = ax.get_subplotspec()
        x0, x1 = columns[spec.colspan.start, 0], columns[spec.colspan.stop - 1, 1]
        y_top, y_bottom = rows[spec.rowspan.start, 0], rows[spec.rowspan.stop - 1, 1]
        ax.set_position([x0 / width, 1.0 - y_bottom / height, (x1 - x0) / width,
                         (y_bottom - y_top) / height])


_SUPERSCRIPT = str.maketrans("0123456789-", "\u2070\u00b9\u00b2\u00b3\u2074\u2075\u2076\u2077"
                             "\u2078\u2079\u207b")
#: A log axis' tick label as matplotlib writes it: ``$\mathdefault{10^{-5}}$``,
#: ``$\mathdefault{2\times10^{-1}}$`` (sign, coefficient, exponent).
_POWER_LABEL = re.compile(r"\$\\mathdefault\{(-?)(?:([0-9.]+)\\times)?10\^\{(-?[0-9]+)\}\}\$")


def plain_power(label: str) -> str:
    r"""A log-axis tick label ``$\mathdefault{2\times10^{-1}}$`` as plain text, ``2×10⁻¹``
    (superscript digits); any other label as it is.

    Each distinct TeX label costs matplotlib's mathtext parser ~10 ms in every drawing
    process (~25 on paper_planar's log axes); the plain text draws the same power of ten."""
    match = _POWER_LABEL.fullmatch(label)
    if match is None:
        return label
    sign, coefficient, exponent = match.groups()
    return (("\u2212" if sign else "") + (f"{coefficient}\u00d7" if coefficient else "")
            + "10" + exponent.translate(_SUPERSCRIPT))


_PLAIN_POWERS: list[type] = []


def _plain_powers_class() -> type:
    """A tick formatter that writes what another writes, through :func:`plain_power`."""
    if not _PLAIN_POWERS:
        from matplotlib.ticker import Formatter

        class PlainPowers(Formatter):
            def __init__(self, inner) -> None:
                self.inner = inner

            def set_axis(self, axis) -> None:
                super().set_axis(axis)
                self.inner.set_axis(axis)

            def set_locs(self, locs) -> None:
                self.inner.set_locs(locs)

            def __call__(self, x, pos=None) -> str:
                return plain_power(self.inner(x, pos))

            def format_ticks(self, values) -> list[str]:
                return [plain_power(label) for label in self.inner.format_ticks(values)]

            def format_data(self, value) -> str:
                return self.inner.format_data(value)

        _PLAIN_POWERS.append(PlainPowers)
    return _PLAIN_POWERS[0]


def _plain_log_labels(fig: Figure) -> None:
    """The tick labels of every log and symmetric-log axis of ``fig`` as :func:`plain_power`."""
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            if axis.get_scale() not in ("log", "symlog"):
                continue
            plain = _plain_powers_class()
            axis.set_major_formatter(plain(axis.get_major_formatter()))
            axis.set_minor_formatter(plain(axis.get_minor_formatter()))


def save_figure(fig: Figure, path: Path) -> None:
    """Lay ``fig`` out (:func:`fit_layout`; log axes labelled :func:`plain_power`) and save it
    as PNG at :data:`DPI`, drawn once."""
    _plain_log_labels(fig)
    with _ticks_kept(fig):  # the draw's ticks are the measured ones (frozen by the layout)
        fit_layout(fig)
        fig.savefig(path, dpi=DPI, pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL})


@contextmanager
def frozen_heap() -> Iterator[None]:
    """The objects of this process kept out of its cyclic garbage collections while inside
    (``gc.freeze``), and so out of those of the processes it forks meanwhile, for good.

    A process forked to draw inherits the whole heap (matplotlib, meshcat, Bokeh, the logs:
    ~2 x 10^5 objects), and each of its full collections walked it: ~1.2 of the ~7 CPU s that
    paper_planar's figures and panels take. Here they still collect what they allocate."""
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


#: The logs a forked drawing process reads (set before the fork: never pickled, never copied).
_SHARED: dict[str, object] = {}


def _draw_shared(filename: str) -> Path | None:
    return _draw(filename, _SHARED["results"], _SHARED["out"])  # type: ignore[arg-type]


def write_figures(results: dict[str, SimResult], out_dir: str | os.PathLike,
                  jobs: int = 1) -> list[Path]:
    """Draw every figure of :data:`FIGURES` that has data and save it as PNG in ``out_dir``.

    Args:
        results: Run name -> its log, in the order the legends list them.
        out_dir: Folder, created if missing.
        jobs: Processes drawing at once (forked from this one, which holds the logs: they
            are shared, not sent; 1, or a platform without ``fork``: here, one by one).

    Returns:
        The files written, in :data:`FIGURES` order (a figure without data, e.g.
        ``ssade_convergence.png`` for PD runs, is not written).
    """
    if not results:
        return []
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if "fork" in multiprocessing.get_all_start_methods():
        drawn = _draw_forked(results, out, max(1, jobs))
    else:
        drawn = {name: _draw(name, results, out) for name in FIGURES}
    return [drawn[name] for name in FIGURES if drawn[name] is not None]


def execute_forked(tasks: list, work: Callable, jobs: int, shared: dict, **values) -> dict:
    """:func:`arns_pin.schedule.execute` of ``tasks`` on ``jobs`` processes forked from this
    one, which read ``values`` (the logs) from the module dict ``shared``, filled before the
    fork (shared, not sent) and emptied after; the heap frozen meanwhile (:func:`frozen_heap`).
    Returns each task's :class:`~arns_pin.schedule.Done` by its key."""
    from ..schedule import execute

    done: dict = {}
    shared.update(values)
    try:
        with frozen_heap():  # the workers' collections skip the heap they inherit
            execute(tasks, work, jobs, lambda d: done.__setitem__(d.task.key, d),
                    context=multiprocessing.get_context("fork"), in_workers=True)
    finally:
        shared.clear()
    return done


def _draw_forked(results: dict[str, SimResult], out: Path, jobs: int) -> dict[str, Path | None]:
    from ..schedule import Task

    tasks = [Task(name, _DRAW_COST.get(name, 1.0), payload=name) for name in FIGURES]
    done = execute_forked(tasks, _draw_shared, jobs, _SHARED, results=results, out=out)
    # A figure that failed in a worker is drawn again here, so its error is raised as it is.
    return {name: d.value if d.error is None else _draw(name, results, out)
            for name, d in done.items()}
