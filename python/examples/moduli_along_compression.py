# -*- coding: utf-8 -*-
"""The exact and LAF (m = 3) moduli of the current contact network along an isotropic compression in YADE,
computed in-process with lafield every few thousand steps.

Usage (from the repository root, after `pip install ./python`):
    yade -n -j1 -x python/examples/moduli_along_compression.py [--particles 1000] [--out DIR] [--probe]

A periodic random gas of bidisperse spheres (radii 1.025/0.975, mean 1) is compressed by YADE's
PeriTriaxController towards p R̄/kn = --p-max, slowly once jammed. Every --every steps, once the packing
carries load, `lafield.yade.from_scene(O)` exports the running scene and `lafield.predict` computes the
exact and LAF m = 3 moduli (frozen network, kt/kn = 0.8, the paper's convention) of its non-rattler
network; the wall time of that (export + solve) is recorded per state. Out:
  DIR/moduli.csv     one row per state: step, pressure, Z, solid fraction, K and G (exact, LAF m=3), seconds
  DIR/moduli.png     K and G against pressure (and the LAF's deviation)
With --probe, the last state is also written as an assembly and probed by YADE (`lafield-validate probe
--engine yade --paths full`: twelve frozen-network relaxations), and the cost ratio is printed and written to
DIR/cost.json.
"""
import argparse
import csv
import json
import math
import os
import shutil
import subprocess
import sys
import time

import numpy as np

from yade import *  # noqa: F401,F403
from yade import utils

import lafield
import lafield.yade

# Inside `yade -x`, __file__ is YADE's own: paths are relative to the working directory (the repository root).
DEFAULT_CLI = shutil.which("lafield-validate") or os.path.join("target", "release", "lafield-validate")


def parse():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--particles", type=int, default=1000)
    ap.add_argument("--p-max", type=float, default=1.5e-2, help="final p R̄/kn")
    ap.add_argument("--p-min", type=float, default=3e-4, help="first state computed (p R̄/kn)")
    ap.add_argument("--every", type=int, default=2000, help="steps between states")
    ap.add_argument("--kt-kn", type=float, default=0.8)
    ap.add_argument("--friction", type=float, default=0.3)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", default=os.path.join("python", "examples", "out"))
    ap.add_argument("--probe", action="store_true", help="YADE frozen probe of the last state, for the cost")
    ap.add_argument("--cli", default=DEFAULT_CLI, help="lafield-validate, for --probe")
    return ap.parse_args(sys.argv[1:])


def random_gas(n, phi0, rng, radii=(1.025, 0.975)):
    """Non-overlapping random sequential addition in a cube (as yade_scripts/generate.py)."""
    r = np.array([radii[0]] * (n // 2) + [radii[1]] * (n - n // 2))
    rng.shuffle(r)
    side = (np.sum(4.0 / 3.0 * math.pi * r ** 3) / phi0) ** (1.0 / 3.0)
    x = np.empty((n, 3))
    for i in range(n):
        while True:
            c = rng.random(3) * side
            d = x[:i] - c
            d -= side * np.round(d / side)
            if i == 0 or np.min(np.einsum("ij,ij->i", d, d) - (r[:i] + r[i]) ** 2) > 0:
                x[i] = c
                break
    return side, x, r


def main():
    args = parse()
    os.makedirs(args.out, exist_ok=True)
    kn = 1e5
    kt = args.kt_kn * kn
    rng = np.random.default_rng(args.seed)
    side, centres, radii = random_gas(args.particles, 0.25, rng)
    O.periodic = True
    O.cell.hSize = Matrix3(side, 0, 0, 0, side, 0, 0, 0, side)
    mat = O.materials.append(FrictMat(young=1.0, poisson=0.5, frictionAngle=math.atan(args.friction), density=1.0))
    for c, r in zip(centres, radii):
        O.bodies.append(utils.sphere(Vector3(*c), float(r), material=mat))
    m_min = min(b.state.mass for b in O.bodies)
    p_goal = args.p_max * kn  # R̄ = 1
    triax = PeriTriaxController(goal=Vector3(-p_goal, -p_goal, -p_goal), stressMask=7, dynCell=True,
                                mass=0.1 * m_min, maxUnbalanced=1e-4, relStressTol=1e-3,
                                absStressTol=1e-3 * p_goal, label="triax")
    O.engines = [
        ForceResetter(),
        InsertionSortCollider([Bo1_Sphere_Aabb()]),
        InteractionLoop([Ig2_Sphere_Sphere_ScGeom()],
                        [Ip2_FrictMat_FrictMat_FrictPhys(kn=MatchMaker(algo="val", val=kn),
                                                         ks=MatchMaker(algo="val", val=kt))],
                        [Law2_ScGeom_FrictPhys_CundallStrack()]),
        triax,
        NewtonIntegrator(damping=0.4),
    ]
    O.dt = 0.3 * math.sqrt(m_min / max(kn, kt))
    gas, jammed = 2e-4 / O.dt, 1e-6 / O.dt  # cell strain per step: fast in the gas, quasi-static once jammed

    def pressure():
        return -utils.getStress().trace() / 3.0 / kn

    rows = []
    t_start = time.time()
    last = None
    while True:
        rate = gas if pressure() < 1e-5 else jammed
        triax.maxStrainRate = Vector3(rate, rate, rate)
        O.run(100 if rate == gas else args.every, True)
        p = pressure()
        if p < args.p_min:
            continue
        t0 = time.perf_counter()
        a = lafield.yade.from_scene(O)
        t1 = time.perf_counter()
        try:
            pred = lafield.predict(a, kt_kn=args.kt_kn, shells=(3,), exact=True)
        except ValueError as e:  # a loose transient state: no load-bearing network yet
            print("SKIP step=%d p=%.3e: %s" % (O.iter, p, e))
            continue
        t2 = time.perf_counter()
        ex, laf3 = pred.get("exact"), pred.get("laf", 3)
        row = {
            "step": O.iter, "pressure": p, "z": pred.assembly["z"],
            "solid_fraction": pred.assembly["solid_fraction_all"],
            "rattlers": pred.assembly["rattlers"], "network_contacts": pred.assembly["network_contacts"],
            "k_exact": ex.k, "g_exact": ex.g, "k_laf3": laf3.k, "g_laf3": laf3.g,
            "dev_k_laf3": laf3.dev_k, "dev_g_laf3": laf3.dev_g,
            "seconds_export": t1 - t0, "seconds_exact": ex.seconds, "seconds_laf3": laf3.seconds,
            "seconds_total": t2 - t0,
        }
        rows.append(row)
        last = a
        print("STATE step=%d p=%.3e Z=%.3f K_exact=%.4f G_exact=%.4f K_laf3=%.4f G_laf3=%.4f  %.3f s"
              % (O.iter, p, row["z"], ex.k, ex.g, laf3.k, laf3.g, row["seconds_total"]))
        sys.stdout.flush()
        if p >= args.p_max * (1 - 2e-3) or time.time() - t_start > 1200:
            break

    with open(os.path.join(args.out, "moduli.csv"), "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        for r in rows:
            w.writerow(r)
    plot(rows, os.path.join(args.out, "moduli.png"), args)
    print("WROTE %s (%d states, %.0f s)" % (args.out, len(rows), time.time() - t_start))

    if args.probe:
        probe(last, rows[-1], args)


def plot(rows, path, args):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    p = np.array([r["pressure"] for r in rows])
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(6.4, 6.4), sharex=True, gridspec_kw={"height_ratios": [3, 1.4]})
    for key, label, colour in (("k", "K", "tab:blue"), ("g", "G", "tab:red")):
        ax.plot(p, [r[key + "_exact"] for r in rows], "-", color=colour, label=label + " exact")
        ax.plot(p, [r[key + "_laf3"] for r in rows], "o", mfc="none", color=colour, label=label + " LAF m = 3")
        ax2.plot(p, [100 * r["dev_" + key + "_laf3"] for r in rows], "o-", mfc="none", color=colour, label=label)
    ax.set_ylabel("modulus · R̄ / kn")
    ax.set_xscale("log")
    ax.legend(ncol=2, fontsize=8)
    ax.set_title("Isotropic compression in YADE, %d spheres, kt/kn = %g (frozen networks)"
                 % (args.particles, args.kt_kn), fontsize=9)
    ax2.axhline(0, color="0.6", lw=0.8)
    ax2.set_ylabel("LAF − exact (%)")
    ax2.set_xlabel("p R̄ / kn")
    ax2.legend(fontsize=8)
    cost = np.median([r["seconds_total"] for r in rows])
    ax2.text(0.01, 0.04, "in-process cost per state (export + exact + LAF m=3): median %.2f s" % cost,
             transform=ax2.transAxes, fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def probe(assembly, row, args):
    """Cost of a YADE frozen probe of the last state against the in-process solve of the same state."""
    state = os.path.join(args.out, "last-state")
    # The probe cache lives in the assembly directory: start from a fresh copy so the probe really runs.
    if os.path.isdir(os.path.join(state, "probes")):
        shutil.rmtree(os.path.join(state, "probes"))
    assembly.write(state)
    t0 = time.perf_counter()
    pred = lafield.predict(assembly, kt_kn=args.kt_kn, shells=(3,), exact=True)
    in_process = time.perf_counter() - t0
    cmd = [args.cli, "probe", "--engine", "yade", "--assembly", state, "--kt-kn", str(args.kt_kn),
           "--paths", "full", "--json"]
    t0 = time.perf_counter()
    out = subprocess.run(cmd, capture_output=True, text=True)
    dem = time.perf_counter() - t0
    if out.returncode != 0:
        print("probe failed:", out.stderr[-2000:])
        return
    result = json.loads(out.stdout)
    cost = {
        "state_step": row["step"], "pressure": row["pressure"], "particles": len(assembly),
        "network_particles": pred.assembly["particles"] - pred.assembly["rattlers"],
        "in_process_seconds": in_process,
        "in_process_exact_seconds": pred.get("exact").seconds,
        "in_process_laf3_seconds": pred.get("laf", 3).seconds,
        "yade_probe_seconds": dem, "ratio": dem / in_process,
        "probe_command": " ".join(cmd),
        "yade_probe_exact": result.get("exact"),
    }
    with open(os.path.join(args.out, "cost.json"), "w") as fh:
        json.dump(cost, fh, indent=1)
    print("COST in-process (exact + LAF m=3) %.3f s, YADE frozen probe (12 paths) %.1f s: ratio %.0f"
          % (in_process, dem, dem / in_process))


main()
