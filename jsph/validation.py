"""Experimental reference data (bundled CSVs) and error metrics for the dam break.

Data: ``jsph/data/*.csv``, copied digit for digit from the project's reference set; every
file starts with ``#`` lines naming the paper and the public source it was transcribed
from (see ``jsph/data/README.md``). Conventions (Martin & Moyce 1952):

* front: ``Z = x_front / a`` from the back wall, against ``T = n t sqrt(g/a)``
  (``n^2 = H/a = 2``: ``T = t sqrt(2 g / a)``);
* residual column height: ``H = h / (n^2 a)``, against ``tau = t sqrt(g/a)``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from importlib import resources

import numpy as np


@dataclass(frozen=True)
class Dataset:
    """A reference curve: ``name``, ``quantity`` ('front' or 'height'), ``time_axis``
    ('T' = t sqrt(2g/a) for n^2 = 2, 'tau' = t sqrt(g/a)), ``n2`` and the source line."""
    name: str
    file: str
    quantity: str
    time_axis: str
    n2: float
    label: str


DATASETS = {
    "martin_moyce_table2": Dataset("martin_moyce_table2", "martin_moyce_1952_n2_front_table2_ocellaris.csv",
                                   "front", "T", 2.0, "Martin & Moyce (1952), Table 2"),
    "martin_moyce_fig3": Dataset("martin_moyce_fig3", "martin_moyce_1952_n2_front_fig3_pysph_a2.25in.csv",
                                 "front", "T", 2.0, "Martin & Moyce (1952), Fig. 3 (a = 2.25 in)"),
    "martin_moyce_table6": Dataset("martin_moyce_table6", "martin_moyce_1952_n2_height_table6_ocellaris.csv",
                                   "height", "tau", 2.0, "Martin & Moyce (1952), Table 6"),
    "koshizuka_oka_front": Dataset("koshizuka_oka_front", "koshizuka_oka_1996_fig_front_smoothedparticles.csv",
                                   "front", "T", 2.0, "Koshizuka & Oka (1996), front"),
}


def load(name: str):
    """(T or tau [M], value [M]) of a bundled dataset; see :data:`DATASETS`."""
    ds = DATASETS[name]
    text = resources.files("jsph").joinpath("data", ds.file).read_text()
    rows = [line for line in text.splitlines() if line.strip() and not line.startswith("#")]
    data = np.array([[float(v) for v in line.split(",")] for line in rows[1:]])
    return data[:, 0], data[:, 1]


def header(name: str) -> str:
    """The provenance comment lines of a dataset file."""
    text = resources.files("jsph").joinpath("data", DATASETS[name].file).read_text()
    return "\n".join(line for line in text.splitlines() if line.startswith("#"))


def dimensionless_front(t, x_front, a, gravity=9.81, n2=2.0):
    """(T, Z): ``T = sqrt(n2) t sqrt(g/a)``, ``Z = x_front / a``."""
    t = np.asarray(t, float)
    return math.sqrt(n2) * t * math.sqrt(gravity / a), np.asarray(x_front, float) / a


def dimensionless_height(t, h_column, a, gravity=9.81, n2=2.0):
    """(tau, H): ``tau = t sqrt(g/a)``, ``H = h / (n2 a)``."""
    t = np.asarray(t, float)
    return t * math.sqrt(gravity / a), np.asarray(h_column, float) / (n2 * a)


def front_error(t, x_front, a, *, dataset="martin_moyce_table2", gravity=9.81,
                t_range=(0.8, 3.0), time_shift=0.0):
    """Relative front error ``|Z_sim - Z_exp| / Z_exp`` at the experimental times in
    ``t_range`` (T units); the simulation is interpolated in time, optionally shifted by
    ``time_shift`` (T units, added to the simulated T). Returns dict(mean, max, points)."""
    ds = DATASETS[dataset]
    T_sim, Z_sim = dimensionless_front(t, x_front, a, gravity, ds.n2)
    T_exp, Z_exp = load(dataset)
    sel = (T_exp >= t_range[0]) & (T_exp <= t_range[1]) & (T_exp <= T_sim.max() + time_shift)
    Z_at = np.interp(T_exp[sel], T_sim + time_shift, Z_sim)
    rel = np.abs(Z_at - Z_exp[sel]) / Z_exp[sel]
    return dict(mean=float(rel.mean()) if rel.size else float("nan"),
                max=float(rel.max()) if rel.size else float("nan"), points=int(rel.size))


def height_error(t, h_column, a, *, dataset="martin_moyce_table6", gravity=9.81, tau_max=3.0):
    """Absolute residual-height error ``|H_sim - H_exp|`` for tau <= tau_max: dict(mean, max, points)."""
    ds = DATASETS[dataset]
    tau_sim, H_sim = dimensionless_height(t, h_column, a, gravity, ds.n2)
    tau_exp, H_exp = load(dataset)
    sel = (tau_exp <= tau_max) & (tau_exp <= tau_sim.max())
    err = np.abs(np.interp(tau_exp[sel], tau_sim, H_sim) - H_exp[sel])
    return dict(mean=float(err.mean()) if err.size else float("nan"),
                max=float(err.max()) if err.size else float("nan"), points=int(err.size))


# --- targets of the validation suite (docs/validation.md) ---
# No parameter is fitted to the data: the simulated front is read raw, and aligned at the
# experiment's own time origin (below), and its speed is compared, which no shift changes.
FRONT_ALIGNED_MEAN_TARGET = 0.02  # mean |dZ|/Z against Table 2, T in FRONT_T_RANGE, aligned
FRONT_ALIGNED_MAX_TARGET = 0.04   # max |dZ|/Z, aligned
FRONT_SPEED_TARGET = 0.03         # |dZ/dT simulated / Table 2's - 1|, Z in SPEED_Z_RANGE
FRONT_TARGET_DX = 0.004           # m: the front targets are set for dx <= this
HEIGHT_MEAN_TARGET = 0.03         # mean |dH| against Table 6, tau <= 3, at every dx
FRONT_T_RANGE = (0.8, 3.0)


# The experiment's own time origin (jsph/data/README.md, "The experiment's time origin"):
# Martin & Moyce normalised every record to the same time at Z = 1.44, which sits at T = 1.19
# in Table 2 (n^2 = 2). Aligning there uses no parameter fitted to the data.
ORIGIN_Z = 1.44
ORIGIN_T = 1.19
SPEED_Z_RANGE = (1.5, 3.5)  # front speed dZ/dT: a straight fit over this range of Z


def crossing_time(T, Z, z):
    """First time (T units) the front ``Z(T)`` reaches ``z`` (linear interpolation), NaN if
    it never does."""
    T, Z = np.asarray(T, float), np.asarray(Z, float)
    above = np.nonzero(Z >= z)[0]
    if above.size == 0:
        return float("nan")
    k = int(above[0])
    if k == 0:
        return float(T[0])
    return float(T[k - 1] + (z - Z[k - 1]) * (T[k] - T[k - 1]) / (Z[k] - Z[k - 1]))


def aligned_front_error(t, x_front, a, *, dataset="martin_moyce_table2", gravity=9.81,
                        t_range=FRONT_T_RANGE):
    """:func:`front_error` after moving the simulated front in time so that it crosses
    ``Z = 1.44`` at ``T = 1.19``, where the experiment's times were normalised (no fitted
    parameter). Returns dict(mean, max, points, shift) with ``shift`` the T added."""
    ds = DATASETS[dataset]
    T_sim, Z_sim = dimensionless_front(t, x_front, a, gravity, ds.n2)
    shift = ORIGIN_T - crossing_time(T_sim, Z_sim, ORIGIN_Z)
    if not np.isfinite(shift):
        return dict(mean=float("nan"), max=float("nan"), points=0, shift=float("nan"))
    return dict(front_error(t, x_front, a, dataset=dataset, gravity=gravity, t_range=t_range,
                            time_shift=shift), shift=float(shift))


def front_speed(T, Z, z_range=SPEED_Z_RANGE):
    """Front speed dZ/dT: the slope of a straight least-squares fit of Z against T over the
    samples with Z in ``z_range`` (independent of any time shift); NaN with < 2 samples."""
    T, Z = np.asarray(T, float), np.asarray(Z, float)
    sel = (Z >= z_range[0]) & (Z <= z_range[1])
    if np.sum(sel) < 2:
        return float("nan")
    return float(np.polyfit(T[sel], Z[sel], 1)[0])


def front_speed_error(t, x_front, a, *, dataset="martin_moyce_table2", gravity=9.81):
    """Simulated front speed against the experiment's (:func:`front_speed` of both):
    dict(simulated, experiment, error) with ``error = simulated / experiment - 1``."""
    ds = DATASETS[dataset]
    speed = front_speed(*dimensionless_front(t, x_front, a, gravity, ds.n2))
    reference = front_speed(*load(dataset))
    return dict(simulated=speed, experiment=reference, error=speed / reference - 1.0)


def front_difference(t1, x1, t2, x2, a, *, gravity=9.81, n2=2.0, T_max=3.0):
    """Max relative difference ``|Z_1 - Z_2| / Z_2`` of two simulated fronts over T in
    [0, T_max] (interpolated on run 2's times)."""
    T1, Z1 = dimensionless_front(t1, x1, a, gravity, n2)
    T2, Z2 = dimensionless_front(t2, x2, a, gravity, n2)
    sel = T2 <= min(T_max, T1.max(), T2.max())
    return float(np.max(np.abs(np.interp(T2[sel], T1, Z1) - Z2[sel]) / Z2[sel]))


def dam_break_report(t, x_front, h_column, a, *, gravity=9.81, targets=True) -> list[dict]:
    """Compare a dam-break run with every bundled dataset that fits it (n^2 = 2).

    Returns rows ``dict(dataset, quantity, points, mean, max, target, passed)``. Against
    Table 2: the raw front error (reported), the front error aligned at the experiment's
    time origin (:func:`aligned_front_error`; mean and max, each with its target) and the
    front speed (:func:`front_speed_error`; ``mean`` and ``max`` both hold the signed
    relative error, the row adds ``simulated`` and ``experiment``). The other front
    digitisations are reported raw. Front errors are relative ``|dZ|/Z`` over T in
    :data:`FRONT_T_RANGE`; height errors absolute ``|dH|`` for tau <= 3, against its target
    at every dx. With ``targets`` false (a run coarser than :data:`FRONT_TARGET_DX`) the
    front rows are reported, not scored. ``passed`` is None for a reported row."""
    rows = []

    def row(name, quantity, err, target=None, key="mean", **extra):
        value = abs(err[key])
        scored = target is not None
        rows.append(dict(dataset=name, quantity=quantity, points=err["points"],
                         mean=err["mean"], max=err["max"],
                         target=f"{key} <= {target:g}" if scored else "reported",
                         passed=bool(err["points"] > 0 and value <= target) if scored else None,
                         **extra))

    for name, ds in DATASETS.items():
        if ds.quantity == "front":
            row(name, "front Z (raw)", front_error(t, x_front, a, dataset=name, gravity=gravity))
            if name != "martin_moyce_table2":
                continue
            aligned = aligned_front_error(t, x_front, a, dataset=name, gravity=gravity)
            for key, target in (("mean", FRONT_ALIGNED_MEAN_TARGET),
                                ("max", FRONT_ALIGNED_MAX_TARGET)):
                row(name, f"front Z (aligned at Z = {ORIGIN_Z:g})", aligned,
                    target if targets else None, key, shift=aligned["shift"])
            speed = front_speed_error(t, x_front, a, dataset=name, gravity=gravity)
            points = 0 if not np.isfinite(speed["error"]) else 1
            row(name, f"front speed dZ/dT (Z in [{SPEED_Z_RANGE[0]:g}, {SPEED_Z_RANGE[1]:g}])",
                dict(mean=speed["error"], max=speed["error"], points=points),
                FRONT_SPEED_TARGET if targets else None, simulated=speed["simulated"],
                experiment=speed["experiment"])
        else:
            row(name, "column height H", height_error(t, h_column, a, dataset=name, gravity=gravity),
                HEIGHT_MEAN_TARGET)
    return rows


# --- hydrostatic tank at rest (one phase, and two-phase stratified) ---
HYDRO_PRESSURE_L2_TARGET = 0.015       # single phase, against the physical surface; two-phase: 0.03
HYDRO_PRESSURE_L2_TARGET_TWO_PHASE = 0.03
HYDRO_BOTTOM_TARGET = 0.02
HYDRO_SPEED_TARGET = 1e-3              # max |u| / sqrt(g H) after HYDRO_SETTLE_TIME
HYDRO_SETTLE_TIME = 0.5                # s
HYDRO_DISPLACEMENT_TARGET = 0.1        # max displacement / dx
HYDRO_INTERFACE_TARGET = 0.5           # interface spread / dx


def hydrostatic_pressure_exact(position, rest_density, dx, gravity):
    """Exact hydrostatic pressure of a layered lattice at rest, Pa: ``g int rho dz`` from the
    water's physical surface down, which lies half a spacing above the top particle row (each
    particle stands for its dx x dx cell: 36 rows x dx fill the 1 m of the tank at rest), the
    top cell's density from there to its particle, trapezoidal between rows
    (``rho0 g (H - y)`` for one phase, H the water depth). ``position`` [n, 2] on the lattice."""
    column = np.floor(position[:, 0] / dx).astype(int)
    p = np.zeros(len(position))
    for c in np.unique(column):
        idx = np.flatnonzero(column == c)
        idx = idx[np.argsort(-position[idx, 1])]
        seg = 0.5 * (rest_density[idx][1:] + rest_density[idx][:-1]) * np.diff(-position[idx, 1])
        top = 0.5 * dx * rest_density[idx[0]]
        p[idx] = gravity * (top + np.r_[0.0, np.cumsum(seg)])
    return p


def hydrostatic_report(frames, series, rest_density, kind, n_moving, dx, gravity, depth):
    """Rows comparing a tank-at-rest run with the exact hydrostatic state (docs/validation.md)."""
    t = np.asarray(frames["t"])
    pos = np.asarray(frames["position"])[:, :n_moving]
    vel = np.asarray(frames["velocity"])[:, :n_moving]
    p_end = np.asarray(frames["pressure"])[-1, :n_moving]
    rest = np.asarray(rest_density)[:n_moving]
    kind = np.asarray(kind)[:n_moving]
    exact = hydrostatic_pressure_exact(pos[0], rest, dx, gravity)
    l2 = float(np.sqrt(np.sum((p_end - exact) ** 2) / np.sum(exact**2)))
    bottom = pos[0, :, 1] < pos[0, :, 1].min() + 0.5 * dx
    bottom_err = float(abs(p_end[bottom].mean() - exact[bottom].mean()) / exact[bottom].mean())
    settled = t >= HYDRO_SETTLE_TIME
    speed = float(np.linalg.norm(vel[settled], axis=-1).max() / np.sqrt(gravity * depth)) \
        if settled.any() else float("nan")
    disp = float(np.linalg.norm(pos - pos[0], axis=-1).max() / dx)
    two_phase = bool(np.any(kind == 1))

    def row(quantity, value, target):
        return dict(dataset="hydrostatic (exact)", quantity=quantity, points=int(len(t)),
                    mean=value, max=value, target=f"< {target:g}", passed=bool(value < target))

    l2_target = HYDRO_PRESSURE_L2_TARGET_TWO_PHASE if two_phase else HYDRO_PRESSURE_L2_TARGET
    rows = [row("pressure L2 rel. error", l2, l2_target),
            row("bottom-row pressure rel. error", bottom_err, HYDRO_BOTTOM_TARGET),
            row(f"max |u|/sqrt(gH), t >= {HYDRO_SETTLE_TIME:g} s", speed, HYDRO_SPEED_TARGET),
            row("max displacement / dx", disp, HYDRO_DISPLACEMENT_TARGET),
            # interior particles below the free-surface threshold (eq. 8): the holes the
            # seed's detector would flag, i.e. water decompressed at rest (scheme "jsph" never
            # flags them, so its flag count would be zero by construction)
            row("interior particles below beta sigma0 (max)",
                float(np.max(series["n_interior_low_density"]))
                if len(series.get("time", [])) else 0.0, 0.5)]
    if two_phase:
        sed_y0 = np.where(kind == 1, pos[0, :, 1], -np.inf)
        top = np.isclose(sed_y0, sed_y0.max())
        spread = float(np.max(pos[:, top, 1].max(axis=1) - pos[:, top, 1].min(axis=1)) / dx)
        rows.append(row("interface spread / dx", spread, HYDRO_INTERFACE_TARGET))
    return rows


# --- dam break at t = 0+: the impulsive-start pressure (potential flow) ---
def dam_break_initial_pressure(x, y, width, height, rho=1000.0, gravity=9.81, n_terms=400):
    """Pressure, Pa, in a water column at the instant its front face is released.

    At t = 0+ the fluid is at rest and incompressible, so ``lap p = 0`` in the column
    ``0 < x < width``, ``0 < y < height`` with ``p = 0`` on the free face ``x = width``
    and the top ``y = height``, ``dp/dx = 0`` on the back wall ``x = 0`` and
    ``dp/dy = -rho g`` on the bed (the bed stops the vertical acceleration). With
    ``p = rho g (height - y) + q`` and ``k_n = (2n + 1) pi / (2 height)``:

        q = sum_n A_n cos(k_n y) cosh(k_n x) / cosh(k_n width),   A_n = -2 rho g / (height k_n^2),

    the Fourier cosine series of ``-rho g (height - y)`` on the face (derived here; the
    boundary-value problem of the initial stage studied by Stansby, Chegini & Barnes 1998).
    The face accelerates at ``(2 g / height) sum_n cos(k_n y) tanh(k_n width) / k_n``,
    which diverges like ``(2 g / pi) ln(1/y)`` at the toe (:func:`dam_break_face_acceleration`).

    For a particle lattice pass the physical column: ``width`` and ``height`` half a spacing
    outside the face column and the top row, where scheme ``"jsph"`` puts P = 0. ``x``,
    ``y`` in m."""
    x = np.asarray(x, float)[..., None]
    y = np.asarray(y, float)[..., None]
    k = (2 * np.arange(n_terms) + 1) * np.pi / (2 * height)
    amplitude = -2 * rho * gravity / (height * k**2)
    # cosh(k x) / cosh(k width) written with exponentials that cannot overflow (x <= width)
    ratio = (np.exp(k * (x - width)) + np.exp(-k * (x + width))) / (1 + np.exp(-2 * k * width))
    q = np.sum(amplitude * np.cos(k * y) * ratio, axis=-1)
    return rho * gravity * (height - y[..., 0]) + q


def dam_break_face_acceleration(y, width, height, gravity=9.81, n_terms=20000):
    """Horizontal acceleration of the released face at height ``y`` at t = 0+, m/s^2
    (``-dp/dx / rho`` of :func:`dam_break_initial_pressure` at ``x = width``)."""
    y = np.asarray(y, float)[..., None]
    k = (2 * np.arange(n_terms) + 1) * np.pi / (2 * height)
    return 2 * gravity / height * np.sum(np.cos(k * y) * np.tanh(k * width) / k, axis=-1)


def ritter(x, t, depth, x_dam=0.0, gravity=9.81):
    """Ritter's (1892) dry-bed dam break in shallow water: depth ``h`` [m] and velocity ``u``
    [m/s] at ``x`` [m] and time ``t`` > 0 [s] for a reservoir of ``depth`` behind a dam at
    ``x_dam`` (../shared/data/README.md, section 4). ``h = depth`` behind the rarefaction
    (``x <= x_dam - t c0``, ``c0 = sqrt(g depth)``), ``h = 4/(9g) (c0 - (x - x_dam)/(2t))^2``
    and ``u = 2/3 ((x - x_dam)/t + c0)`` inside it, dry beyond the front ``x_dam + 2 t c0``.
    Frictionless and hydrostatic: an upper bound on the front speed, valid until the
    rarefaction reaches the back wall (t = width / c0)."""
    x = np.asarray(x, float) - x_dam
    c0 = math.sqrt(gravity * depth)
    inside = (x > -t * c0) & (x < 2 * t * c0)
    h = np.where(x <= -t * c0, depth,
                 np.where(inside, 4 / (9 * gravity) * (c0 - x / (2 * t)) ** 2, 0.0))
    u = np.where(inside, 2 / 3 * (x / t + c0), 0.0)
    return h, u


# --- impact pressure on the downstream wall: Buchner (2002) ---
#: the set-up (m): column H x W at the left of a tank; sensor middles on the right wall
BUCHNER_GEOMETRY = dict(column_height=0.6, column_width=1.2, tank_width=3.22)
#: how far a scene may sit from :data:`BUCHNER_GEOMETRY` and still be that set-up, m: the
#: tank's 3.22 m is not a whole number of dx at H/dx = 40, 80 or 160 (the config's is 3.225)
BUCHNER_LENGTH_TOL = 0.006
BUCHNER_PROBES = {"P1": 0.16, "P2": 0.584}
#: per sensor: the experiment and the numerical references (file, column) on the same axes
PRESSURE_DATASETS = {
    "P1": dict(experiment=("buchner_2002_pressure_P1_trixiparticles.csv", "P"),
               references=[("Marrone et al. 2011, H/dx = 40", "marrone_2011_pressure_P1_trixiparticles.csv", "h40"),
                           ("Marrone et al. 2011, H/dx = 80", "marrone_2011_pressure_P1_trixiparticles.csv", "h80"),
                           ("Marrone et al. 2011, H/dx = 320", "marrone_2011_pressure_P1_trixiparticles.csv", "h320"),
                           ("De Courcy et al. 2024", "decourcy_2024_pressure_P4_trixiparticles.csv", "P")]),
    "P2": dict(experiment=("buchner_2002_pressure_P2_trixiparticles.csv", "P"),
               references=[("Marrone et al. 2011, H/dx = 40", "marrone_2011_pressure_P2_trixiparticles.csv", "h40"),
                           ("Marrone et al. 2011, H/dx = 80", "marrone_2011_pressure_P2_trixiparticles.csv", "h80"),
                           ("Marrone et al. 2011, H/dx = 320", "marrone_2011_pressure_P2_trixiparticles.csv", "h320")]),
}
#: P above this (rho g H) means the surge has reached the sensor (P2, higher up, never sees 0.3)
IMPACT_ARRIVAL_LEVEL = {"P1": 0.3, "P2": 0.1}
IMPACT_ARRIVAL_TARGET = 0.05        # |dT| of the arrival
IMPACT_PLATEAU_WINDOW = (3.5, 5.0)  # T: the quasi-static run-up after the first impact
IMPACT_PLATEAU_TARGET = 0.10        # relative error of the plateau mean
IMPACT_PEAK_AFTER = 3.0             # T after which no sample may exceed twice the experiment's peak
IMPACT_NOISE_WINDOW = (3.0, 5.0)
IMPACT_NOISE_SMOOTHING = 0.2        # T: the running mean the noise is measured against
IMPACT_NOISE_TARGET = 0.05          # std of P - running mean, in rho g H


def load_columns(file: str) -> dict:
    """The columns of a bundled CSV by header name (numpy arrays)."""
    text = resources.files("jsph").joinpath("data", file).read_text()
    rows = [line for line in text.splitlines() if line.strip() and not line.startswith("#")]
    names = [n.strip() for n in rows[0].split(",")]
    data = np.array([[float(v) for v in line.split(",")] for line in rows[1:]])
    return {n: data[:, k] for k, n in enumerate(names)}


def pressure_reference(probe: str, which=None):
    """``(T, P)`` of sensor ``probe``'s experiment (``which=None``) or of the numerical
    reference labelled ``which`` (:data:`PRESSURE_DATASETS`)."""
    entry = PRESSURE_DATASETS[probe]
    if which is None:
        file, column = entry["experiment"]
    else:
        file, column = next((f, c) for label, f, c in entry["references"] if label == which)
    cols = load_columns(file)
    return cols[next(iter(cols))], cols[column]


def is_buchner(geometry, probe_names) -> bool:
    """A scene of the Buchner set-up with at least one of its sensors (by name)."""
    return (all(abs(getattr(geometry, k) - v) <= BUCHNER_LENGTH_TOL
                for k, v in BUCHNER_GEOMETRY.items())
            and any(n in BUCHNER_PROBES for n in probe_names))


def _noise_residual(T, P, step):
    """P(T) resampled at ``step`` (in T) minus its running mean over
    :data:`IMPACT_NOISE_SMOOTHING`, over :data:`IMPACT_NOISE_WINDOW`: the residual the noise
    of :func:`impact_metrics` is the std of; None for a signal that does not cover the window
    and half the smoothing on each side."""
    lo, hi = IMPACT_NOISE_WINDOW
    span = IMPACT_NOISE_SMOOTHING / 2
    if T.size < 2 or T[0] > lo - span or T[-1] < hi + span:
        return None
    fine = np.arange(lo - span, hi + span + 1e-9, step)
    values = np.interp(fine, T, P)
    width = int(round(IMPACT_NOISE_SMOOTHING / step)) | 1
    smooth = np.convolve(values, np.ones(width) / width, mode="same")
    return (values - smooth)[(fine >= lo) & (fine <= hi)]


def impact_metrics(T, P, level=0.3) -> dict:
    """Of a pressure signal P(T) (dimensionless): ``arrival`` (first T with P above
    ``level``, interpolated; NaN if never), ``plateau`` (time mean over
    :data:`IMPACT_PLATEAU_WINDOW`), ``peak`` (max), ``peak_after`` (max after
    :data:`IMPACT_PEAK_AFTER`) and ``noise`` (std of P minus its running mean over
    :data:`IMPACT_NOISE_SMOOTHING`, over :data:`IMPACT_NOISE_WINDOW`, on a uniform resampling
    at 0.005 T; NaN for a signal too sparse to hold it)."""
    T, P = np.asarray(T, float), np.asarray(P, float)
    above = np.flatnonzero(P > level)
    if above.size and above[0] > 0:
        k = above[0]
        arrival = T[k - 1] + (level - P[k - 1]) / (P[k] - P[k - 1]) * (T[k] - T[k - 1])
    else:
        arrival = float(T[above[0]]) if above.size else math.nan
    grid = np.arange(IMPACT_PLATEAU_WINDOW[0], IMPACT_PLATEAU_WINDOW[1] + 1e-9, 0.005)
    inside = T[-1] >= IMPACT_PLATEAU_WINDOW[1] and T[0] <= IMPACT_PLATEAU_WINDOW[0]
    plateau = float(np.mean(np.interp(grid, T, P))) if inside else math.nan
    late = T > IMPACT_PEAK_AFTER
    residual = _noise_residual(T, P, 0.005)
    noise = math.nan if residual is None else float(np.std(residual))
    return dict(arrival=float(arrival), plateau=plateau, peak=float(np.max(P)),
                peak_after=float(np.max(P[late])) if late.any() else math.nan, noise=noise)


def impact_noise_spectrum(t, P, *, column_height=None, gravity=9.81) -> dict:
    """Where the noise of :func:`impact_metrics` sits in frequency: the same residual of the
    pressure signal ``P`` [n] (any unit) at the times ``t`` [n] s (T = t sqrt(g/H), H the
    Buchner column unless ``column_height``), but resampled at the signal's own median step
    (so nothing it holds is aliased), Hann-windowed. Returns ``frequency`` (Hz, the largest
    peak of the power spectrum above the running mean's cut-off), ``share`` (of the residual's
    power there within 20 % of that frequency), ``dt`` (s, the median step) and ``std`` (the
    residual's, in P's unit); all NaN for a signal that does not cover the window."""
    H = BUCHNER_GEOMETRY["column_height"] if column_height is None else column_height
    scale = math.sqrt(gravity / H)
    T, P = np.asarray(t, float) * scale, np.asarray(P, float)
    lo, hi = IMPACT_NOISE_WINDOW
    span = IMPACT_NOISE_SMOOTHING / 2
    inside = (T >= lo - span) & (T <= hi + span)
    step = float(np.median(np.diff(T[inside]))) if inside.sum() > 1 else math.nan
    residual = None if not step > 0 else _noise_residual(T, P, step)
    if residual is None:
        return dict(frequency=math.nan, share=math.nan, dt=math.nan, std=math.nan)
    power = np.abs(np.fft.rfft(residual * np.hanning(residual.size))) ** 2
    freq = np.fft.rfftfreq(residual.size, d=step / scale)
    above = freq > scale / IMPACT_NOISE_SMOOTHING      # what the running mean has not removed
    out = dict(frequency=math.nan, share=math.nan, dt=step / scale, std=float(np.std(residual)))
    if above.any() and power[above].sum() > 0:
        k = int(np.flatnonzero(above)[np.argmax(power[above])])
        near = above & (np.abs(freq - freq[k]) <= 0.2 * freq[k])
        out.update(frequency=float(freq[k]), share=float(power[near].sum() / power[above].sum()))
    return out


def buchner_report(t, probe_values: dict, *, gravity=9.81, rho=1000.0, targets=True) -> list[dict]:
    """Compare sensors P1 and P2 of a Buchner run with the experiment (:func:`impact_metrics`).

    ``probe_values`` maps a sensor name to its pressure series (Pa) at the times ``t`` (s).
    Rows ``dict(dataset, quantity, points, mean, max, target, passed)`` like
    :func:`dam_break_report`: ``mean`` is the simulated value, ``max`` the experiment's.
    The targets apply to P1 when ``targets`` (the resolution they were set for, H/dx >= 80);
    otherwise, and for P2, the rows are reported (``passed`` None)."""
    H = BUCHNER_GEOMETRY["column_height"]
    T = np.asarray(t, float) * math.sqrt(gravity / H)
    rows = []
    for name in BUCHNER_PROBES:
        if name not in probe_values:
            continue
        level = IMPACT_ARRIVAL_LEVEL[name]
        sim = impact_metrics(T, np.asarray(probe_values[name], float) / (rho * gravity * H), level)
        exp = impact_metrics(*pressure_reference(name), level)
        graded = targets and name == "P1"

        def row(quantity, value, reference, target, passed):
            rows.append(dict(dataset=f"buchner_2002_{name}", quantity=f"{name} {quantity}",
                             points=int(len(T)), mean=float(value), max=float(reference),
                             target=target if graded else "reported",
                             passed=bool(passed) if graded else None))

        d_arrival = sim["arrival"] - exp["arrival"]
        row(f"first arrival T (P > {level:g})", sim["arrival"], exp["arrival"],
            f"|dT| <= {IMPACT_ARRIVAL_TARGET:g}", abs(d_arrival) <= IMPACT_ARRIVAL_TARGET)
        rel = (sim["plateau"] - exp["plateau"]) / exp["plateau"]
        row(f"plateau mean, T in [{IMPACT_PLATEAU_WINDOW[0]:g}, {IMPACT_PLATEAU_WINDOW[1]:g}]",
            sim["plateau"], exp["plateau"], f"rel. error <= {IMPACT_PLATEAU_TARGET:g}",
            abs(rel) <= IMPACT_PLATEAU_TARGET)
        row(f"peak after T = {IMPACT_PEAK_AFTER:g}", sim["peak_after"], exp["peak"],
            "<= 2 x experiment's peak", sim["peak_after"] <= 2.0 * exp["peak"])
        row(f"noise, T in [{IMPACT_NOISE_WINDOW[0]:g}, {IMPACT_NOISE_WINDOW[1]:g}]",
            sim["noise"], exp["noise"],
            f"<= {IMPACT_NOISE_TARGET:g}", sim["noise"] <= IMPACT_NOISE_TARGET)
    return rows
