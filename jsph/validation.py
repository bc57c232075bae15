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
