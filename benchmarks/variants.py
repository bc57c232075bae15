"""Run dam-break variants and print one line of stability/accuracy measures per variant.

Usage: python benchmarks/variants.py T_END "" "solver.source=divergence_free" "physics.kappa=1.2,scene.dx=0.004"
Each argument is a comma-separated list of --set overrides applied to the default config
(the empty string is the default). Columns: final time, fault, steps, wall time, interior
free-surface flags before the impact (t < 0.26 s) and overall, interior particles below the
density threshold before the impact, max interior density error before the impact, max/mean
spray fraction, CG iterations mean/max, pressure range, max and final energy over E0.
"""
import sys
from jsph import config, scenes, rollout
t_end = float(sys.argv[1])
for ov in sys.argv[2:]:
    ovs = ov.split(",") if ov else []
    cfg = config.from_dict(config.apply_overrides({}, ovs))
    sc = scenes.build(cfg)
    final, traj = rollout.simulate(sc, t_end=t_end, frame_interval=0.01, progress=False, raise_on_fault=False)
    s = traj.series; t = s['time']
    pre = t < 0.26
    E = s['kinetic_energy'] + s['potential_energy']
    print(f"{ov:60s} t={float(final.time):.3f} fault='{traj.fault_message[:40]}' steps={traj.steps} wall={traj.wall_time_s:.0f}s "
          f"intpre={s['n_interior_flagged'][pre].max()} lowpre={s['n_interior_low_density'][pre].max()} intall={s['n_interior_flagged'].max()} "
          f"derr_pre={s['density_error'][pre].max():.3f} spray={s['spray_fraction'].max():.3f} spray_mean={s['spray_fraction'].mean():.3f} "
          f"cg={s['cg_iterations'].mean():.0f}/{s['cg_iterations'].max()} p=[{s['min_pressure'].min():.0f},{s['max_pressure'].max():.0f}] Emax/E0={E.max()/E[0]:.4f} Eend/E0={E[-1]/E[0]:.3f}", flush=True)
