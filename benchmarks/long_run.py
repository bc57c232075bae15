"""The long run: the dam break (configs/dam_break.toml) to t = 10 s, and what is left of it.

Usage:  python benchmarks/long_run.py [--t-end 10] [--set KEY=VALUE ...] [--preset NAME]
                                      [--json docs/long_run.json]
                                      [--doc docs/stability.md] [--render] [--plunge]

Runs the default dam break to ``--t-end`` (frames every 0.05 s) and measures, against the
targets of the stability issue (:data:`TARGETS`):

* faults: none;
* energy injection: the total energy E = kinetic + potential (over the bed) never rises above
  its running minimum by more than 1e-3 E0 (``energy_rise_max``, with its time);
* volume: |V/V0 - 1| within 1 % after the first second (``volume_error_after_1s``);
* clustering: the closest pair of water particles, every step, >= 0.4 dx (``closest_pair_min``
  from the rollout's per-step ``closest_pair`` series, with its time, and the time the run
  spends below the target), and per frame (``closest_pair_frames_min``, with the height of
  the worst frame's pair);
* the sloshing that remains: the energy above still water ``E - E_rest`` (``E_rest`` the
  potential energy of the same water at rest as a flat layer, measured on the start lattice
  laid flat) as a fraction of the released energy ``E0 - E_rest`` at 2, 5 and 10 s, its decay
  rate (a straight fit of ``log(E - E_rest)`` over t >= 3 s) against the viscous decay of the
  tank's first sloshing mode (wavenumber ``k = pi / L``, depth ``d`` of the still layer):
  ``4 nu k^2`` in energy from the bulk viscosity ``nu``, the same with the artificial viscosity's
  ``nu + alpha c_s h / 8`` (an upper bound: it acts only between approaching pairs), and
  ``2 k sqrt(nu omega / 2) / sinh(2 k d)`` from a no-slip bed's boundary layer.

It also runs the first ``ATTRIBUTION_T_END`` s with and without shifting (where the energy rise
at the impact comes from) and counts the close pairs at the worst and the last frame (how many
are two particles at P = 0, side by side, and at what heights). Writes ``docs/long_run.json``,
``docs/long_run.png`` and the blocks ``long-run`` and ``long-run-diagnosis`` of
docs/stability.md (``--render`` rewrites the figure and the blocks from the JSON).
``--plunge`` steps through the plunging wave instead (:func:`plunge`: which particles make the
volume transient, what the closest pair's rows are) into ``docs/long_run_plunge.json`` and the
block ``long-run-plunge``.
``--preset NAME`` runs with an accuracy preset into ``docs/long_run_NAME.json`` only (compared
with the default by ``benchmarks/presets.py``).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "dam_break.toml"
TARGETS = {"energy_rise_max": 1e-3, "volume_error_after_1s": 0.01, "closest_pair_min": 0.4}
REPORT_TIMES = (2.0, 5.0, 10.0)
FIT_FROM = 3.0
ATTRIBUTION_T_END = 0.6


def closest_pairs(positions: np.ndarray, dx: float) -> tuple[np.ndarray, np.ndarray]:
    """Per frame: the smallest distance between two moving particles in dx, and the mean
    height of that pair (m). ``positions`` [F, M, 2]."""
    dmin, height = [], []
    iu = np.triu_indices(positions.shape[1], 1)
    for r in positions:
        d = np.linalg.norm(r[:, None, :] - r[None, :, :], axis=-1)[iu]
        k = int(np.argmin(d))
        dmin.append(d[k] / dx)
        height.append(0.5 * (r[iu[0][k], 1] + r[iu[1][k], 1]))
    return np.asarray(dmin), np.asarray(height)


def block_min(t: np.ndarray, values: np.ndarray, bins: int = 2000) -> dict:
    """A per-step series cut to at most ``bins`` points for the figure, keeping each bin's
    smallest value (so no dip is lost): ``{"step_t", "closest_pair_steps"}``."""
    edges = np.linspace(0, len(t), min(bins, len(t)) + 1).astype(int)
    keep = [lo + int(np.argmin(values[lo:hi])) for lo, hi in zip(edges[:-1], edges[1:]) if hi > lo]
    return dict(step_t=t[keep], closest_pair_steps=values[keep])


def close_pairs(position: np.ndarray, pressure: np.ndarray, dx: float, below=0.3) -> dict:
    """The pairs of moving particles closer than ``below`` dx in one frame: how many, how many
    of them are two particles at P = 0 (Dirichlet rows: free-floating clusters), and
    how many lie along the horizontal (|cos| of the pair's direction > 0.9)."""
    d = np.linalg.norm(position[:, None] - position[None], axis=-1)
    a, b = np.nonzero(np.triu(d < below * dx, 1))
    direction = (position[b] - position[a]) / d[a, b][:, None]
    return dict(n=int(len(a)), both_at_zero_pressure=int(np.sum((pressure[a] == 0)
                                                                  & (pressure[b] == 0))),
                horizontal=int(np.sum(np.abs(direction[:, 0]) > 0.9)),
                heights_m=[float(0.5 * (position[i, 1] + position[j, 1])) for i, j in zip(a, b)])


def energy_attribution(t_end: float, overrides: list[str], preset=None) -> list[dict]:
    """The first impact with and without shifting: the largest rise of the total energy above
    its running minimum (E0) and when, and E/E0 at the end."""
    import jsph
    from jsph import config, scenes
    out = []
    for extra in ([], ["solver.shifting=0.0"]):
        cfg = config.load(CONFIG, [f"time.t_end={t_end!r}", "time.frame_interval=0.05",
                                   "output.snapshot_times=[]", *overrides, *extra],
                          preset=preset)
        _, traj = jsph.simulate(scenes.build(cfg), progress=False, raise_on_fault=False)
        s = traj.series
        e = np.asarray(s["kinetic_energy"], float) + np.asarray(s["potential_energy"], float)
        rise = e - np.minimum.accumulate(e)
        k = int(np.argmax(rise))
        out.append(dict(shifting=cfg.solver.shifting, rise=float(rise[k] / e[0]),
                        rise_time_s=float(s["time"][k]), end=float(e[-1] / e[0])))
    return out


def sloshing_rates(cfg, scene) -> dict:
    """Viscous energy-decay rates (1/s) of the first sloshing mode of the still layer."""
    st = scene.static
    width = float(cfg.scene.tank_width)
    depth = st.n_moving * st.dx**2 / width
    g = float(scene.params.gravity)
    k = math.pi / width
    omega = math.sqrt(g * k * math.tanh(k * depth))
    nu = float(scene.params.nu)
    h = float(scene.params.kappa) * st.dx
    nu_av = float(scene.params.art_visc) * float(scene.params.sound_speed) * h / 8.0
    return dict(depth_m=depth, k=k, omega=omega, period_s=2 * math.pi / omega,
                bulk_nu=4 * nu * k**2, bulk_nu_av=4 * (nu + nu_av) * k**2, nu_av=nu_av,
                bed_layer_nu=2 * k * math.sqrt(nu * omega / 2) / math.sinh(2 * k * depth))


def measure(t_end: float, overrides: list[str], preset: str | None = None) -> dict:
    import jsph
    from jsph import config, scenes
    from jsph.io import revision
    cfg = config.load(CONFIG, [f"time.t_end={t_end!r}", "time.frame_interval=0.05",
                               "output.snapshot_times=[]", *overrides], preset=preset)
    scene = scenes.build(cfg)
    clock = time.perf_counter()
    _, traj = jsph.simulate(scene, progress=True, raise_on_fault=False)
    wall = time.perf_counter() - clock
    st = scene.static
    s = traj.series
    t = np.asarray(s["time"])
    e = np.asarray(s["kinetic_energy"], float) + np.asarray(s["potential_energy"], float)
    frames = traj.stacked_frames()
    p0 = np.asarray(frames["position"][0][:st.n_moving], float)
    mass = np.asarray(scene.particles.mass[:st.n_moving], float)
    g = float(scene.params.gravity)
    # E0 over the bed (y = 0 at the bed surface: the potential energy as the series has it)
    e0 = float(e[0])
    rest = sloshing_rates(cfg, scene)
    # the same particles laid flat over the whole tank: rows of the start lattice spacing
    per_row = int(round(cfg.scene.tank_width / st.dx))
    rows = np.arange(st.n_moving) // per_row
    y_rest = p0[:, 1].min() + rows * st.dx
    e_rest = float(np.sum(mass * g * y_rest))
    rise = e - np.minimum.accumulate(e)
    k_rise = int(np.argmax(rise))
    vol = np.asarray(s["volume"], float) / float(s["volume"][0]) - 1.0
    late = t >= 1.0
    ft = np.asarray(frames["t"])
    dmin, height = closest_pairs(np.asarray(frames["position"][:, :st.n_moving], float), st.dx)
    above = (e - e_rest) / (e0 - e_rest)
    fit = (t >= FIT_FROM) & (e - e_rest > 0)
    rate = float(-np.polyfit(t[fit], np.log(e[fit] - e_rest), 1)[0]) if fit.sum() > 10 else None
    worst = int(np.argmin(dmin))
    cp = np.asarray(s["closest_pair"], float)
    k_cp = int(np.argmin(cp))
    below = cp < TARGETS["closest_pair_min"]
    dt_steps = np.asarray(s["dt"], float)
    pressures = np.asarray(frames["pressure"][:, :st.n_moving], float)
    positions = np.asarray(frames["position"][:, :st.n_moving], float)
    stride = max(1, len(t) // 2000)
    return dict(
        config=str(CONFIG.relative_to(ROOT)), overrides=overrides, preset=preset,
        revision=revision(ROOT),
        t_end=t_end, dx=st.dx,
        n_moving=st.n_moving, status="completed" if traj.completed and traj.fault == 0 else
        (traj.fault_message or "stopped"), t_reached=float(traj.final.time), steps=traj.steps,
        wall_time_s=wall, e0_J=e0, e_rest_J=e_rest,
        energy_rise_max=float(rise[k_rise] / e0), energy_rise_time_s=float(t[k_rise]),
        volume_error_after_1s=float(np.max(np.abs(vol[late]))) if late.any() else None,
        volume_error_max=float(np.max(np.abs(vol))),
        closest_pair_min=float(cp[k_cp]), closest_pair_time_s=float(t[k_cp]),
        closest_pair_steps_below=int(np.sum(below)),
        closest_pair_time_below_s=float(np.sum(dt_steps[below])),
        closest_pair_frames_min=float(dmin[worst]), closest_pair_frames_time_s=float(ft[worst]),
        closest_pair_height_m=float(height[worst]),
        closest_pair_at={f"{tr:g}": float(np.interp(tr, ft, dmin)) for tr in (1, 2, 3, 5, 9, 10)
                         if tr <= ft[-1]},
        sloshing_fraction={f"{tr:g}": float(np.interp(tr, t, above)) for tr in REPORT_TIMES
                           if tr <= t[-1]},
        sloshing_decay_rate=rate, viscous=rest,
        close_pairs_worst=close_pairs(positions[worst], pressures[worst], st.dx),
        close_pairs_end=close_pairs(positions[-1], pressures[-1], st.dx),
        attribution=energy_attribution(ATTRIBUTION_T_END, overrides, preset),
        curves=dict(t=t[::stride], energy_above_rest=above[::stride], volume=vol[::stride],
                    frame_t=ft, closest_pair=dmin, **block_min(t, cp)))


def verdicts(r: dict) -> dict:
    """Each target: (measured, target, met)."""
    out = {"no fault": (r["status"], "completed", r["status"] == "completed")}
    for key, target in TARGETS.items():
        v = r[key]
        met = v is not None and (v >= target if key == "closest_pair_min" else v <= target)
        out[key] = (v, target, met)
    return out


def _pct(v) -> str:
    return "n/a (t_end < 1 s)" if v is None else f"{v:.2%}"


def block(r: dict) -> str:
    v = verdicts(r)
    vis = r["viscous"]
    lines = [f"`python benchmarks/long_run.py`: `{r['config']}` to t = {r['t_end']:g} s "
             f"(dx = {r['dx']:g} m, {r['n_moving']} water particles): {r['status']} at "
             f"t = {r['t_reached']:.3f} s after {r['steps']} steps.", "",
             "| target | measured | required | met |", "|---|---|---|---|",
             f"| no fault | {r['status']} | completed | {'yes' if v['no fault'][2] else 'no'} |",
             f"| energy rise above its running minimum (E0) | {r['energy_rise_max']:.2e} at "
             f"t = {r['energy_rise_time_s']:.2f} s | <= {TARGETS['energy_rise_max']:g} | "
             f"{'yes' if v['energy_rise_max'][2] else 'no'} |",
             f"| volume error after 1 s | {_pct(r['volume_error_after_1s'])} | <= "
             f"{TARGETS['volume_error_after_1s']:.0%} | "
             f"{'yes' if v['volume_error_after_1s'][2] else 'no'} |",
             f"| closest pair, every step (dx) | {r['closest_pair_min']:.2f} at t = "
             f"{r['closest_pair_time_s']:.2f} s | >= "
             f"{TARGETS['closest_pair_min']:g} | {'yes' if v['closest_pair_min'][2] else 'no'} |",
             "", f"The closest pair is below {TARGETS['closest_pair_min']:g} dx in "
             f"{r['closest_pair_steps_below']} of {r['steps']} steps "
             f"({r['closest_pair_time_below_s']:.3f} s in all). At the frames (every 0.05 s) "
             f"it is at least {r['closest_pair_frames_min']:.2f} dx (t = "
             f"{r['closest_pair_frames_time_s']:.2f} s, y = {r['closest_pair_height_m']:.3f} m); "
             "at " + ", ".join(f"{k} s: {x:.2f}" for k, x in r["closest_pair_at"].items())
             + ".", "",
             "Energy above still water, as a fraction of the released energy: " + ", ".join(
                 f"{k} s: {x:.2%}" for k, x in r["sloshing_fraction"].items()) + "."]
    if r["sloshing_decay_rate"] is not None:
        lines += ["", f"It decays at {r['sloshing_decay_rate']:.3f} 1/s in energy (straight fit "
                  f"of log(E - E_rest) over t >= {FIT_FROM:g} s). The tank's first sloshing "
                  f"mode (still depth {vis['depth_m']:.3f} m, period {vis['period_s']:.2f} s) "
                  f"decays at {vis['bulk_nu']:.1e} 1/s from the bulk viscosity, "
                  f"{vis['bed_layer_nu']:.1e} 1/s from a no-slip bed's boundary layer, and at "
                  f"most {vis['bulk_nu_av']:.3f} 1/s with the artificial viscosity "
                  f"(nu_av = {vis['nu_av']:.1e} m^2/s) acting everywhere: the measured rate is "
                  f"{r['sloshing_decay_rate'] / vis['bed_layer_nu']:.0f} times the bed layer's "
                  f"and {r['sloshing_decay_rate'] / vis['bulk_nu_av']:.0%} of that bound, so "
                  "the sloshing is damped by the artificial viscosity, not by the water's."]
    return "\n".join(lines) + "\n"


def diagnosis(r: dict) -> str:
    """The block ``long-run-diagnosis``: where the energy rise and the clustering come from."""
    on, off = r["attribution"]
    w, e = r["close_pairs_worst"], r["close_pairs_end"]
    energy = (f"* Energy: to t = {ATTRIBUTION_T_END:g} s, with shifting (A = {on['shifting']:g}) "
              f"the largest rise above the running minimum is {on['rise']:.2e} E0 at t = "
              f"{on['rise_time_s']:.2f} s (E = {on['end']:.4f} E0 at the end); with shifting "
              f"off it is {off['rise']:.2e} E0 at t = {off['rise_time_s']:.2f} s (E = "
              f"{off['end']:.4f} E0). ")
    if abs(on["rise"] - off["rise"]) <= 0.1 * off["rise"]:
        energy += ("The rise is the same without shifting, so the shifting does not cause it; "
                   "its source is not attributed here.")
    elif on["rise"] > off["rise"]:
        energy += ("Shifting displaces particles at fixed velocity, so a net upward displacement "
                   "is potential energy that no force paid for; the difference between the two "
                   "rises is that part.")
    else:
        energy += ("The run with shifting rises less; what makes the rise without it is not "
                   "attributed here.")
    if w["n"] == 0:
        cluster = (f"* Clustering: no frame has a pair closer than 0.3 dx; the closest pair of "
                   f"the frames, {r['closest_pair_frames_min']:.2f} dx, is at t = "
                   f"{r['closest_pair_frames_time_s']:.2f} s, y = "
                   f"{r['closest_pair_height_m']:.3f} m.")
    else:
        cluster = (f"* Clustering: at the closest frame (t = "
                   f"{r['closest_pair_frames_time_s']:.2f} s) "
                   f"{w['n']} pairs are closer than 0.3 dx, {w['both_at_zero_pressure']} of them "
                   f"two particles at P = 0 and {w['horizontal']} along the horizontal, at "
                   f"heights {min(w['heights_m']):.3f}-{max(w['heights_m']):.3f} m; at t = "
                   f"{r['t_reached']:.2f} s {e['n']} pairs, {e['both_at_zero_pressure']} at "
                   f"P = 0, {e['horizontal']} horizontal.")
    return energy + "\n" + cluster + "\n"


def figure(r: dict, path: Path):
    from jsph.plotting import _plt
    plt = _plt()
    c = r["curves"]
    fig, ax = plt.subplots(1, 3, figsize=(12, 3.2), constrained_layout=True)
    t = np.asarray(c["t"])
    above = np.asarray(c["energy_above_rest"], float)
    ax[0].semilogy(t, np.where(above > 0, above, np.nan), lw=0.8, label="jsph")
    if r["sloshing_decay_rate"] is not None:
        t0 = FIT_FROM
        a0 = float(np.interp(t0, t, above))
        for key, label in (("bulk_nu_av", "viscous, nu + nu_av"), ("bed_layer_nu", "no-slip bed")):
            ax[0].semilogy(t[t >= t0], a0 * np.exp(-r["viscous"][key] * (t[t >= t0] - t0)), "--",
                           lw=0.8, label=label)
    ax[0].set(xlabel="t (s)", ylabel="(E - E_rest) / (E0 - E_rest)")
    ax[0].legend(fontsize=7)
    ax[1].plot(t, 100 * np.asarray(c["volume"], float), lw=0.8)
    ax[1].set(xlabel="t (s)", ylabel="V/V0 - 1 (%)")
    if "step_t" in c:
        ax[2].plot(c["step_t"], c["closest_pair_steps"], lw=0.6, color="0.6",
                   label="every step (min per bin)")
    ax[2].plot(c["frame_t"], c["closest_pair"], lw=0.8, label="frames, every 0.05 s")
    ax[2].legend(fontsize=7)
    ax[2].axhline(TARGETS["closest_pair_min"], color="k", ls=":", lw=0.8)
    ax[2].set(xlabel="t (s)", ylabel="closest pair (dx)")
    fig.suptitle(f"dam break to {r['t_end']:g} s", fontsize=9)
    fig.savefig(path, dpi=110)
    plt.close(fig)


#: the plunge diagnosis (:func:`plunge`): the run to PLUNGE_T_END with frames every each of
#: PLUNGE_FRAMES s. The frame times clip the time step, so each is the same scheme on a
#: trajectory that differs from the others by round-off from the first clipped step on.
PLUNGE_T_END = 1.5
PLUNGE_FRAMES = (0.05, 0.02, 0.01)


def stage_stepper(static, params):
    """A jitted step ``(particles, t_stop) -> (particles, view)`` through the stages of
    :func:`jsph.step.make_step`, exposing what the plunge diagnosis reads: the complete-support
    set of the volume diagnostic (``full``), sigma^{n+1}/sigma0, the free-surface flags at r*,
    the rows next to the surface (not shifted), the new pressure, which rows take the
    symmetric pressure gradient (the difference form has no mutual repulsion), and the
    volume diagnostic's number density (to check the replay against the rollout's series)."""
    import jax

    from jsph import neighbors, schemes
    from jsph import step as S
    from jsph.physics import pressure
    scheme = schemes.get(static.scheme)
    walls = scheme.walls(static)
    m = static.n_moving
    grid = neighbors.make_grid(static.domain_lo, static.domain_hi, static.cutoff)

    @jax.jit
    def one(p, t_stop):
        p = S.phase_properties(p, params, static.fluid_mass, static.fluid_rest_density)
        nb = neighbors.build(p.position, n_rows=m, cutoff=static.cutoff, grid=grid,
                             capacity=static.capacity, cell_capacity=static.cell_capacity)
        dt = S.time_step(p, params, static, t_stop)
        pr = S.predict(p, nb, params, static, dt)
        st = S.predicted_state(pr, p, nb, params, static, scheme, walls)
        p_new, solve = S.pressure_solve(st, pr, p.pressure[:m], params, static, scheme)
        u = S.correct(st, pr, p_new, params, static, scheme, walls)
        mv = S.move_and_shift(pr, st, u, p, nb, params, static, walls)
        new = S.advance_particles(p, pr, mv, p_new, static)
        info = S.step_info(pr, st, solve, mv, p_new, new, nb)
        marks = st.surface
        return new, dict(full=S.complete_support(marks, mv), sigma=mv.sigma / pr.sigma0,
                         free_surface=marks.free_surface, near_surface=mv.near_surface,
                         pressure=p_new,
                         symmetric=pressure.symmetric_rows(st.pairs, marks, p_new, pr.mass),
                         position=new.position[:m],
                         number_density=info.interior_number_density)
    return one


def plunge(overrides=()) -> dict:
    """The volume transient and the closest pair of the plunging wave (docs/stability.md,
    "What the long run shows, and what is left"): the default to :data:`PLUNGE_T_END` with
    frames every :data:`PLUNGE_FRAMES` s, each member's volume error after 1 s and closest
    pair; then, on each member, the step of the largest one-step rise of the volume error and
    the step of the closest pair, stepped again one at a time from the frame before: which
    particles joined the volume diagnostic's complete-support set and what they are, and what
    the closest pair's two rows are."""
    import jsph
    from jsph import config, scenes
    members = []
    for frame in PLUNGE_FRAMES:
        base = [f"time.frame_interval={frame!r}", "output.snapshot_times=[]", *overrides]
        cfg = config.load(CONFIG, [f"time.t_end={PLUNGE_T_END!r}", *base])
        _, traj = jsph.simulate(scenes.build(cfg), progress=False, raise_on_fault=False)
        s = traj.series
        t = np.asarray(s["time"], float)
        vol = np.asarray(s["volume"], float) / float(s["volume"][0]) - 1.0
        cp = np.asarray(s["closest_pair"], float)
        late = t >= 1.0
        jump = np.diff(vol, prepend=vol[0])
        k_jump = int(np.argmax(np.where(t >= 0.5, jump, -np.inf)))
        k_cp = int(np.argmin(cp))
        rec = dict(frame=frame, status=traj.fault_message or "completed", steps=traj.steps,
                   volume_error_after_1s=float(np.max(np.abs(vol[late]))),
                   closest_pair=float(cp[k_cp]), closest_pair_t=float(t[k_cp]),
                   steps_below=int(np.sum(cp < TARGETS["closest_pair_min"])),
                   jump=float(jump[k_jump]), jump_t=float(t[k_jump]),
                   volume_before=float(vol[k_jump - 1]), volume_after=float(vol[k_jump]))
        volume = np.asarray(s["volume"], float)
        rec["jump_step"] = _jump_step(_replay(base, frame, t, volume, k_jump))
        rec["pair_step"] = _pair_step(_replay(base, frame, t, volume, k_cp))
        members.append(rec)
    from jsph.io import revision
    return dict(revision=revision(ROOT), t_end=PLUNGE_T_END, config=str(CONFIG.relative_to(ROOT)),
                overrides=list(overrides), members=members)


def _replay(base, frame, t, volume, k):
    """``(prev, cur, dx)``: views of series steps ``k - 1`` and ``k``, stepped from the last
    frame before ``t[k - 1]`` with the run's frame times as the steps' ``t_stop`` (they set
    the step); the replayed step's time and volume must match the series' ``t``, ``volume``
    (else the views are None)."""
    import jax.numpy as jnp

    import jsph
    from jsph import config, rollout, scenes
    t0 = math.floor(float(t[k - 1]) / frame - 1e-6) * frame
    cfg = config.load(CONFIG, [f"time.t_end={t0!r}", *base])
    scene = scenes.build(cfg)
    _, traj = jsph.simulate(scene, progress=False, raise_on_fault=False)
    p = traj.final
    eps = rollout.time_tolerance(p.position.dtype, PLUNGE_T_END)
    targets = rollout.frame_times(0.0, PLUNGE_T_END, frame, eps)
    one = stage_stepper(traj.static, scene.params)
    views = []
    for _ in range(k + 1 - traj.steps):
        t_stop = next(x for x in targets if x > float(p.time) + eps)
        p, view = one(p, jnp.asarray(t_stop, p.time.dtype))
        views.append(view)
    dx = traj.static.dx
    if len(views) < 2:
        return None, None, dx
    prev, cur = ({n: np.asarray(v) for n, v in w.items()} for w in views[-2:])
    replayed = traj.static.n_moving / float(cur["number_density"])
    if abs(float(p.time) - float(t[k])) > 1e-6 or abs(replayed / volume[k] - 1.0) > 1e-5:
        return None, None, dx
    return prev, cur, dx


def _jump_step(replay):
    prev, cur, _ = replay
    if cur is None:
        return None
    joined = cur["full"] & ~prev["full"]
    left = prev["full"] & ~cur["full"]
    sig, p = cur["sigma"][joined], cur["pressure"][joined]
    return dict(joined=int(joined.sum()), left=int(left.sum()),
                set_before=int(prev["full"].sum()), set_after=int(cur["full"].sum()),
                joined_sigma_min=float(sig.min()) if sig.size else None,
                joined_sigma_median=float(np.median(sig)) if sig.size else None,
                joined_pressure_min=float(p.min()) if p.size else None,
                joined_pressure_max=float(p.max()) if p.size else None,
                joined_were_next_to_surface=int(np.sum(prev["near_surface"][joined])),
                unflagged=int(np.sum(prev["free_surface"] & ~cur["free_surface"])),
                centre=cur["position"][joined].mean(axis=0).tolist() if sig.size else None)


def _pair_step(replay):
    _, cur, dx = replay
    if cur is None:
        return None
    r = cur["position"]
    d = np.linalg.norm(r[:, None] - r[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    i, j = np.unravel_index(int(np.argmin(d)), d.shape)
    pair = [int(i), int(j)]
    return dict(distance=float(d[i, j] / dx), height=float(r[pair, 1].mean()),
                x=float(r[pair, 0].mean()),
                free_surface=int(cur["free_surface"][pair].sum()),
                not_shifted=int(np.sum(cur["near_surface"][pair] & ~cur["free_surface"][pair])),
                negative_pressure=int(np.sum(cur["pressure"][pair] < 0.0)),
                difference_form=int(np.sum(~cur["symmetric"][pair])),
                pressures=cur["pressure"][pair].tolist())


def plunge_block(r: dict) -> str:
    """The block ``long-run-plunge``."""
    frames = ", ".join(f"{m['frame']:g}" for m in r["members"])
    lines = [f"`python benchmarks/long_run.py --plunge`: `{r['config']}` to t = {r['t_end']:g} s, "
             f"{len(r['members'])} trajectories of the same scheme (frames every "
             f"{frames} s: the frame times clip "
             f"the time step, so they part by round-off), commit {r['revision']}.", "",
             "| frames every (s) | volume error after 1 s | largest one-step rise (t) | "
             "particles joining the complete-support set | their sigma/sigma0 (min, median) | "
             "their pressure (Pa) | closest pair (dx, t) | steps below 0.4 dx | "
             "closest pair's rows: not shifted / P < 0 / difference form |",
             "|---|---|---|---|---|---|---|---|---|"]
    for m in r["members"]:
        j, q = m["jump_step"], m["pair_step"]
        jump = (f"{j['joined']} of {j['set_after']} ({j['joined_were_next_to_surface']} were "
                f"next to the surface the step before; {j['unflagged']} surface flags cleared)"
                if j else "not replayed")
        sig = f"{j['joined_sigma_min']:.2f}, {j['joined_sigma_median']:.2f}" if j and j["joined"] else "-"
        pres = (f"{j['joined_pressure_min']:.0f} to {j['joined_pressure_max']:.0f}"
                if j and j["joined"] else "-")
        rows = (f"{q['not_shifted']} / {q['negative_pressure']} / {q['difference_form']} "
                f"(y = {q['height']:.3f} m)" if q else "not replayed")
        lines.append(f"| {m['frame']:g} | {_pct(m['volume_error_after_1s'])} | "
                     f"+{_pct(m['jump'])} ({m['jump_t']:.3f} s) | {jump} | {sig} | {pres} | "
                     f"{m['closest_pair']:.2f} ({m['closest_pair_t']:.3f} s) | "
                     f"{m['steps_below']} | {rows} |")
    lines += ["", "The complete-support set is the volume diagnostic's (geometrically interior at "
              "r* and no free-surface neighbour at r^{n+1}; `jsph.diagnostics.volume`). A row "
              "next to the surface is not shifted (`jsph.physics.shifting`); a row at P < 0 "
              "takes the difference form of the pressure gradient (`jsph.physics.pressure`)."]
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-end", type=float, default=10.0)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--json", default=str(ROOT / "docs" / "long_run.json"))
    ap.add_argument("--doc", default=str(ROOT / "docs" / "stability.md"))
    ap.add_argument("--render", action="store_true")
    ap.add_argument("--preset", default=None,
                    help="run with an accuracy preset (jsph.config.PRESETS) into "
                         "docs/long_run_<preset>.json (or --json) only: no block or figure of "
                         "the default (benchmarks/presets.py compares them)")
    ap.add_argument("--plunge", action="store_true",
                    help="the plunging wave's volume transient and closest pair, stepped "
                         "through (docs/long_run_plunge.json, block long-run-plunge)")
    args = ap.parse_args(argv)
    from jsph.io import refresh_block, write_json
    json_path = Path(args.json)
    if args.plunge:
        path = ROOT / "docs" / "long_run_plunge.json"
        print(refresh_block(path, args.doc, "long-run-plunge", plunge_block,
                            None if args.render else lambda: plunge(args.set)))
        return
    if args.preset is not None:
        if args.render:
            raise SystemExit("--preset runs (no --render)")
        if args.json == str(ROOT / "docs" / "long_run.json"):
            json_path = ROOT / "docs" / f"long_run_{args.preset}.json"
        write_json(json_path, measure(args.t_end, args.set, args.preset))
        print(block(json.loads(json_path.read_text())))
        return
    text = refresh_block(json_path, args.doc, "long-run", block,
                         None if args.render else lambda: measure(args.t_end, args.set))
    text += "\n\n" + refresh_block(json_path, args.doc, "long-run-diagnosis", diagnosis)
    figure(json.loads(json_path.read_text()), json_path.with_suffix(".png"))
    print(text)


if __name__ == "__main__":
    sys.exit(main())
