"""The dam break of configs/dam_break.toml, run with PySPH 1.0b2 (a peer of jsph).

Run with the peers' own interpreter (``benchmarks/peers/.venv/bin/python``, made by
``benchmarks/peers/setup.sh``); this file imports neither jsph nor jax:

    benchmarks/peers/.venv/bin/python benchmarks/peers/pysph_dam_break.py \
        --scheme sisph|iisph|wcsph [--config configs/dam_break.toml] [--dx DX] [--t-end T]
        [--courant C]

Scene (numbers read from the toml): a water column ``column_width x column_height`` at the
left of a tank ``tank_width`` wide, fluid particles on the lattice ((i+1/2)dx, (j+1/2)dx),
walls of fixed particles on the same lattice below y = 0, left of x = 0 and right of
x = tank_width, ``wall_height`` high, closed by a lid when ``lid`` is set; as many wall
layers as the scheme's kernel support needs (at least the toml's ``wall_layers``).
rho0, gravity and nu come from the toml; h = ``kappa`` dx (1.3 dx, the toml's kappa, also
PySPH's usual hdx). Each scheme is set up as PySPH's own 2D dam break example sets it
(kernel, time step, artificial viscosity), with c0 = 10 sqrt(2 g H):

* ``sisph``: SISPHScheme (Muta et al.), quintic spline, GTVF, fixed dt = 0.125 h / sqrt(2gH);
* ``iisph``: IISPHScheme (Ihmsen et al.), quintic spline, adaptive dt (CFL 0.3) from
  0.125 h / sqrt(2gH);
* ``wcsph``: WCSPHScheme with delta-SPH, Wendland quintic, PEC integrator, adaptive dt
  (CFL 0.3) from 0.125 h / c0, Ferrari's h update, Hughes-Graham wall correction
  (``--no-delta-sph``: without delta-SPH).

``--courant C`` (``sisph``, ``iisph``: the stability map's dx x Courant slice) replaces the
scheme's own time step by jsph's rule (jsph/step.py, ``time_step``) at Courant number C:
``dt = min(C dx / |u|max, 0.25 sqrt(h / |a|max), dt_max)`` (``dt_max`` the toml's), ``|a|`` the
last step's ``|u^n - u^{n-1}| / dt`` of each fluid particle, set before every step (and
shortened to land on ``t_end``); jsph's viscous limit is left out (it never binds on this
scene). WCSPH takes no ``--courant``: its step is set by its sound speed, not the flow.

A run stops at the first NaN, a collapsed time step, or a fluid particle outside the walled
box (beyond the outer wall layer; an open tank has no top), as jsph's fault word does.

Runs serially (no OpenMP), with output files only at t = 0 and t_end. Timing: PySPH
generates and compiles (Cython, C++) its kernels in ``Application.setup()``, which is timed
as ``compile_s``; ``Application.solve()`` (the time stepping only) is timed as ``wall_s``
less the time spent in this script's own post-step callback (the front sampling). PySPH
keeps compiled modules in ``~/.pysph`` and ``~/.compyle``; by default each run points HOME
at a fresh temporary folder first, so every run compiles cold (``--cache-dir`` to reuse one).

The front x(t) follows jsph's definition (jsph/diagnostics.py): the largest x of a fluid
particle with at least 3 other fluid particles within 2 kappa dx (isolated spray excluded),
plus dx/2, sampled at t = 0 and then every ``--sample-dt`` (0.005 s) of simulated time;
so is the residual column height (the largest y of such a particle with x < 2 dx, + dx/2).
The pressure iterations per step are counted with a ``pre`` hook on the scheme's iterated
pressure group (SISPH, IISPH). The last line printed is one JSON object (see ``result``).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import resource
import tempfile
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
FRONT_MIN_NEIGHBORS = 3        # as jsph.diagnostics.FRONT_MIN_NEIGHBORS
SCHEME_NAMES = {"sisph": "SISPH", "iisph": "IISPH", "wcsph": "WCSPH"}


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scheme", choices=sorted(SCHEME_NAMES), required=True)
    ap.add_argument("--config", default=str(ROOT / "configs" / "dam_break.toml"))
    ap.add_argument("--dx", type=float, default=None, help="particle spacing, m (toml's)")
    ap.add_argument("--t-end", type=float, default=None, help="s (toml's time.t_end)")
    ap.add_argument("--sample-dt", type=float, default=0.005, help="front sampling, s")
    ap.add_argument("--output-dir", default=None, help="PySPH output (a temp dir, removed)")
    ap.add_argument("--cache-dir", default=None,
                    help="HOME for PySPH's compiled-module cache (default: fresh, cold compile)")
    ap.add_argument("--no-delta-sph", action="store_true",
                    help="wcsph: without the delta-SPH terms (plain artificial viscosity)")
    ap.add_argument("--courant", type=float, default=None,
                    help="sisph, iisph: jsph's time-step rule at this Courant number")
    ap.add_argument("--max-wall-s", type=float, default=4 * 3600.0,
                    help="stop (status 'wall limit') after this much stepping time")
    args = ap.parse_args(argv)
    if args.courant is not None:
        if args.scheme == "wcsph":
            ap.error("--courant: WCSPH's time step is set by its sound speed; "
                     "only sisph and iisph take a Courant number")
        if not (math.isfinite(args.courant) and 0.0 < args.courant <= 1.0):
            ap.error(f"--courant must be in (0, 1], got {args.courant}")
    return args


def cells(length, dx):
    return int(round(length / dx))


def lattice(nx, ny, dx, x0=0.0, y0=0.0):
    import numpy as np
    i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    return x0 + (i.ravel() + 0.5) * dx, y0 + (j.ravel() + 0.5) * dx


def scene_from_toml(path, dx=None):
    """The geometry and physics numbers of the toml (dx overridden if given)."""
    cfg = tomllib.loads(Path(path).read_text())
    s, ph, tm = cfg["scene"], cfg["physics"], cfg["time"]
    return dict(dx=float(dx if dx is not None else s["dx"]), column_width=s["column_width"],
                column_height=s["column_height"], tank_width=s["tank_width"],
                wall_height=s["wall_height"], lid=bool(s.get("lid", False)),
                wall_layers=int(s.get("wall_layers", 3)), rho0=ph["rho0"], g=ph["gravity"],
                nu=ph["nu"], kappa=ph["kappa"], t_end=tm["t_end"], dt_max=tm["dt_max"])


def tank_walls(sc, layers):
    """Wall particles (x, y): bottom, left, right (and lid) layers on the fluid lattice."""
    import numpy as np
    dx = sc["dx"]
    n_tank, n_high = cells(sc["tank_width"], dx), cells(sc["wall_height"], dx)
    parts = [lattice(n_tank + 2 * layers, layers, dx, x0=-layers * dx, y0=-layers * dx),
             lattice(layers, n_high, dx, x0=-layers * dx),
             lattice(layers, n_high, dx, x0=n_tank * dx)]
    if sc["lid"]:
        parts.append(lattice(n_tank + 2 * layers, layers, dx, x0=-layers * dx, y0=n_high * dx))
    return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])


def _first_supported(order, x, y, radius):
    """The first index in ``order`` with >= FRONT_MIN_NEIGHBORS others within ``radius``."""
    import numpy as np
    r2 = radius * radius
    for i in order:
        if np.count_nonzero((x - x[i]) ** 2 + (y - y[i]) ** 2 < r2) - 1 >= FRONT_MIN_NEIGHBORS:
            return i
    return None


def front_position(x, y, dx, radius):
    """Largest x of a particle with >= FRONT_MIN_NEIGHBORS others within ``radius``, + dx/2."""
    import numpy as np
    i = _first_supported(np.argsort(-x), x, y, radius)
    return float("nan") if i is None else float(x[i] + 0.5 * dx)


def column_height(x, y, dx, radius):
    """Largest y of such a particle with x < 2 dx (next to the back wall), + dx/2, >= 0."""
    import numpy as np
    near = np.flatnonzero(x < 2.0 * dx)
    i = _first_supported(near[np.argsort(-y[near])], x, y, radius)
    return 0.0 if i is None else max(float(y[i] + 0.5 * dx), 0.0)


def make_app(args, sc, t_end):
    import numpy as np
    from pysph.base.kernels import QuinticSpline, WendlandQuintic
    from pysph.base.utils import get_particle_array
    from pysph.solver.application import Application

    class DamBreak(Application):
        """configs/dam_break.toml's dam break with one PySPH scheme."""

        def initialize(self):
            self.sc, self.key = sc, args.scheme
            self.dx = sc["dx"]
            self.h = sc["kappa"] * self.dx
            self.vref = math.sqrt(2.0 * sc["g"] * sc["column_height"])
            self.c0 = 10.0 * self.vref
            self.kernel = (WendlandQuintic if self.key == "wcsph" else QuinticSpline)(dim=2)
            support = self.kernel.radius_scale * self.h
            self.layers = max(sc["wall_layers"], math.ceil(support / self.dx - 1e-9))
            self.iterations = []            # pressure iterations of each step
            self._iter_count = 0
            self.front, self.height = [], []
            self.next_sample = 0.0
            self.callback_s = 0.0
            self.fault = None
            self.step_wall_start = None
            self.dt_range = [math.inf, 0.0]
            self.u_prev, self.dt_last = None, 0.0   # --courant: the last step's u and dt

        def create_scheme(self):
            from pysph.sph.iisph import IISPHScheme
            from pysph.sph.isph.sisph import SISPHScheme
            from pysph.sph.scheme import WCSPHScheme
            rho0, g, nu = sc["rho0"], sc["g"], sc["nu"]
            if self.key == "sisph":
                return SISPHScheme(["fluid"], ["boundary"], dim=2, nu=nu, c0=self.c0, rho0=rho0,
                                   alpha=0.05, gy=-g, pref=rho0 * self.c0 ** 2,
                                   internal_flow=False, hg_correction=True, gtvf=True,
                                   symmetric=True)
            if self.key == "iisph":
                return IISPHScheme(["fluid"], ["boundary"], dim=2, nu=nu, rho0=rho0, gy=-g)
            return WCSPHScheme(["fluid"], ["boundary"], dim=2, rho0=rho0, c0=self.c0,
                               h0=self.h, hdx=sc["kappa"], gy=-g, alpha=0.1, beta=0.0,
                               gamma=7.0, nu=nu, hg_correction=True, update_h=True,
                               delta_sph=not args.no_delta_sph)

        def configure_scheme(self):
            kw = dict(kernel=self.kernel, tf=t_end)
            if args.courant is not None:   # jsph's rule, set in pre_step
                self.dt0 = sc["dt_max"]
                kw.update(dt=self.dt0, adaptive_timestep=False, n_damp=0)
            elif self.key == "sisph":
                self.dt0 = 0.125 * self.h / self.vref
                kw.update(dt=self.dt0, adaptive_timestep=False)
            elif self.key == "iisph":
                self.dt0 = 0.125 * self.h / self.vref
                kw.update(dt=self.dt0, adaptive_timestep=True)
            else:
                from pysph.sph.integrator import PECIntegrator
                self.scheme.configure(h0=self.h, hdx=sc["kappa"])
                self.dt0 = 0.125 * self.h / self.c0
                kw.update(integrator_cls=PECIntegrator, dt=self.dt0, adaptive_timestep=True,
                          n_damp=50, fixed_h=False)
            self.scheme.configure_solver(**kw)

        def create_equations(self):
            eqs = self.scheme.get_equations()
            stages = eqs.groups if hasattr(eqs, "groups") else [eqs]
            hooked = 0
            for stage in stages:
                for group in stage:
                    if getattr(group, "iterate", False):
                        # the hook goes on the first subgroup: PySPH's Cython template
                        # mis-indents a ``pre`` of an iterated group with subgroups
                        target = group.equations[0] if group.has_subgroups else group
                        assert target.pre is None
                        target.pre = self._count_iteration
                        hooked += 1
            self.pressure_groups = hooked
            return eqs

        def _count_iteration(self):
            self._iter_count += 1

        def create_particles(self):
            dx, rho0 = self.dx, sc["rho0"]
            xf, yf = lattice(cells(sc["column_width"], dx), cells(sc["column_height"], dx), dx)
            xw, yw = tank_walls(sc, self.layers)
            m = rho0 * dx * dx
            fluid = get_particle_array(name="fluid", x=xf, y=yf, h=self.h, m=m, rho=rho0)
            boundary = get_particle_array(name="boundary", x=xw, y=yw, h=self.h, m=m, rho=rho0)
            self.scheme.setup_properties([fluid, boundary])
            return [fluid, boundary]

        def _sample(self, t):
            fl = self.particles[0]
            x, y = fl.x.copy(), fl.y.copy()
            if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
                return False
            radius = 2.0 * sc["kappa"] * self.dx
            self.front.append([float(t), front_position(x, y, self.dx, radius)])
            self.height.append([float(t), column_height(x, y, self.dx, radius)])
            return True

        def _outside(self):
            """Whether a fluid particle is outside the walled box (jsph's domain check)."""
            fl, pad = self.particles[0], self.layers * self.dx
            top = sc["wall_height"] + pad if sc["lid"] else math.inf
            return bool(np.any((fl.x < -pad) | (fl.x > cells(sc["tank_width"], self.dx)
                                                   * self.dx + pad)
                               | (fl.y < -pad) | (fl.y > top)))

        def pre_step(self, solver):
            """--courant: jsph's time step (module docstring) before the step."""
            if args.courant is None:
                return
            fl = self.particles[0]
            u = np.stack([fl.u, fl.v], axis=1)
            dt = sc["dt_max"]
            u_max = float(np.max(np.hypot(u[:, 0], u[:, 1])))
            if u_max > 0:
                dt = min(dt, args.courant * self.dx / u_max)
            if self.u_prev is not None and self.dt_last > 0:
                a = np.hypot(*(u - self.u_prev).T) / self.dt_last
                a_max = float(np.max(a))
                if a_max > 0:
                    dt = min(dt, 0.25 * math.sqrt(self.h / a_max))
            if not math.isfinite(dt):      # NaN velocities: the post-step check stops it
                dt = sc["dt_max"]
            dt = min(dt, solver.tf - solver.t)
            self.u_prev, self.dt_last = u.copy(), dt
            solver.dt = dt

        def post_step(self, solver):
            start = time.perf_counter()
            if self.pressure_groups:
                self.iterations.append(self._iter_count)
                self._iter_count = 0
            t = solver.t + solver.dt      # the solver adds dt after its post-step callbacks
            self.dt_range = [min(self.dt_range[0], solver.dt), max(self.dt_range[1], solver.dt)]
            stop = None
            if t >= self.next_sample - 1e-12 or t >= solver.tf - 1e-9:
                if not self._sample(t):
                    stop = "nan"
                self.next_sample += args.sample_dt
                while self.next_sample <= t:
                    self.next_sample += args.sample_dt
            if stop is None and self._outside():
                stop = "left the domain"
            if stop is None and not (math.isfinite(solver.dt) and solver.dt > 1e-9):
                stop = f"time step collapsed (dt = {solver.dt:.3g})"
            if stop is None and start - self.step_wall_start > args.max_wall_s:
                stop = "wall limit"
            if stop is not None:
                self.fault = f"{stop} at t = {t:.4f} s"
                solver.tf = t        # the solver's loop ends after this step
            self.callback_s += time.perf_counter() - start

    return DamBreak


def main(argv=None):
    args = parse_args(argv)
    sc = scene_from_toml(args.config, args.dx)
    t_end = float(args.t_end if args.t_end is not None else sc["t_end"])
    tmp = tempfile.TemporaryDirectory(prefix="pysph_dam_break_")
    home = args.cache_dir or os.path.join(tmp.name, "home")
    os.makedirs(home, exist_ok=True)
    os.environ["HOME"] = home       # PySPH's and compyle's module caches live under ~
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    out_dir = args.output_dir or os.path.join(tmp.name, "output")

    import numpy as np
    import pysph
    from compyle.config import get_config

    DamBreak = make_app(args, sc, t_end)
    app = DamBreak(fname=f"dam_break_{args.scheme}", output_dir=out_dir)
    pysph_argv = ["-d", out_dir, "--tf", repr(t_end), "--pfreq", str(1 << 30), "-q",
                  "--no-openmp"]
    t0 = time.perf_counter()
    app.setup(pysph_argv)
    compile_s = time.perf_counter() - t0
    solver = app.solver
    app._sample(0.0)
    app.next_sample = args.sample_dt
    status = "completed"
    t1 = app.step_wall_start = time.perf_counter()
    try:
        app.solve()
    except Exception as exc:   # noqa: BLE001  (recorded in the result, not hidden)
        status = f"{type(exc).__name__}: {exc}"
    solve_s = time.perf_counter() - t1
    wall_s = solve_s - app.callback_s
    t_reached = float(solver.t)
    if app.fault is not None:
        status = app.fault
    elif status == "completed" and t_reached < t_end - 1e-6:
        status = f"stopped at t = {t_reached:.4f} s"
    fluid, boundary = app.particles[0], app.particles[1]
    iters = app.iterations
    tolerance = getattr(app.scheme, "tolerance", None)
    name = f"PySPH {pysph.__version__} {SCHEME_NAMES[args.scheme]}"
    if args.scheme == "wcsph" and args.no_delta_sph:
        name += " (no delta-SPH)"
    courant = (args.courant if args.courant is not None
               else 0.125 if args.scheme == "sisph" else float(solver.cfl))
    dt_rule = {"sisph": "fixed dt = 0.125 h / sqrt(2 g H)",
               "iisph": "adaptive, PySPH's cfl (0.3) times min(h / 2|u|, sqrt(h / 2|a|)), "
                        "from 0.125 h / sqrt(2 g H)",
               "wcsph": "adaptive, PySPH's cfl (0.3) on its sound-speed and force limits, "
                        "50 damped steps from 0.125 h / c0"}[args.scheme]
    if args.courant is not None:
        dt_rule = "jsph's: min(C dx / |u|max, 0.25 sqrt(h / |a|max), dt_max)"
    result = dict(
        name=name, scheme=args.scheme, code="PySPH", version=pysph.__version__,
        dx=sc["dx"], n_particles=int(fluid.get_number_of_particles()
                                     + boundary.get_number_of_particles()),
        n_fluid=int(fluid.get_number_of_particles()),
        n_wall=int(boundary.get_number_of_particles()), wall_layers=app.layers,
        column_width=cells(sc["column_width"], sc["dx"]) * sc["dx"],
        kernel=type(solver.kernel).__name__, h_over_dx=sc["kappa"], c0=app.c0,
        tolerance=tolerance, courant=courant, dt_rule=dt_rule, dt_initial=app.dt0,
        dt_range=app.dt_range if app.dt_range[1] > 0 else None,
        t_end=t_end, t_reached=t_reached, status=status,
        wall_s=wall_s, wall_per_sim_s=wall_s / max(t_reached, 1e-12), compile_s=compile_s,
        callback_s=app.callback_s, steps=int(solver.count),
        pressure_iterations_mean=float(np.mean(iters)) if iters else None,
        pressure_iterations_max=int(np.max(iters)) if iters else None,
        peak_memory_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        openmp=bool(get_config().use_openmp), cold_compile=args.cache_dir is None,
        front_definition=(f"largest x of a fluid particle with >= {FRONT_MIN_NEIGHBORS} fluid "
                          "neighbours within 2 kappa dx, plus dx/2 (as jsph)"),
        front=app.front, column_height=app.height)
    tmp.cleanup()
    print(json.dumps(result), flush=True)


if __name__ == "__main__":
    main()
