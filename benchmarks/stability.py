"""Stability map: where the dam break holds and how it fails (c, Courant, beta, kappa, dx, scheme).

Usage:  python benchmarks/stability.py [--t-end 2.0] [--json docs/stability_map.json]
                                       [--only-dx 0.016 ...] [--only-scheme jsph]
                                       [--only-courant 0.1 ...] [--resume] [--render]
                                       [--diagnose] [--peers]

The scene is the sediment dam break (configs/dam_break_sediment.toml: the bottom quarter of the
column is sediment of density ratio c; c = 1 is plain water) with every run's neighbour list
allocated for ``solver.kappa_max = 1.5`` (the largest kappa on the map), so the members of one
batch share their shapes. The points (:func:`plan`) are not the full product of the axes
(:data:`AXES`): for each scheme (``solver.scheme``, every other setting as the default)

* at the default spacing dx = 0.008 m, the planes a user needs, c x Courant and beta x kappa
  (their union holds every one-factor line through the default in c, Courant, beta, kappa);
* dx x Courant at dx in {0.016, 0.008, 0.004} (the dx line);
* at dx = 0.016 m, the coarse map: all six planes of (c, Courant, beta, kappa) through the
  default.

Every run goes to ``--t-end`` (2 s) or its first fault. Runs that share a shape (scheme, dx and
the Courant number, which sets the list's skin) run as one batch (``jsph.sweep``, one
CPU device per core); a member's fault stops only that member. Each run's record (:func:`record`)
keeps its ``params``, ``scheme``, ``dx``, ``status`` ("completed" or the fault's name),
``t_reached`` and its numbers: the peak spray fraction, the energy rise above its running
minimum (in E0, the initial total energy over the bed), the volume error, CG iterations,
steps. Writes ``docs/stability_map.json`` (after every batch: ``--resume`` skips the batches
already there), the figures ``docs/stability_map.png`` (the user planes) and
``docs/stability_map_coarse.png`` (the coarse map), the block ``stability-map`` of README.md
(the plain-words summary of the safe region; docs/stability.md has it with the failures in
detail and the PySPH runs) and the block
``stability-runs`` of docs/stability.md. ``--render`` redraws the figures and the blocks from
the JSON. ``--only-dx``, ``--only-scheme`` and ``--only-courant`` run a part of the plan (the
rest is listed as planned and not run); each batch records the commit it measured.

``--diagnose`` runs the map's one failure of scheme ``jsph`` (beta 0.8 with kappa 1.2) alone
beside the default and each of its two factors (:func:`diagnose`) into
``docs/stability_corner.json`` and the block ``stability-corner`` of docs/stability.md.

``--peers`` runs PySPH 1.0b2's incompressible schemes (SISPH, IISPH: :data:`PEER_SCHEMES`) over
the dx x Courant slice instead, on the same scene as water (PySPH has no sediment here), each
stepped by jsph's own time-step rule at the slice's Courant number (its environment:
``benchmarks/peers/setup.sh``), into ``docs/stability_peers.json``; ``--render`` then adds
``docs/stability_peers.png`` (the slice for jsph, seed and the peers side by side) and a
line per peer scheme in docs/stability.md.
"""
from __future__ import annotations

import argparse
import itertools
import json
import os
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "dam_break_sediment.toml"
#: the map's axes (Params fields except dx, which sets the shapes)
AXES = {"c": [1.0, 2.65, 5.0, 10.0, 20.0], "courant": [0.05, 0.1, 0.2, 0.4],
        "beta": [0.8, 0.9, 0.95, 0.99], "kappa": [1.2, 1.3, 1.5], "dx": [0.016, 0.008, 0.004]}
DEFAULT = {"c": 2.65, "courant": 0.1, "beta": 0.95, "kappa": 1.3, "dx": 0.008}
SCHEMES = ("jsph", "seed")
KAPPA_MAX = 1.5
USER_PLANES = (("c", "courant"), ("beta", "kappa"), ("dx", "courant"))
COARSE_DX = 0.016
#: the region a user would choose (the stability issue's neighbourhood of the default)
USER_REGION = {"c": (1.0, 2.65), "courant": (0.05, 0.2), "beta": (0.9, 0.97), "kappa": (1.2, 1.5)}
PARAMS = ("c", "courant", "beta", "kappa")


def _plane(x: str, y: str, **fixed) -> list[dict]:
    point = {**DEFAULT, **fixed}
    return [{**point, x: vx, y: vy} for vx, vy in itertools.product(AXES[x], AXES[y])]


def plan() -> list[dict]:
    """Every run of the map: ``{scheme, dx, c, courant, beta, kappa}``, without repeats."""
    points = []
    for x, y in USER_PLANES:
        points += _plane(x, y)
    for x, y in itertools.combinations(PARAMS, 2):
        points += _plane(x, y, dx=COARSE_DX)
    unique = sorted({tuple(p[k] for k in ("dx", *PARAMS)) for p in points})
    return [dict(scheme=s, **dict(zip(("dx", *PARAMS), u))) for s in SCHEMES for u in unique]


def batches(runs: list[dict]) -> list[tuple]:
    """``((scheme, dx, courant), [run, ...])``: runs that share a shape -- the neighbour list's
    skin follows the Courant number (:func:`jsph.scenes.skin_in_dx`) -- and so a similar
    number of steps."""
    groups = {}
    for r in runs:
        groups.setdefault((r["scheme"], r["dx"], r["courant"]), []).append(r)
    return sorted(groups.items(), key=lambda kv: (-kv[0][1], kv[0][0], kv[0][2]))


def _key(r) -> tuple:
    return (r["scheme"], r["dx"], *(r["params"][k] if "params" in r else r[k] for k in PARAMS))


def status_of(fault: int) -> str:
    """"completed", or the names of the fault bits (:data:`jsph.rollout.FAULT_NAMES`)."""
    from jsph import rollout
    return "completed" if fault == 0 else rollout.describe_fault(int(fault))


def record(run: dict, traj, t_end: float) -> dict:
    """The map's entry for one member's trajectory."""
    s = traj.series
    t = np.asarray(s["time"])
    e = np.asarray(s["kinetic_energy"]) + np.asarray(s["potential_energy"])
    rise = e - np.minimum.accumulate(e)
    vol = np.asarray(s["volume"]) / float(s["volume"][0]) - 1.0
    late = t >= 1.0
    fault = 0 if traj.completed and traj.fault == 0 else int(traj.fault)
    return dict(
        params={k: run[k] for k in PARAMS}, scheme=run["scheme"], dx=run["dx"],
        status=status_of(fault), fault=fault, t_reached=float(traj.final.time),
        completed=bool(traj.completed and traj.fault == 0 and traj.final.time >= t_end - 1e-6),
        steps=int(traj.steps),
        spray_max=float(np.max(s["spray_fraction"])) if len(t) else None,
        energy_rise_max=float(np.max(rise) / e[0]) if len(t) else None,
        energy_end=float(e[-1] / e[0]) if len(t) else None,
        volume_error_max=float(np.max(np.abs(vol))) if len(t) else None,
        volume_error_after_1s=float(np.max(np.abs(vol[late]))) if late.any() else None,
        cg_mean=float(np.mean(s["cg_iterations"])) if len(t) else None,
        cg_max=int(np.max(s["cg_iterations"])) if len(t) else None,
        wall_time_s=float(traj.wall_time_s), fault_message=traj.fault_message or None)


def run_batch(key, runs: list[dict], t_end: float) -> tuple[list[dict], dict]:
    """One batch of the map (:func:`batches`) through :func:`jsph.sweep`."""
    from jsph import batch, config
    scheme, dx, courant = key
    cfg = config.at_spacing(config.load(CONFIG, [f"time.t_end={t_end!r}",
                                                 f"time.courant={courant!r}",
                                                 f"time.frame_interval={min(0.1, t_end)!r}",
                                                 f"solver.scheme={scheme!r}",
                                                 f"solver.kappa_max={KAPPA_MAX!r}",
                                                 "output.snapshot_times=[]"]), dx)
    labels = [{k: r[k] for k in PARAMS if k != "courant"} for r in runs]
    scene, params, particles, labels = batch.members(cfg, labels)
    result = batch.sweep(scene, params, particles=particles, labels=labels, progress=False)
    info = dict(scheme=scheme, dx=dx, members=len(runs), compile_time_s=result.compile_time_s,
                wall_time_s=result.wall_time_s, n_moving=int(scene.static.n_moving),
                cg_tol=cfg.solver.cg_tol)
    return [record(r, traj, t_end) for r, traj in zip(runs, result.members)], info


def _revision() -> str | None:
    """The checkout's commit (each batch records the code it measured), or None."""
    from jsph.io import revision
    return revision(ROOT)


def _selected(r: dict, only_dx, only_scheme, only_courant) -> bool:
    """Whether a run of the plan, or a run's record, is in the selection."""
    r = {**r.get("params", {}), **r}
    return ((not only_dx or r["dx"] in only_dx) and (not only_scheme or r["scheme"] in only_scheme)
            and (not only_courant or r["courant"] in only_courant))


def measure(json_path: Path, t_end: float, only_dx, resume: bool, only_scheme=None,
            only_courant=None, redo: bool = False) -> dict:
    """Run the plan's runs that are not in ``json_path`` yet (``resume``; else all) and
    are selected by ``only_*``; ``redo``: run the selected ones again even if they are in
    (after a change to the step), replacing their records and their batches'."""
    from jsph.io import _jsonable
    old = json.loads(json_path.read_text()) if resume and json_path.exists() else {}
    done = {_key(r): r for r in old.get("runs", [])} if old.get("t_end") == t_end else {}
    redone = set()
    if redo:
        redone = {(r["scheme"], r["dx"], r["params"]["courant"]) for r in done.values()
                  if _selected(r, only_dx, only_scheme, only_courant)}
        done = {k: r for k, r in done.items() if not _selected(r, only_dx, only_scheme, only_courant)}
    out = dict(config=str(CONFIG.relative_to(ROOT)), t_end=t_end, kappa_max=KAPPA_MAX,
               axes=AXES, default=DEFAULT, user_region=USER_REGION,
               runs=list(done.values()),
               batches=[b for b in old.get("batches", []) if (b["scheme"], b["dx"], b["courant"])
                        not in redone] if done else [])
    todo = [r for r in plan() if _key(r) not in done
            and _selected(r, only_dx, only_scheme, only_courant)]
    revision = _revision()
    groups = batches(todo)
    for i, (key, runs) in enumerate(groups):
        clock = time.perf_counter()
        print(f"[{i + 1}/{len(groups)}] scheme={key[0]} dx={key[1]} courant={key[2]}: "
              f"{len(runs)} runs", flush=True)
        recs, info = run_batch(key, runs, t_end)
        out["runs"] += recs
        out["batches"].append({**info, "courant": key[2], "revision": revision})
        tally = Counter(r["status"] for r in recs)
        print(f"    {time.perf_counter() - clock:.0f} s: {dict(tally)}", flush=True)
        json_path.write_text(json.dumps(_jsonable(out), indent=1) + "\n")
    return out


# ------------------------------------------------------------------------------ PySPH

#: PySPH's incompressible schemes on the dx x Courant slice, each stepped by jsph's time-step
#: rule at the slice's Courant number (benchmarks/peers/pysph_dam_break.py ``--courant``); WCSPH
#: is not on it: its step is set by its sound speed, not by the flow
PEER_SCHEMES = ("sisph", "iisph")
PEER_JSON = ROOT / "docs" / "stability_peers.json"
#: words of a peer run's stop (pysph_dam_break.py's status) -> the bit of jsph's fault word
PEER_FAULTS = (("nan", 4), ("left the domain", 2), ("time step collapsed", 32))


def peer_plan() -> list[dict]:
    """The PySPH runs of the slice: each of :data:`PEER_SCHEMES` at every dx and Courant
    (coarsest dx first, as the map's batches; at each dx the largest Courant number, the
    cheapest run, first)."""
    return [dict(scheme=s, dx=dx, courant=c) for dx in sorted(AXES["dx"], reverse=True)
            for c in sorted(AXES["courant"], reverse=True) for s in PEER_SCHEMES]


def _peer_key(r) -> tuple:
    return (r["scheme"], r["dx"], r["courant"])


def peer_record(run: dict, result: dict, t_end: float) -> dict:
    """The slice's entry for one PySPH run (``result``: pysph_dam_break.py's JSON)."""
    status = result["status"]
    fault = 0 if status == "completed" else next(
        (bit for word, bit in PEER_FAULTS if word in status.lower()), 0)
    return dict(scheme=run["scheme"], name=result["name"], dx=run["dx"], courant=run["courant"],
                status=status, fault=fault, t_reached=float(result["t_reached"]),
                completed=status == "completed" and result["t_reached"] >= t_end - 1e-6,
                steps=result["steps"], n_fluid=result["n_fluid"], dt_rule=result["dt_rule"],
                dt_range=result["dt_range"], wall_s=result["wall_s"],
                pressure_iterations_mean=result["pressure_iterations_mean"])


def _run_peers_module():
    import importlib.util
    spec = importlib.util.spec_from_file_location(
        "run_peers", ROOT / "benchmarks" / "peers" / "run_peers.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def measure_peers(json_path: Path, t_end: float, resume: bool, only_dx=None) -> dict:
    """Run the slice's PySPH runs (:func:`peer_plan`) not in ``json_path`` yet (``resume``),
    one process each, on the map's scene (water only: PySPH reads the toml's geometry and
    physics, not its sediment), compiled modules shared between runs (cold compile is not
    timed here); writes ``json_path`` after every run."""
    from jsph.io import _jsonable
    peers = _run_peers_module()
    peers.ensure_env()
    old = json.loads(json_path.read_text()) if resume and json_path.exists() else {}
    done = {_peer_key(r): r for r in old.get("runs", [])} if old.get("t_end") == t_end else {}
    out = dict(config=str(CONFIG.relative_to(ROOT)), t_end=t_end, schemes=PEER_SCHEMES,
               runs=list(done.values()))
    revision = _revision()     # each run records the commit of the script it ran
    todo = [r for r in peer_plan() if _peer_key(r) not in done
            and (not only_dx or r["dx"] in only_dx)]
    with tempfile.TemporaryDirectory(prefix="pysph_cache_") as cache:
        for i, run in enumerate(todo):
            print(f"[{i + 1}/{len(todo)}] PySPH {run['scheme']} dx={run['dx']} "
                  f"courant={run['courant']}", flush=True)
            result = peers.run_once(run["scheme"], t_end, run["dx"], config=CONFIG,
                                    courant=run["courant"], cache_dir=cache)
            out["runs"].append({**peer_record(run, result, t_end), "revision": revision})
            print(f"    {result['status']} (t = {result['t_reached']:.3f} s, "
                  f"{result['wall_s']:.0f} s)", flush=True)
            json_path.write_text(json.dumps(_jsonable(out), indent=1) + "\n")
    return out


def _peer_tally(peers: dict, scheme: str) -> tuple[list[dict], int, int]:
    """``(runs, completed, missing)`` of ``scheme`` in ``peers``: its records, how many
    completed, and how many runs of :func:`peer_plan` it does not hold."""
    rs = [r for r in peers["runs"] if r["scheme"] == scheme]
    done = {_peer_key(r) for r in rs}
    missing = sum(r["scheme"] == scheme and _peer_key(r) not in done for r in peer_plan())
    return rs, sum(r["completed"] for r in rs), missing


def peer_lines(peers: dict) -> list[str]:
    """docs/stability.md: per PySPH scheme, how many slice runs completed, how the others
    stopped."""
    lines = []
    for scheme in PEER_SCHEMES:
        rs, completed, missing = _peer_tally(peers, scheme)
        if not rs:
            continue
        bad = [r for r in rs if not r["completed"]]
        line = (f"- {rs[0]['name']} on the dx x Courant slice (jsph's time-step rule, water): "
                f"{completed} of {len(rs)} completed")
        if bad:
            line += "; " + ", ".join(
                f"dx = {r['dx']:g}, Courant {_fmt(r['courant'])}: {r['status']}"
                for r in sorted(bad, key=lambda r: (-r["dx"], r["courant"])))
        if missing:
            line += f"; {missing} of the slice not run (stopped for time)"
        lines.append(line + ".")
    return lines


# ------------------------------------------------------------------------------ summary

def _in_region(p: dict) -> bool:
    return all(lo - 1e-12 <= p[k] <= hi + 1e-12 for k, (lo, hi) in USER_REGION.items())


def _value(r, axis):
    return r["dx"] if axis == "dx" else r["params"][axis]


def safe_box(runs: list[dict]) -> dict:
    """The box of axis values around the default inside which every run completed, grown one
    axis value at a time (each axis up, then down, repeated until nothing grows) and only onto
    values the map has runs for: ``{axis: (lo, hi)}``. A greedy box, not the only one; it
    claims only the map's runs inside it (the planes), not every combination."""
    axes = (*PARAMS, "dx")
    box = {a: [AXES[a].index(DEFAULT[a])] * 2 for a in axes}

    def inside(b):  # (an axis may be listed in descending order: dx)
        return [r for r in runs if all(
            min(AXES[a][b[a][0]], AXES[a][b[a][1]]) <= _value(r, a)
            <= max(AXES[a][b[a][0]], AXES[a][b[a][1]]) for a in axes)]

    if not inside(box) or not all(r["completed"] for r in inside(box)):
        return {}
    grown = True
    while grown:
        grown = False
        for a in axes:
            for end, step in ((1, 1), (0, -1)):
                trial = {k: list(v) for k, v in box.items()}
                trial[a][end] += step
                if not 0 <= trial[a][end] < len(AXES[a]):
                    continue
                new = inside(trial)
                # grow only onto runs that exist (never vacuously) and all completed
                if len(new) > len(inside(box)) and all(r["completed"] for r in new):
                    box, grown = trial, True
    return {a: tuple(sorted((AXES[a][lo], AXES[a][hi]))) for a, (lo, hi) in box.items()}


def summary(data: dict) -> dict:
    """Counts per scheme and status; for the jsph scheme, per axis value the share of its runs
    that completed, and the failures inside the user region (a bug unless explained)."""
    runs = data["runs"]
    out = {"n_runs": len(runs), "schemes": {}}
    for scheme in SCHEMES:
        rs = [r for r in runs if r["scheme"] == scheme]
        done = [r for r in rs if r["completed"]]
        t_fail = [r["t_reached"] for r in rs if not r["completed"]]
        by_axis = {}
        for axis in (*PARAMS, "dx"):
            by_axis[axis] = {}
            for v in AXES[axis]:
                sel = [r for r in rs if (r["dx"] if axis == "dx" else r["params"][axis]) == v]
                if sel:
                    by_axis[axis][v] = (sum(r["completed"] for r in sel), len(sel))
        region = [r for r in rs if _in_region(r["params"])]
        out["schemes"][scheme] = dict(
            n=len(rs), completed=len(done), statuses=dict(Counter(r["status"] for r in rs)),
            t_fail_median=float(np.median(t_fail)) if t_fail else None,
            t_fail_max=float(np.max(t_fail)) if t_fail else None,
            by_axis=by_axis, region_runs=len(region), safe_box=safe_box(rs),
            region_failures=[r for r in region if not r["completed"]])
    return out


def _fmt(v) -> str:
    return f"{v:g}"


def readme_block(data: dict, detail: bool = False) -> str:
    """The summary of the map: counts, the user region and the safe box (README); with
    ``detail`` also the failures per axis value and by kind, and the PySPH runs
    (docs/stability.md)."""
    from jsph.io import cg_tol_note
    s = summary(data)
    j, seed = s["schemes"]["jsph"], s["schemes"]["seed"]
    revisions = sorted({b["revision"] for b in data.get("batches", []) if b.get("revision")})
    missing = not_run(data)
    lines = [f"{s['n_runs']} runs of the sediment dam break to t = {data['t_end']:g} s "
             f"(`python benchmarks/stability.py`; every run in `docs/stability_map.json`"
             + (f", measured at commit {', '.join(revisions)}" if revisions else "")
             + cg_tol_note((b["cg_tol"] for b in data.get("batches", []) if "cg_tol" in b),
                           data.get("config", ""), ROOT)
             + (f"; {len(missing)} runs of the plan at dx = {_spacings(missing)} m not run"
                if missing else "") + "):", ""]
    jsph = (f"- scheme `jsph`: {j['completed']} of {j['n']} completed; inside the region a user "
            "would choose (" + ", ".join(f"{k} {_fmt(lo)}-{_fmt(hi)}"
                                         for k, (lo, hi) in USER_REGION.items())
            + f", any dx) {j['region_runs'] - len(j['region_failures'])} of "
            f"{j['region_runs']} completed.")
    if j["safe_box"]:
        jsph += (" Every run of the map inside " + ", ".join(
            f"{k} {_fmt(lo)}" + (f"-{_fmt(hi)}" if hi != lo else "")
            for k, (lo, hi) in j["safe_box"].items()) + " completed (dx in m; a box grown from "
            "the default onto the runs the map has).")
    fails = {axis: [f"{_fmt(v)} ({n - k} of {n} failed)"
                    for v, (k, n) in j["by_axis"][axis].items() if k < n]
             for axis in (*PARAMS, "dx")}
    fails = {axis: bad for axis, bad in fails.items() if bad}
    statuses = {k: v for k, v in j["statuses"].items() if k != "completed"}
    if detail and fails:
        jsph += " Where it fails, per axis value: " + "; ".join(
            f"{axis} {', '.join(b)}" for axis, b in fails.items()) + "."
    if detail and statuses:
        jsph += " Failures: " + ", ".join(f"{v} x {k}" for k, v in statuses.items()) + "."
    seed_line = (f"- scheme `seed` (the seed paper's stages, every coefficient as `jsph`'s): "
                 f"{seed['completed']} of {seed['n']} completed")
    if seed["t_fail_median"] is not None:
        seed_line += (f"; failed runs stop at a median t = {seed['t_fail_median']:.2f} s "
                      f"(latest {seed['t_fail_max']:.2f} s)")
        if detail:
            seed_line += ": " + ", ".join(f"{v} x {k}" for k, v in seed["statuses"].items()
                                          if k != "completed")
    lines += [jsph, seed_line + "."]
    if detail:
        lines += default_by_dx(data)
    if PEER_JSON.exists():
        peer_runs = json.loads(PEER_JSON.read_text())
        if detail:
            lines += peer_lines(peer_runs)
        else:
            tallies = [_peer_tally(peer_runs, s) for s in PEER_SCHEMES]
            parts = [f"{rs[0]['name'].split()[-1]} {k} of {len(rs)} completed"
                     + (f" ({m} not run)" if m else "") for rs, k, m in tallies if rs]
            if parts:
                lines.append("- PySPH 1.0b2 on the dx x Courant slice (water, jsph's time step; "
                             "[docs/stability.md](docs/stability.md)): " + ", ".join(parts) + ".")
    peers = _peers() if detail else []
    if peers:
        lines.append("- PySPH 1.0b2 on the water dam break, each scheme with its own time-step rule "
                     "(`docs/speed_accuracy.json`, `benchmarks/peers/run_peers.py`): " + "; ".join(
                         f"{p['scheme'].upper()} at dx = {p['dx']:g} m, {p['dt_rule']}: "
                         f"{p['status']}" + (f" to {p['t_end']:g} s" if p["status"] == "completed"
                                            else "") for p in peers) + ".")
    return "\n".join(lines) + "\n"


def default_by_dx(data: dict) -> list[str]:
    """docs/stability.md: scheme jsph at the default c, Courant, beta, kappa, per dx: the
    largest energy rise above the running minimum and the largest volume error."""
    rows = sorted((r for r in data["runs"] if r["scheme"] == "jsph" and r["completed"]
                   and r.get("energy_rise_max") is not None
                   and r.get("volume_error_max") is not None
                   and all(np.isclose(r["params"][k], DEFAULT[k]) for k in PARAMS)),
                  key=lambda r: -r["dx"])
    if not rows:
        return []
    return ["- scheme `jsph` at the default c, Courant, beta and kappa, by dx: " + "; ".join(
        f"dx = {r['dx']:g} m: energy rise {r['energy_rise_max']:.1e} E0, volume error "
        f"{r['volume_error_max']:.2%}" for r in rows) + "."]


def _peers() -> list[dict]:
    """The PySPH runs of the speed issue's chart, where they were run (their status)."""
    path = ROOT / "docs" / "speed_accuracy.json"
    return json.loads(path.read_text()).get("peers", []) if path.exists() else []


def runs_table(data: dict) -> str:
    """Per batch: members, completed, statuses, wall time (docs/stability.md)."""
    rows = ["| scheme | dx (m) | Courant | runs | completed | failures | stepping (s) | commit |",
            "|---|---|---|---|---|---|---|---|"]
    for b in data["batches"]:
        rs = [r for r in data["runs"] if r["scheme"] == b["scheme"] and r["dx"] == b["dx"]
              and (b["courant"] is None or r["params"]["courant"] == b["courant"])]
        fails = Counter(r["status"] for r in rs if not r["completed"])
        rows.append(f"| {b['scheme']} | {b['dx']:g} | "
                    f"{'all' if b['courant'] is None else _fmt(b['courant'])} | {len(rs)} | "
                    f"{sum(r['completed'] for r in rs)} | "
                    f"{', '.join(f'{v} x {k}' for k, v in fails.items()) or '-'} | "
                    f"{b['wall_time_s']:.0f} | {b.get('revision') or '-'} |")
    missing = not_run(data)
    if missing:
        rows += ["", f"Planned and not run ({len(missing)}, at dx = {_spacings(missing)} m: "
                 "not reached in the time this map had on this 2-core CPU): " + "; ".join(
                     f"{r['scheme']} dx = {r['dx']:g}, c = {_fmt(r['c'])}, Courant = "
                     f"{_fmt(r['courant'])}, beta = {_fmt(r['beta'])}, kappa = "
                     f"{_fmt(r['kappa'])}" for r in missing) + "."]
    return "\n".join(rows)


def _spacings(runs: list[dict]) -> str:
    """The distinct dx of ``runs``, ascending, as "0.004, 0.008"."""
    return ", ".join(f"{d:g}" for d in sorted({r["dx"] for r in runs}))


def not_run(data: dict) -> list[dict]:
    """The runs of :func:`plan` that ``data`` does not hold (stopped for cost, or not reached)."""
    done = {_key(r) for r in data["runs"]}
    return [r for r in plan() if _key(r) not in done]


def region_table(data: dict) -> str:
    """Every failed jsph run inside the user region, with its numbers (docs/stability.md)."""
    bad = summary(data)["schemes"]["jsph"]["region_failures"]
    if not bad:
        return "No run of scheme `jsph` inside the user region failed."
    rows = ["| dx | c | Courant | beta | kappa | status | t reached (s) |",
            "|---|---|---|---|---|---|---|"]
    for r in bad:
        p = r["params"]
        rows.append(f"| {r['dx']:g} | {_fmt(p['c'])} | {_fmt(p['courant'])} | {_fmt(p['beta'])} "
                    f"| {_fmt(p['kappa'])} | {r['status']} | {r['t_reached']:.3f} |")
    return "\n".join(rows)


def render(data: dict, out_dir: Path, readme: Path, doc: Path):
    from jsph import plotting
    from jsph.io import write_marker_block
    plotting.stability_figure(data, USER_PLANES, out_dir / "stability_map.png",
                              title="user planes (dx = 0.008 m unless on the axis)")
    coarse = [(x, y) for x, y in itertools.combinations(PARAMS, 2)]
    plotting.stability_figure(data, coarse, out_dir / "stability_map_coarse.png",
                              fixed_dx=COARSE_DX, title=f"coarse map, dx = {COARSE_DX:g} m")
    if PEER_JSON.exists():
        plotting.stability_slice_figure(data, json.loads(PEER_JSON.read_text()),
                                        out_dir / "stability_peers.png")
    write_marker_block(readme, "stability-map", readme_block(data))
    write_marker_block(doc, "stability-map", readme_block(data, detail=True))
    write_marker_block(doc, "stability-runs", runs_table(data) + "\n\n" + region_table(data))


#: the corner diagnosis (:func:`diagnose`): the map's one failure of scheme jsph, beta 0.8 with
#: kappa 1.2 at dx = 0.008 m and Courant 0.1, beside the default and each factor alone
CORNER = ({"beta": 0.95, "kappa": 1.3}, {"beta": 0.8, "kappa": 1.3},
          {"beta": 0.95, "kappa": 1.2}, {"beta": 0.8, "kappa": 1.2})
#: the first impact, where the corner's runs part from the default; a run that faults is read
#: up to FAULT_MARGIN s before its fault (not its blow-up)
IMPACT_WINDOW = (0.2, 0.45)
FAULT_MARGIN = 0.05


def diagnose(t_end: float) -> dict:
    """Each :data:`CORNER` point run alone (``jsph.simulate``, the map's scene, spacing,
    Courant number and ``solver.kappa_max``) to ``t_end`` or its first fault: its status, and
    over :data:`IMPACT_WINDOW` (ending :data:`FAULT_MARGIN` before a fault) the mean number of free-surface particles, the lowest and
    highest pressure, the closest pair and the steps it spends below 0.4 dx."""
    import jsph
    from jsph import config, scenes
    out = []
    for point in CORNER:
        cfg = config.at_spacing(config.load(CONFIG, [
            f"time.t_end={t_end!r}", f"time.courant={DEFAULT['courant']!r}",
            "time.frame_interval=0.1", f"solver.kappa_max={KAPPA_MAX!r}",
            f"physics.beta={point['beta']!r}", f"physics.kappa={point['kappa']!r}",
            "output.snapshot_times=[]"]), DEFAULT["dx"])
        scene = scenes.build(cfg)
        _, traj = jsph.simulate(scene, progress=False, raise_on_fault=False)
        s = traj.series
        t = np.asarray(s["time"], float)
        fault = 0 if traj.completed and traj.fault == 0 else int(traj.fault)
        end = IMPACT_WINDOW[1] if fault == 0 else min(IMPACT_WINDOW[1],
                                                      float(traj.final.time) - FAULT_MARGIN)
        w = (t >= IMPACT_WINDOW[0]) & (t <= end)
        cp = np.asarray(s["closest_pair"], float)
        out.append(dict(
            **point, status=status_of(fault), t_reached=float(traj.final.time), window_end=end,
            n_moving=int(scene.static.n_moving),
            free_surface_mean=float(np.mean(np.asarray(s["n_free_surface"])[w])),
            pressure_min=float(np.min(np.asarray(s["min_pressure"])[w])),
            pressure_max=float(np.max(np.asarray(s["max_pressure"])[w])),
            closest_pair=float(np.min(cp[w])),
            steps_below=int(np.sum(cp[w] < 0.4)), steps=int(np.sum(w)),
            before_fault=None if fault == 0 else _before_fault(traj, t > end)))
    return dict(revision=_revision(), t_end=t_end, dx=DEFAULT["dx"], c=DEFAULT["c"],
                tank_width=float(cfg.scene.tank_width),
                courant=DEFAULT["courant"], window=list(IMPACT_WINDOW), runs=out)


def _before_fault(traj, last) -> dict:
    """The last :data:`FAULT_MARGIN` s before a fault (``last`` [steps] bool): the lowest
    pressure, the largest speed, the closest pair, and where the fastest water or sediment
    particle of the last good state is."""
    s = traj.series
    n = traj.static.n_moving
    speed = np.linalg.norm(np.asarray(traj.final.velocity, float)[:n], axis=1)
    k = int(np.argmax(speed))
    return dict(pressure_min=float(np.min(np.asarray(s["min_pressure"])[last])),
                speed_max=float(np.max(np.asarray(s["max_speed"])[last])),
                closest_pair=float(np.min(np.asarray(s["closest_pair"])[last])),
                fastest_at=np.asarray(traj.final.position, float)[k].tolist())


def diagnosis_block(d: dict) -> str:
    """The block ``stability-corner`` of docs/stability.md."""
    lo, hi = d["window"]
    lines = [f"`python benchmarks/stability.py --diagnose`: the map's scene at dx = {d['dx']:g} m, "
             f"c = {d['c']:g}, Courant {d['courant']:g}, each run alone to t = {d['t_end']:g} s, "
             f"commit {d['revision']}; the columns after the status are over the first impact, "
             f"t in [{lo:g}, {hi:g}] s, or up to {FAULT_MARGIN:g} s before a fault.", "",
             "| beta | kappa | status | window (s) | mean free-surface particles | lowest pressure (Pa) | "
             "highest pressure (Pa) | closest pair (dx) | steps below 0.4 dx |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in d["runs"]:
        status = ("completed" if r["status"] == "completed"
                  else f"{r['status']} at t = {r['t_reached']:.3f} s")
        lines.append(f"| {r['beta']:g} | {r['kappa']:g} | {status} | "
                     f"{lo:g}-{r['window_end']:.2f} | {r['free_surface_mean']:.0f} of {r['n_moving']} | {r['pressure_min']:.0f} | "
                     f"{r['pressure_max']:.0f} | {r['closest_pair']:.2f} | "
                     f"{r['steps_below']} of {r['steps']} |")
    for r in d["runs"]:
        b = r.get("before_fault")
        if b:
            x, y = b["fastest_at"]
            lines += ["", f"beta {r['beta']:g}, kappa {r['kappa']:g}, from t = "
                      f"{r['window_end']:.2f} s to its fault at {r['t_reached']:.3f} s, the blow-up: "
                      f"lowest pressure {b['pressure_min']:.3g} Pa, largest speed "
                      f"{b['speed_max']:.3g} m/s, closest pair {b['closest_pair']:.2f} dx; the "
                      f"fastest particle of its last state is at x = {x:.3f} m, y = {y:.3f} m "
                      f"(tank {d['tank_width']:g} m wide)."]
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-end", type=float, default=2.0)
    ap.add_argument("--json", default=str(ROOT / "docs" / "stability_map.json"))
    ap.add_argument("--readme", default=str(ROOT / "README.md"))
    ap.add_argument("--doc", default=str(ROOT / "docs" / "stability.md"))
    ap.add_argument("--only-dx", type=float, nargs="*", default=None)
    ap.add_argument("--only-scheme", nargs="*", default=None, choices=SCHEMES)
    ap.add_argument("--only-courant", type=float, nargs="*", default=None)
    ap.add_argument("--resume", action="store_true", help="skip the runs already in --json")
    ap.add_argument("--redo", action="store_true",
                    help="with --resume: run the selected runs again (after a change to the step)")
    ap.add_argument("--render", action="store_true", help="redraw from --json, run nothing")
    ap.add_argument("--peers", action="store_true",
                    help=f"run PySPH's schemes over the dx x Courant slice instead (into "
                         f"{PEER_JSON.relative_to(ROOT)}; --resume, --only-dx apply)")
    ap.add_argument("--diagnose", action="store_true",
                    help="the beta x kappa corner's failure, one factor at a time, run alone "
                         "(docs/stability_corner.json, block stability-corner of --doc)")
    args = ap.parse_args(argv)
    json_path = Path(args.json)
    if args.diagnose:
        from jsph.io import refresh_block
        print(refresh_block(ROOT / "docs" / "stability_corner.json", args.doc,
                            "stability-corner", diagnosis_block,
                            None if args.render else lambda: diagnose(args.t_end)))
        return
    if args.peers:
        measure_peers(PEER_JSON, args.t_end, args.resume, args.only_dx)
        data = json.loads(json_path.read_text())
    elif args.render:
        data = json.loads(json_path.read_text())
    else:
        import jax
        jax.config.update("jax_num_cpu_devices", os.cpu_count() or 1)  # before JAX starts
        data = measure(json_path, args.t_end, args.only_dx, args.resume, args.only_scheme,
                       args.only_courant, redo=args.redo)
        data = json.loads(json_path.read_text())
    render(data, json_path.parent, Path(args.readme), Path(args.doc))
    print(readme_block(data))


if __name__ == "__main__":
    sys.exit(main())
