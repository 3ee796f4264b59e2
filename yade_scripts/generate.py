# -*- coding: utf-8 -*-
"""Generate a periodic bidisperse sphere packing with YADE and export it as a lafield assembly.

Usage:  yade -n -j1 -x generate.py params.json

The parameter file is a JSON object (keys marked * are required):
  n*            number of spheres (even; half of radius 1.025, half of radius 0.975, mean radius 1)
  pressure*     target confining pressure as the dimensionless ratio p*Rbar/kn
  friction*     Coulomb friction coefficient used during the compression (tan of the friction angle)
  kt_kn*        tangential/normal stiffness ratio; ks = kt_kn*kn at every contact
  seed*         integer seed of the initial random gas
  kn*           normal contact stiffness (identical at every contact)
  out*          assembly directory to write (created if missing; files in it are overwritten)
  max_seconds*  wall-time budget; the run fails (non-zero exit) if it is exceeded
  unbalanced    unbalanced-force ratio required for static equilibrium (default 1e-4)
  rel_stress_tol  relative pressure tolerance of the compression controller (default 1e-3)
  phi0          solid fraction of the initial gas (default 0.25)
  damping       Cundall damping of the integrator (default 0.4)
  strain_step_gas     largest cell strain per time step while the gas carries no load (default 2e-4)
  strain_step_jammed  largest cell strain per time step once it does (default 2e-5)
  jammed_pressure     pressure ratio p*Rbar/kn above which the packing counts as jammed (default 1e-5)
  dimension     3 (spheres, default) or 2 (disks: see below)

Two dimensions ("dimension": 2): disks, half of radius 7/6, half of radius 5/6 (size ratio 1.4, mean radius
1; the 3D mixture's 1.025/0.975 would crystallise in the plane), as YADE spheres confined to the plane
z = Z_PERIOD/2 by blockedDOFs 'zXY' (no z translation, no rotation about x or y) in a periodic cell whose z
period (3 largest diameters) exceeds the collider's limit (half the period must exceed every body). The
compression controls the in-plane stress only (stressMask 3); the z period never changes. Stresses are
the 2D ones, sigma = (1/A) sum_c f (x) l (force per length; YADE's 3D stress times the z period), and the
pressure is p = -tr(sigma)/2, so "pressure" is p/kn, dimensionless in 2D (kn is a force per length too);
it plays the role of p*Rbar/kn in 3D (docs/METHOD.md, Two dimensions). The output is the 2D assembly
format: particles id,x,y,radius, contacts p,q,sx,sy,fx,fy,overlap, a 2x2 cell and "dimension": 2.

Output (the lafield interchange format): particles.csv, contacts.csv, meta.json in `out`.
Progress lines on stdout, about once a second:  PROGRESS <step> <pressure_ratio_reached> <unbalanced>
On any failure the script writes "generate.py: error: ..." on stderr and exits with status 1 (2 for bad
parameters).
"""
import json
import math
import os
import sys
import time

import numpy as np

from yade import *  # noqa: F401,F403  (YADE's classes live in this namespace)
from yade import utils
import yade.config

RADII = (1.025, 0.975)  # the paper's bidisperse mixture, mean radius 1
RADII_2D = (7.0 / 6.0, 5.0 / 6.0)  # size ratio 1.4, mean radius 1: a bidisperse disk mixture that does not order
Z_PERIOD_DIAMETERS = 3.0  # 2D: z period of the cell in largest diameters
REQUIRED = ("n", "pressure", "friction", "kt_kn", "seed", "kn", "out", "max_seconds")
OPTIONAL = {"unbalanced": 1e-4, "rel_stress_tol": 1e-3, "phi0": 0.25, "damping": 0.4,
            "strain_step_gas": 2e-4, "strain_step_jammed": 2e-5, "jammed_pressure": 1e-5, "dimension": 3}


class GenerationError(Exception):
    pass


def fail(msg, code=1):
    sys.stderr.write("generate.py: error: %s\n" % msg)
    sys.stderr.flush()
    sys.exit(code)


def read_params(path):
    try:
        with open(path) as fh:
            params = json.load(fh)
    except (OSError, ValueError) as exc:
        fail("cannot read parameter file %r: %s" % (path, exc), 2)
    if not isinstance(params, dict):
        fail("parameter file must hold a JSON object", 2)
    missing = [k for k in REQUIRED if k not in params]
    unknown = [k for k in params if k not in REQUIRED and k not in OPTIONAL]
    if missing:
        fail("missing parameter(s): %s" % ", ".join(missing), 2)
    if unknown:
        # A misspelt optional key would silently fall back to its default: refuse it instead.
        fail("unknown parameter(s): %s" % ", ".join(unknown), 2)
    p = dict(OPTIONAL)
    p.update(params)
    try:
        p["n"] = int(p["n"])
        p["seed"] = int(p["seed"])
        p["dimension"] = int(p["dimension"])
        for k in ("pressure", "friction", "kt_kn", "kn", "max_seconds", "unbalanced", "rel_stress_tol",
                  "phi0", "damping", "strain_step_gas", "strain_step_jammed", "jammed_pressure"):
            p[k] = float(p[k])
        p["out"] = str(p["out"])
    except (TypeError, ValueError) as exc:
        fail("bad parameter type: %s" % exc, 2)
    if p["n"] < 2 or p["n"] % 2:
        fail("n must be an even integer >= 2 (equal numbers of both radii)", 2)
    for k in ("pressure", "kn", "max_seconds", "unbalanced", "rel_stress_tol", "strain_step_gas",
              "strain_step_jammed", "jammed_pressure"):
        if not p[k] > 0:
            fail("%s must be > 0" % k, 2)
    if p["friction"] < 0 or p["kt_kn"] < 0:
        fail("friction and kt_kn must be >= 0", 2)
    if p["dimension"] not in (2, 3):
        fail("dimension must be 2 or 3", 2)
    if not 0 < p["phi0"] < 0.4:
        fail("phi0 must be in (0, 0.4) (random sequential addition)", 2)
    if not 0 <= p["damping"] < 1:
        fail("damping must be in [0, 1)", 2)
    return p


def random_gas(n, phi0, rng, dim=3):
    """Non-overlapping random sequential addition in a cube (a square in 2D, phi0 then an area
    fraction); returns (side, centres, radii), centres with dim columns."""
    sizes = RADII if dim == 3 else RADII_2D
    radii = np.array([sizes[0]] * (n // 2) + [sizes[1]] * (n // 2))
    rng.shuffle(radii)  # mix the two sizes among the ids
    if dim == 3:
        side = (np.sum(4.0 / 3.0 * math.pi * radii ** 3) / phi0) ** (1.0 / 3.0)
    else:
        side = math.sqrt(np.sum(math.pi * radii ** 2) / phi0)
    centres = np.empty((n, dim))
    for i in range(n):
        for _ in range(100000):
            x = rng.random(dim) * side
            d = centres[:i] - x
            d -= side * np.round(d / side)  # minimum image in the cube
            if i == 0 or np.min(np.einsum("ij,ij->i", d, d) - (radii[:i] + radii[i]) ** 2) > 0:
                centres[i] = x
                break
        else:
            raise GenerationError("random sequential addition failed at sphere %d (phi0 too high?)" % i)
    return side, centres, radii


def unbalanced():
    """Mean resultant force on a sphere over the mean contact force (utils.unbalancedForce's definition,
    but over all spheres, so that it stays defined when they are blocked)."""
    fc = [(I.phys.normalForce + I.phys.shearForce).norm() for I in O.interactions if I.isReal]
    if not fc:
        return float("inf")
    fb = [O.forces.f(b.id).norm() for b in O.bodies]
    return (sum(fb) / len(fb)) / (sum(fc) / len(fc))


def hsize():
    h = O.cell.hSize
    return np.array([[h[i, j] for j in range(3)] for i in range(3)])


def main():
    if len(sys.argv) != 2:
        fail("usage: yade -n -j1 -x generate.py params.json", 2)
    p = read_params(sys.argv[1])
    t0 = time.time()
    kn, kt = p["kn"], p["kt_kn"] * p["kn"]
    p_target = p["pressure"] * kn / 1.0  # Rbar = 1 by construction
    rng = np.random.default_rng(p["seed"])

    dim = p["dimension"]
    side, centres, radii = random_gas(p["n"], p["phi0"], rng, dim)
    O.periodic = True
    # 2D: the z period only has to keep the collider legal; the disks sit at its middle.
    lz = Z_PERIOD_DIAMETERS * 2.0 * max(RADII_2D) if dim == 2 else side
    if dim == 2:
        centres = np.column_stack([centres, np.full(len(centres), 0.5 * lz)])
    O.cell.hSize = Matrix3(side, 0, 0, 0, side, 0, 0, 0, lz)
    # young/poisson are irrelevant: the MatchMakers below impose kn and ks at every contact.
    mat = O.materials.append(FrictMat(young=1.0, poisson=0.5, frictionAngle=math.atan(p["friction"]),
                                      density=1.0))
    for c, r in zip(centres, radii):
        O.bodies.append(utils.sphere(Vector3(*c), r, material=mat))
        if dim == 2:
            O.bodies[-1].state.blockedDOFs = "zXY"  # in the plane: u_x, u_y and the spin about z only
    m_min = min(b.state.mass for b in O.bodies)

    state = {"compressed": False}

    def on_compressed():
        state["compressed"] = True

    # YADE's stresses are per volume: in 2D the goal is the 2D pressure over the z period, on x and y
    # only (stressMask 3), the z axis strain-controlled at zero strain.
    goal = Vector3(-p_target, -p_target, -p_target) if dim == 3 else Vector3(-p_target / lz, -p_target / lz, 0)
    triax = PeriTriaxController(
        goal=goal, stressMask=7 if dim == 3 else 3, dynCell=True,
        # A light cell (relative to one sphere) follows the stress quickly; with YADE's default cell mass
        # the compression overshoots the target pressure several times.
        mass=0.1 * m_min,
        maxUnbalanced=p["unbalanced"], relStressTol=p["rel_stress_tol"],
        # the default absStressTol (1e3) would be met trivially at these pressures
        absStressTol=p["rel_stress_tol"] * p_target / (1.0 if dim == 3 else lz),
        doneHook="_generate_done()", label="triax")
    # doneHook strings run in YADE's __main__ namespace
    import __main__
    __main__._generate_done = on_compressed

    O.engines = [
        ForceResetter(),
        InsertionSortCollider([Bo1_Sphere_Aabb()]),
        InteractionLoop([Ig2_Sphere_Sphere_ScGeom()],
                        [Ip2_FrictMat_FrictMat_FrictPhys(kn=MatchMaker(algo="val", val=kn),
                                                         ks=MatchMaker(algo="val", val=kt))],
                        [Law2_ScGeom_FrictPhys_CundallStrack()]),
        triax,
        NewtonIntegrator(damping=p["damping"]),
    ]
    # Critical step of a sphere on springs is ~sqrt(m/k); 0.3 leaves room for several contacts per sphere
    # and for the rotational modes (the stiffnesses are constant, so this never needs updating).
    O.dt = 0.3 * math.sqrt(m_min / max(kn, kt))
    # Strain per step in the gas phase, then from jamming on: fast enough to close a phi0=0.25 gas in a
    # few thousand steps; slow enough once jammed that the compression is quasi-static (inertial number
    # ~1e-3 at p*Rbar/kn = 7e-3 with the defaults). The switch is at a fixed small pressure, not at a
    # fraction of the target, so that the jammed structure does not depend on the target pressure.
    fast = p["strain_step_gas"] / O.dt
    slow = p["strain_step_jammed"] / O.dt
    zrate = 1.0 if dim == 3 else 0.0  # 2D: the z period stays
    triax.maxStrainRate = Vector3(fast, fast, zrate * fast)

    last_print = [0.0]

    def pressure_ratio():
        # utils.getStress is the Love-Weber sum of export(), in C++ (cheap enough per chunk)
        if dim == 2:  # the 2D pressure -tr(sigma_2D)/2 over kn, sigma_2D = YADE's stress times lz
            s3 = utils.getStress()
            return -(s3[0, 0] + s3[1, 1]) / 2.0 * lz / kn
        return -utils.getStress().trace() / 3.0 / kn  # Rbar = 1

    def progress(force=False):
        now = time.time()
        if force or now - last_print[0] >= 1.0:
            last_print[0] = now
            print("PROGRESS %d %r %r" % (O.iter, pressure_ratio(), unbalanced()))
            sys.stdout.flush()

    def check_time():
        if time.time() - t0 > p["max_seconds"]:
            raise GenerationError("max_seconds=%r exceeded at step %d (pressure ratio %r, unbalanced %r)"
                                  % (p["max_seconds"], O.iter, pressure_ratio(), unbalanced()))

    # Phase 1: isotropic compression under stress control, friction on.
    chunk = 100
    while not state["compressed"]:
        O.run(chunk, True)
        rate = fast if pressure_ratio() < p["jammed_pressure"] else slow
        triax.maxStrainRate = Vector3(rate, rate, zrate * rate)
        progress()
        check_time()
    compress_steps = O.iter

    # Phase 2: static equilibrium at fixed cell. The controller stays out; velGrad would otherwise keep
    # straining the cell at its last rate.
    triax.dead = True
    O.cell.velGrad = Matrix3.Zero
    O.run(1, True)  # make the zero velGrad effective (it is applied inside NewtonIntegrator)
    while True:
        O.run(chunk, True)
        progress()
        unb = unbalanced()
        if unb < p["unbalanced"]:
            break
        check_time()
    # Freeze: one step with every DOF blocked and no velocity, so that the geometry, forces and O.forces
    # all refer to the positions that are exported (a dynamic step moves the bodies after the
    # interaction loop, which would shift overlaps by one step's displacement).
    for b in O.bodies:
        b.state.vel = Vector3.Zero
        b.state.angVel = Vector3.Zero
        b.state.blockedDOFs = "xyzXYZ"
    O.run(1, True)
    progress(force=True)

    export(p, kn, kt, t0, compress_steps, lz)


def export(p, kn, kt, t0, compress_steps, lz):
    H = hsize()
    Hinv = np.linalg.inv(H)
    n = len(O.bodies)
    pos = np.array([list(b.state.pos) for b in O.bodies])
    rad = np.array([b.shape.radius for b in O.bodies])
    # Wrap the centres into the cell (fractional coordinates in [0,1)); the image shifts absorb the wrap.
    k = np.floor(pos.dot(Hinv.T))
    wrapped = pos - k.dot(H.T)

    rows = []
    for I in O.interactions:
        if not I.isReal:
            continue
        a, b = I.id1, I.id2
        if I.phys.kn != kn or I.phys.ks != kt:
            raise GenerationError("contact %d-%d has kn=%r ks=%r, expected kn=%r ks=%r"
                                  % (a, b, I.phys.kn, I.phys.ks, kn, kt))
        s = np.array(I.cellDist, dtype=int) + k[b].astype(int) - k[a].astype(int)
        l = wrapped[b] + H.dot(s) - wrapped[a]
        dist = np.linalg.norm(l)
        overlap = rad[a] + rad[b] - dist
        # The exported image must be the one YADE used: same overlap and same normal.
        if abs(overlap - I.geom.penetrationDepth) > 1e-9 * (rad[a] + rad[b]):
            raise GenerationError("contact %d-%d: exported overlap %r differs from YADE's %r (image shift?)"
                                  % (a, b, overlap, I.geom.penetrationDepth))
        if np.linalg.norm(l / dist - np.array(I.geom.normal)) > 1e-9:
            raise GenerationError("contact %d-%d: exported normal differs from YADE's" % (a, b))
        if overlap < 0:
            raise GenerationError("contact %d-%d has |l| > Rp+Rq (overlap %r)" % (a, b, overlap))
        f = -np.array(I.phys.normalForce + I.phys.shearForce)  # on id1 by id2
        rows.append((a, b, s, f, overlap))
    if not rows:
        raise GenerationError("no contacts in the final packing")

    dim = p["dimension"]
    V = abs(np.linalg.det(H))
    sig = np.zeros((3, 3))
    for a, b, s, f, _ in rows:
        sig += np.outer(f, wrapped[b] + H.dot(s) - wrapped[a])
    sig /= V
    p_ratio = -np.trace(sig) / 3.0 / kn
    if dim == 2:
        check_planar(pos, rows, lz)
        # per area, not per volume: V = A lz
        sig = sig * lz
        p_ratio = -(sig[0, 0] + sig[1, 1]) / 2.0 / kn
    # The fixed-cell relaxation after the controller may move the pressure a little; much more means the
    # controller's criterion was met for the wrong reason.
    if abs(p_ratio / p["pressure"] - 1) > 10 * p["rel_stress_tol"]:
        raise GenerationError("final pressure ratio %r is off the target %r by more than 10*rel_stress_tol"
                              % (p_ratio, p["pressure"]))
    ys = utils.getStress()
    ys = np.array([[ys[i, j] for j in range(3)] for i in range(3)]) * (lz if dim == 2 else 1.0)
    if np.max(np.abs(ys - sig)) > 1e-9 * np.max(np.abs(sig)):
        raise GenerationError("exported contacts do not reproduce YADE's stress (utils.getStress)")
    unb = unbalanced()
    nc = len(rows)
    phi = float(np.sum(4.0 / 3.0 * math.pi * rad ** 3) / V)
    out = p["out"]
    os.makedirs(out, exist_ok=True)
    if dim == 2:
        write_planar(p, out, H, wrapped, rad, rows, sig, kn, kt, t0, compress_steps, p_ratio, unb, lz)
        return
    with open(os.path.join(out, "particles.csv"), "w") as fh:
        fh.write("id,x,y,z,radius\n")
        for i in range(n):
            fh.write("%d,%r,%r,%r,%r\n" % (i, float(wrapped[i, 0]), float(wrapped[i, 1]),
                                         float(wrapped[i, 2]), float(rad[i])))
    with open(os.path.join(out, "contacts.csv"), "w") as fh:
        fh.write("p,q,sx,sy,sz,fx,fy,fz,overlap\n")
        for a, b, s, f, ov in rows:
            fh.write("%d,%d,%d,%d,%d,%r,%r,%r,%r\n" % (a, b, s[0], s[1], s[2], float(f[0]), float(f[1]),
                                                      float(f[2]), float(ov)))
    meta = {
        "cell": [[float(H[i, j]) for j in range(3)] for i in range(3)],
        "kn": kn, "kt": kt, "friction": p["friction"], "pressure": p["pressure"],
        "provenance": {
            "engine": "yade", "engine_version": yade.config.version, "script": "yade_scripts/generate.py",
            "params": {k: p[k] for k in sorted(p) if k != "dimension"}, "seed": p["seed"],
            "steps": O.iter, "compression_steps": compress_steps, "dt": O.dt,
            "wall_seconds": time.time() - t0,
            "pressure_measured": float(p_ratio),
            "stress_over_kn": [[float(sig[i, j] / kn) for j in range(3)] for i in range(3)],
            "unbalanced": float(unb),
            "unbalanced_criterion": ("mean |resultant force| / mean |contact force| < %r at fixed cell "
                                     "(measured at the exported positions)" % p["unbalanced"]),
            "contacts": nc, "particles": n, "Z": 2.0 * nc / n, "phi": phi,
        },
    }
    # json writes floats with repr(), i.e. shortest round-trip
    with open(os.path.join(out, "meta.json"), "w") as fh:
        json.dump(meta, fh, indent=1)
        fh.write("\n")
    print("DONE steps=%d pressure=%r unbalanced=%r Z=%r phi=%r contacts=%d wall=%.1fs"
          % (O.iter, p_ratio, unb, 2.0 * nc / n, phi, nc, time.time() - t0))
    sys.stdout.flush()


def check_planar(pos, rows, lz):
    """The disks must have stayed in their plane and no contact may cross the z period."""
    dz = np.max(np.abs(pos[:, 2] - 0.5 * lz))
    if dz > 1e-12 * lz:
        raise GenerationError("a disk left the plane z = %r by %r (blockedDOFs?)" % (0.5 * lz, dz))
    for a, b, s, f, _ in rows:
        if s[2] != 0 or abs(f[2]) > 1e-12 * (1.0 + np.linalg.norm(f)):
            raise GenerationError("contact %d-%d is not in the plane (shift %r, force %r)" % (a, b, s, f))


def write_planar(p, out, H, wrapped, rad, rows, sig, kn, kt, t0, compress_steps, p_ratio, unb, lz):
    """The 2D assembly format: id,x,y,radius; p,q,sx,sy,fx,fy,overlap; a 2x2 cell, "dimension": 2."""
    n, nc = len(rad), len(rows)
    A = abs(H[0, 0] * H[1, 1] - H[0, 1] * H[1, 0])
    phi = float(np.sum(math.pi * rad ** 2) / A)
    with open(os.path.join(out, "particles.csv"), "w") as fh:
        fh.write("id,x,y,radius\n")
        for i in range(n):
            fh.write("%d,%r,%r,%r\n" % (i, float(wrapped[i, 0]), float(wrapped[i, 1]), float(rad[i])))
    with open(os.path.join(out, "contacts.csv"), "w") as fh:
        fh.write("p,q,sx,sy,fx,fy,overlap\n")
        for a, b, s, f, ov in rows:
            fh.write("%d,%d,%d,%d,%r,%r,%r\n" % (a, b, s[0], s[1], float(f[0]), float(f[1]), float(ov)))
    meta = {
        "dimension": 2,
        "cell": [[float(H[i, j]) for j in range(2)] for i in range(2)],
        "kn": kn, "kt": kt, "friction": p["friction"], "pressure": p["pressure"],
        "provenance": {
            "engine": "yade", "engine_version": yade.config.version, "script": "yade_scripts/generate.py",
            "params": {k: p[k] for k in sorted(p)}, "seed": p["seed"],
            "steps": O.iter, "compression_steps": compress_steps, "dt": O.dt,
            "wall_seconds": time.time() - t0,
            "planar": ("YADE spheres with blockedDOFs 'zXY' in a periodic cell of z period %r; stresses "
                       "per area (force/length), pressure = -tr(sigma)/2 / kn" % lz),
            "pressure_measured": float(p_ratio),
            "stress_over_kn": [[float(sig[i, j] / kn) for j in range(2)] for i in range(2)],
            "unbalanced": float(unb),
            "unbalanced_criterion": ("mean |resultant force| / mean |contact force| < %r at fixed cell "
                                     "(measured at the exported positions)" % p["unbalanced"]),
            "contacts": nc, "particles": n, "Z": 2.0 * nc / n, "phi": phi,
        },
    }
    with open(os.path.join(out, "meta.json"), "w") as fh:
        json.dump(meta, fh, indent=1)
        fh.write("\n")
    print("DONE steps=%d pressure=%r unbalanced=%r Z=%r phi=%r contacts=%d wall=%.1fs"
          % (O.iter, p_ratio, unb, 2.0 * nc / n, phi, nc, time.time() - t0))
    sys.stdout.flush()


def run():
    try:
        main()
    except GenerationError as exc:
        fail(str(exc))
    except SystemExit:
        raise
    except Exception as exc:  # YADE errors surface as RuntimeError etc.; report them cleanly
        import traceback
        traceback.print_exc()
        fail("%s: %s" % (type(exc).__name__, exc))
    sys.exit(0)


run()
