#!/usr/bin/env bash
# Re-run every study whose numbers are measured on the default configuration, after a change
# of the scheme or of a default (each writes its JSON under docs/ and its marker blocks).
#
# Usage: bash benchmarks/default_studies.sh [validation|timing|long|all]   (default: all)
#
#   validation  the studies that are scored, not timed (about 1 h on 2 CPU cores):
#               long run, Buchner sensors at H/dx = 40 and 80, resolution ladder,
#               validation report (tank at rest, stratified tank, first step, seed,
#               gradients), front-speed factors, soft against hard surface, both calibrations
#   timing      the cost studies (about 1 h; run them alone on the machine, since they
#               report wall times): the chart's default-relative points, step cost, step
#               profile, step ladder, sweep throughput, gradient cost, presets table
#   long        the chart's default point at dx = 0.002 m (about 40 min), the sediment sweep
#               (about 1.5 h) and the stability map's jsph runs (about 2.6 h; its seed runs
#               are kept)
#
# Each study records the commit it ran at; docs/ blocks name it. Run from a clean checkout
# (a worktree) so that the commit recorded is the code that ran.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python}
part=${1:-all}

validation() {
    $PY benchmarks/long_run.py
    $PY benchmarks/impact_pressure.py --h-over-dx 40
    $PY benchmarks/impact_pressure.py --h-over-dx 80 --t-end 1.3
    $PY benchmarks/resolution_ladder.py
    $PY benchmarks/validation_report.py
    $PY benchmarks/front_speed.py
    $PY benchmarks/soft_surface.py
    $PY benchmarks/calibration.py
    $PY benchmarks/calibration.py --config configs/fit_beta_kappa.toml --json docs/fit_beta_kappa.json
}

timing() {
    $PY benchmarks/speed_accuracy.py --points default dx=0.016 dx=0.004 float64 cg_tol=1e-3 \
        cg_tol=1e-5 cg_tol=1e-6 cg_tol=1e-8 source=density_invariant source=divergence_free \
        courant=0.05 courant=0.2 courant=0.4 dx=0.016,cg_tol=1e-6 dx=0.016,courant=0.4
    $PY benchmarks/peers/run_peers.py --render   # PySPH on the same day: absolute times drift
    $PY benchmarks/step_cost.py 300 7 "" "solver.cg_tol=1e-6" "time.courant=0.4" \
        "time.courant=0.4,solver.skin=0.5"
    $PY benchmarks/step_profile.py
    $PY benchmarks/step_ladder.py --doc docs/performance.md
    $PY benchmarks/sweep_throughput.py
    $PY benchmarks/gradient_cost.py
    $PY benchmarks/presets.py
}

long() {
    $PY benchmarks/speed_accuracy.py --points dx=0.002 --repeats 1
    $PY benchmarks/sediment_sweep.py
    $PY benchmarks/stability.py --resume --only-scheme jsph --redo
}

case "$part" in
    validation) validation ;;
    timing) timing ;;
    long) long ;;
    all) validation; timing; long ;;
    *) echo "usage: $0 [validation|timing|long|all]" >&2; exit 2 ;;
esac
