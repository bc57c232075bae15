"""Plots: particle snapshots, front and column height vs experiment.

matplotlib with the non-interactive Agg backend when no display is available; every
function writes a PNG and returns the path.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from . import validation
from .state import SEDIMENT, WALL


def _plt():
    import matplotlib
    if matplotlib.get_backend().lower() not in ("agg",) and not _interactive():
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _interactive():
    import os
    return bool(os.environ.get("DISPLAY")) or "ipykernel" in __import__("sys").modules


def snapshot_grid(frames: dict, times, path, *, field="pressure", geometry=None, title=None):
    """A grid of particle snapshots at the frames nearest to ``times`` (s), coloured by
    ``field`` ('pressure' Pa, 'speed' m/s or 'phase'); walls grey."""
    plt = _plt()
    t = np.asarray(frames["t"])
    kind = np.asarray(frames["kind"])
    picks = [int(np.argmin(np.abs(t - ti))) for ti in times if ti <= t[-1] + 1e-9]
    ncol = min(3, len(picks))
    nrow = int(np.ceil(len(picks) / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 3.3 * nrow), squeeze=False,
                             constrained_layout=True)
    moving = kind != WALL
    if field == "pressure":
        vmax = max(1.0, float(np.percentile(np.asarray(frames["pressure"])[:, moving], 98.0)))
    for ax, k in zip(axes.ravel(), picks):
        pos = np.asarray(frames["position"][k])
        ax.scatter(pos[~moving, 0], pos[~moving, 1], s=2, c="0.6", marker="s", linewidths=0)
        if field == "phase":
            colors = np.where(kind[moving] == SEDIMENT, "#a0522d", "#1f77b4")
            ax.scatter(pos[moving, 0], pos[moving, 1], s=3, c=colors, linewidths=0)
        else:
            if field == "speed":
                value = np.linalg.norm(np.asarray(frames["velocity"][k])[moving], axis=1)
                sc = ax.scatter(pos[moving, 0], pos[moving, 1], s=3, c=value, cmap="viridis",
                                vmin=0, linewidths=0)
                label = "speed [m/s]"
            else:
                value = np.asarray(frames["pressure"][k])[moving]
                sc = ax.scatter(pos[moving, 0], pos[moving, 1], s=3, c=value, cmap="coolwarm",
                                vmin=-0.2 * vmax, vmax=vmax, linewidths=0)
                label = "pressure [Pa]"
            fig.colorbar(sc, ax=ax, shrink=0.8, label=label)
        ax.set_title(f"t = {t[k]:.2f} s")
        ax.set_aspect("equal")
        if geometry is not None:
            ax.set_xlim(-3 * geometry.dx, geometry.tank_width + 3 * geometry.dx)
            top = max(2.0 * geometry.column_height, float(pos[moving, 1].max()) + 0.02)
            ax.set_ylim(-3 * geometry.dx, min(top, geometry.wall_height + 3 * geometry.dx))
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
    for ax in axes.ravel()[len(picks):]:
        ax.axis("off")
    if title:
        fig.suptitle(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def front_vs_experiment(series_or_curves, a, path, *, gravity=9.81, labels=None,
                        datasets=("martin_moyce_table2", "martin_moyce_fig3", "koshizuka_oka_front"),
                        time_shift=0.0):
    """Front Z = x/a against T = t sqrt(2 g/a): simulations (list of (t, x_front) or one)
    and the bundled experimental data on the same axes."""
    plt = _plt()
    curves = series_or_curves if isinstance(series_or_curves, list) else [series_or_curves]
    labels = labels or ["jsph"] * len(curves)
    fig, ax = plt.subplots(figsize=(6, 4.2), constrained_layout=True)
    T_max = 0.0
    for (t, x), label in zip(curves, labels):
        T, Z = validation.dimensionless_front(t, x, a, gravity)
        ax.plot(T + time_shift, Z, lw=1.6, label=label)
        T_max = max(T_max, float(np.max(T)))
    markers = iter("osd^v")
    for name in datasets:
        T_e, Z_e = validation.load(name)
        keep = T_e <= T_max + 0.5
        ax.plot(T_e[keep], Z_e[keep], next(markers), ms=5, mfc="none",
                label=validation.DATASETS[name].label)
    return _save_curve_plot(plt, fig, ax, r"$T = t\sqrt{2g/a}$", r"$Z = x_{front}/a$", path)


def height_vs_experiment(t, h_column, a, path, *, gravity=9.81, label="jsph"):
    """Residual column height H = h/(2a) against tau = t sqrt(g/a), with Martin & Moyce Table 6."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 4.2), constrained_layout=True)
    tau, H = validation.dimensionless_height(t, h_column, a, gravity)
    ax.plot(tau, H, lw=1.6, label=label)
    tau_e, H_e = validation.load("martin_moyce_table6")
    ax.plot(tau_e, H_e, "o", mfc="none", label=validation.DATASETS["martin_moyce_table6"].label)
    return _save_curve_plot(plt, fig, ax, r"$\tau = t\sqrt{g/a}$", r"$H = h/(2a)$", path)


def _save_curve_plot(plt, fig, ax, xlabel, ylabel, path):
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def time_series(series: dict, keys, path, *, title=None):
    """Per-step diagnostics against time, one panel per key."""
    plt = _plt()
    fig, axes = plt.subplots(len(keys), 1, figsize=(6.5, 1.8 * len(keys)), sharex=True,
                             constrained_layout=True, squeeze=False)
    for ax, key in zip(axes[:, 0], keys):
        ax.plot(series["time"], series[key], lw=1)
        ax.set_ylabel(key.replace("_", " "), fontsize=8)
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("t [s]")
    if title:
        fig.suptitle(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def validation_figure(t, x_front, h_column, a, path, *, gravity=9.81, time_shift=0.0):
    """Front (raw, and moved by ``time_shift``: the shift that aligns it at the experiment's
    time origin, :func:`jsph.validation.aligned_front_error`) and residual column height of
    a dam-break run against the bundled experiments, two panels on the same axes as the data."""
    plt = _plt()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2), constrained_layout=True)
    T, Z = validation.dimensionless_front(t, x_front, a, gravity)
    ax1.plot(T, Z, lw=1.6, label="jsph (raw)")
    if time_shift and np.isfinite(time_shift):
        ax1.plot(T + time_shift, Z, "--", lw=1.2,
                 label=f"jsph aligned at Z = {validation.ORIGIN_Z:g} (T {time_shift:+.3f})")
    for name, marker in zip(("martin_moyce_table2", "martin_moyce_fig3", "koshizuka_oka_front"), "osd"):
        T_e, Z_e = validation.load(name)
        keep = T_e <= T.max() + 0.5
        ax1.plot(T_e[keep], Z_e[keep], marker, ms=5, mfc="none", label=validation.DATASETS[name].label)
    ax1.set(xlabel=r"$T = t\sqrt{2g/a}$", ylabel=r"$Z = x_{front}/a$")
    tau, H = validation.dimensionless_height(t, h_column, a, gravity)
    ax2.plot(tau, H, lw=1.6, label="jsph")
    tau_e, H_e = validation.load("martin_moyce_table6")
    keep = tau_e <= tau.max() + 0.5
    ax2.plot(tau_e[keep], H_e[keep], "o", ms=5, mfc="none", label=validation.DATASETS["martin_moyce_table6"].label)
    ax2.set(xlabel=r"$\tau = t\sqrt{g/a}$", ylabel=r"$H = h/(2a)$")
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=8)
    return _save_curve_plot(plt, fig, ax1, r"$T = t\sqrt{2g/a}$", r"$Z = x_{front}/a$", path)


def hydrostatic_figure(frames, rest_density, n_moving, dx, gravity, path):
    """Final pressure of a tank at rest against the exact layered hydrostatic profile."""
    plt = _plt()
    pos0 = np.asarray(frames["position"])[0, :n_moving]
    p = np.asarray(frames["pressure"])[-1, :n_moving]
    exact = validation.hydrostatic_pressure_exact(pos0, np.asarray(rest_density)[:n_moving], dx, gravity)
    fig, ax = plt.subplots(figsize=(5, 4.2), constrained_layout=True)
    ax.plot(p, pos0[:, 1], ".", ms=2, label=f"jsph, t = {float(frames['t'][-1]):.2f} s")
    order = np.argsort(pos0[:, 1])
    ax.plot(exact[order], pos0[order, 1], "-", lw=1, color="k", label="exact")
    return _save_curve_plot(plt, fig, ax, "pressure (Pa)", "y (m)", path)


def curves(xy, labels, xlabel, ylabel, path):
    """Labelled line plot of several ``(x, y)`` curves."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 4.2), constrained_layout=True)
    for (x, y), label in zip(xy, labels):
        ax.plot(x, y, lw=1.4, label=label)
    return _save_curve_plot(plt, fig, ax, xlabel, ylabel, path)


def sweep_fronts(members, path, *, title=None):
    """The front (solid) and sediment front (dashed, where present) of every member of a
    sweep against time; ``members`` as in ``sweep.json`` (``params``, ``front``, ...)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 4.2), constrained_layout=True)
    for k, m in enumerate(members):
        label = ", ".join(f"{name} = {value:g}" for name, value in m["params"].items())
        if not m["stable"]:
            label += " (fault)"
        color = f"C{k % 10}"
        if m["front"]:
            t, x = np.asarray(m["front"]).T
            ax.plot(t, x, lw=1.3, color=color, label=label)
        if m.get("sediment_front"):
            t, x = np.asarray(m["sediment_front"]).T
            ax.plot(t, x, lw=1.0, ls="--", color=color)
    if title:
        ax.set_title(title + ("; dashed: sediment front" if any(
            m.get("sediment_front") for m in members) else ""), fontsize=9)
    return _save_curve_plot(plt, fig, ax, "t (s)", "front x (m)", path)


def probe_series(values: dict, kinds: dict, path, *, title=None):
    """Probe values against time: pressure probes (kPa) above, level gauges (m) below."""
    plt = _plt()
    groups = [k for k in ("pressure", "level") if any(kinds[n] == k for n in kinds)]
    fig, axes = plt.subplots(len(groups), 1, figsize=(6.5, 2.6 * len(groups) + 0.6),
                             sharex=True, squeeze=False, constrained_layout=True)
    t = np.asarray(values["t"])
    for ax, group in zip(axes[:, 0], groups):
        scale = 1e-3 if group == "pressure" else 1.0
        for name, kind in kinds.items():
            if kind == group:
                ax.plot(t, np.asarray(values[name]) * scale, lw=1.0, label=name)
        ax.set_ylabel("pressure (kPa)" if group == "pressure" else "water depth (m)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[-1, 0].set_xlabel("t (s)")
    if title:
        axes[0, 0].set_title(title, fontsize=9)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def impact_pressure_figure(t, values: dict, path, *, gravity=9.81, rho=1000.0, label="jsph"):
    """Buchner sensors: the simulated P = p / (rho g H) against T = t sqrt(g/H), with the
    experiment and the numerical references of :data:`jsph.validation.PRESSURE_DATASETS`."""
    plt = _plt()
    H = validation.BUCHNER_GEOMETRY["column_height"]
    names = [n for n in validation.BUCHNER_PROBES if n in values]
    fig, axes = plt.subplots(len(names), 1, figsize=(7, 3.0 * len(names) + 0.4), sharex=True,
                             squeeze=False, constrained_layout=True)
    T = np.asarray(t) * np.sqrt(gravity / H)
    for ax, name in zip(axes[:, 0], names):
        for k, (ref, _, _) in enumerate(validation.PRESSURE_DATASETS[name]["references"]):
            ax.plot(*validation.pressure_reference(name, ref), lw=0.8, color=f"C{k + 2}",
                    alpha=0.8, label=ref)
        ax.plot(T, np.asarray(values[name]) / (rho * gravity * H), lw=0.9, color="C0", label=label)
        ax.plot(*validation.pressure_reference(name), "o", ms=3, color="k",
                label="Buchner (2002), experiment")
        ax.set_ylabel(f"{name}: p / (rho g H)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[-1, 0].set_xlabel("T = t sqrt(g/H)")
    axes[-1, 0].set_xlim(2.0, 7.0)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def calibration_figure(report: dict, path):
    """A calibration's convergence (``calibration.json``): the loss against iteration, each
    fitted parameter against iteration (with the true value of a synthetic target), and
    each observable's target against the fitted rollout at the observation times."""
    plt = _plt()
    names = list(report["param_history"])
    observables = list(report["target"])
    cols = 1 + len(names) + len(observables)
    fig, axes = plt.subplots(1, cols, figsize=(3.3 * cols, 3.2), squeeze=False,
                             constrained_layout=True)
    ax = axes[0, 0]
    ax.semilogy(np.arange(len(report["loss_history"])), report["loss_history"], lw=1.4)
    ax.set_xlabel("iteration")
    ax.set_ylabel("loss")
    ax.grid(alpha=0.3)
    for ax, name in zip(axes[0, 1:], names):
        ax.plot(report["param_history"][name], lw=1.4, label="fit")
        if report.get("true") and name in report["true"]:
            ax.axhline(report["true"][name], color="k", ls="--", lw=1.0, label="true")
        ax.set_xlabel("iteration")
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    for ax, name in zip(axes[0, 1 + len(names):], observables):
        ax.plot(report["times"], report["target"][name], "ko", ms=4, label="target")
        ax.plot(report["times"], report["predicted"][name], lw=1.4, label="fitted")
        if "initial_predicted" in report:
            ax.plot(report["times"], report["initial_predicted"][name], lw=1.0, ls=":",
                    label="start")
        ax.set_xlabel(report.get("time_axis", "t (s)"), fontsize=8)
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


#: stability-map categories: (label, colour, fault bits of jsph.rollout that map to it)
STABILITY_CATEGORIES = (("completed", "#4caf50", 0), ("NaN/Inf", "#d32f2f", 4),
                        ("left the domain", "#f57c00", 2), ("CG cap", "#7b1fa2", 8),
                        ("skin", "#1976d2", 16), ("dt collapse", "#fbc02d", 32),
                        ("list overflow", "#795548", 1 | 128), ("other stop", "#9e9e9e", 0))


def _stability_category(run: dict) -> int:
    if run["completed"]:
        return 0
    for i, (_, _, bits) in enumerate(STABILITY_CATEGORIES[1:], start=1):
        if run["fault"] & bits:
            return i
    return len(STABILITY_CATEGORIES) - 1


def _stability_panel(ax, cells, xs, ys, labels, default, title):
    """One panel of the map: ``cells`` ``[(x value, y value, run)]`` coloured by status, failed
    cells labelled with the time the run stopped; ``default`` (x, y) boxed, or None."""
    from matplotlib.colors import ListedColormap
    cmap = ListedColormap([c for _, c, _ in STABILITY_CATEGORIES])
    grid = np.full((len(ys), len(xs)), np.nan)
    for vx, vy, run in cells:
        i, j = ys.index(vy), xs.index(vx)
        grid[i, j] = _stability_category(run)
        if not run["completed"]:
            ax.text(j, i, f"{run['t_reached']:.2g}", ha="center", va="center", fontsize=7)
    ax.imshow(grid, cmap=cmap, vmin=-0.5, vmax=len(STABILITY_CATEGORIES) - 0.5,
              origin="lower", aspect="auto")
    ax.set_xticks(range(len(xs)), [f"{v:g}" for v in xs], fontsize=7)
    ax.set_yticks(range(len(ys)), [f"{v:g}" for v in ys], fontsize=7)
    ax.set_xlabel(labels[0], fontsize=8)
    ax.set_ylabel(labels[1], fontsize=8)
    if default is not None:
        ax.plot(xs.index(default[0]), ys.index(default[1]), marker="s", mfc="none", mec="k",
                ms=14)
    ax.set_title(title, fontsize=8)


def _stability_legend(fig, title):
    from matplotlib.patches import Patch
    fig.legend(handles=[Patch(color=c, label=n) for n, c, _ in STABILITY_CATEGORIES],
               loc="outside lower center", ncol=4, fontsize=7)
    if title:
        fig.suptitle(title + " (cell text: time of the fault, s; box: the default)", fontsize=9)


def stability_figure(data: dict, planes, path, *, fixed_dx=None, title=None):
    """The stability map (``benchmarks/stability.py``): one panel per scheme and plane
    ``(x, y)`` of ``data["axes"]``, each cell one run (the other parameters at
    ``data["default"]``, dx at ``fixed_dx`` or the default unless it is an axis), coloured by
    its status, failed cells labelled with the time the run stopped (s); blank: no run."""
    plt = _plt()
    axes_values, default = data["axes"], data["default"]
    schemes = sorted({r["scheme"] for r in data["runs"]}, key=lambda s: s != "jsph")
    fig, axes = plt.subplots(len(schemes), len(planes), squeeze=False, constrained_layout=True,
                             figsize=(3.1 * len(planes), 2.9 * len(schemes) + 0.6))

    def value(run, name):
        return run["dx"] if name == "dx" else run["params"][name]

    for row, scheme in enumerate(schemes):
        for col, (x, y) in enumerate(planes):
            fixed = {k: v for k, v in default.items() if k not in (x, y)}
            if "dx" not in (x, y):
                fixed["dx"] = fixed_dx if fixed_dx is not None else default["dx"]
            cells = [(value(r, x), value(r, y), r) for r in data["runs"]
                     if r["scheme"] == scheme
                     and all(np.isclose(value(r, k), v) for k, v in fixed.items())]
            _stability_panel(axes[row, col], cells, axes_values[x], axes_values[y], (x, y),
                             (default[x], default[y]), f"{scheme}: {y} x {x}")
    _stability_legend(fig, title)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def stability_slice_figure(data: dict, peers: dict, path):
    """The map's dx x Courant slice for jsph's schemes (``data``, the sediment dam break at
    the default c, beta, kappa; scheme jsph also at c = 1, water, at the dx the map has it
    there) beside PySPH's (``peers``, benchmarks/stability.py ``--peers``: water, jsph's
    time-step rule), one panel each."""
    plt = _plt()
    axes_values, default = data["axes"], data["default"]
    xs, ys = axes_values["dx"], axes_values["courant"]
    panels = []
    for scheme in sorted({r["scheme"] for r in data["runs"]}, key=lambda s: s != "jsph"):
        # scheme jsph also as water (c = 1), where the map has it: the peers' fluid
        for c in (default["c"], 1.0) if scheme == "jsph" else (default["c"],):
            fixed = {**{k: v for k, v in default.items() if k not in ("dx", "courant")}, "c": c}
            cells = [(r["dx"], r["params"]["courant"], r) for r in data["runs"]
                     if r["scheme"] == scheme
                     and all(np.isclose(r["params"][k], v) for k, v in fixed.items())]
            if cells:
                panels.append((f"jsph, scheme {scheme} (c = {c:g})", cells))
    for scheme in dict.fromkeys(r["scheme"] for r in peers["runs"]):
        rs = [r for r in peers["runs"] if r["scheme"] == scheme]
        panels.append((f"{rs[0]['name']} (water)", [(r["dx"], r["courant"], r) for r in rs]))
    fig, axes = plt.subplots(1, len(panels), squeeze=False, constrained_layout=True,
                             figsize=(3.1 * len(panels), 3.5))
    for ax, (title, cells) in zip(axes[0], panels):
        _stability_panel(ax, cells, xs, ys, ("dx (m)", "Courant"),
                         (default["dx"], default["courant"]), title)
    _stability_legend(fig, f"dx x Courant to t = {data['t_end']:g} s")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
