# -*- coding: utf-8 -*-
"""Frozen-contact probe of a lafield assembly with YADE: the "true" (DEM) response to small strains.

Usage:  yade -n -j1 -x probe.py params.json

The parameter file is a JSON object (keys marked * are required):
  assembly*     assembly directory (particles.csv, contacts.csv, meta.json; see generate.py)
  kn*, kt*      normal and tangential stiffness given to every listed contact
  strain*       magnitude e0 of the probe strains (each path is scaled by it)
  paths*        list of strain directions [e11,e22,e33,e23,e13,e12] (tensor components, not Voigt-doubled);
                the imposed strain is e0 times each
  tol*          equilibrium tolerance on the residual (see below)
  max_steps*    relaxation steps allowed per path; exceeding them is an error
  mode*         only "frozen" is implemented
  out*          result JSON file to write
  avoid_granular_ratcheting   Ig2_Sphere_Sphere_ScGeom6D.avoidGranularRatcheting (default true, YADE's
                default; see CONVENTION.md for the kinematics either choice implies)
  damping       Cundall damping used for the relaxation (default 0.5)

Every path starts from the same reference state, rebuilt in a fresh scene from the assembly: the listed
contacts only (no collider, so none can appear), each a linear spring (kn, kt) with zero force in the
reference state, carrying tension, never sliding, never breaking, without rolling or twisting moment.
The strain is imposed on the cell through O.cell.velGrad during exactly one step (particles follow
affinely and the shear increments see it); the spheres then relax, translations and rotations, until
  residual = max(mean_p |F_p|, mean_p |T_p|/R_p) / mean_c |f_c|  <  tol
(F_p, T_p the resultant force and torque on sphere p from O.forces, f_c the contact forces).
The stress is sigma = (1/V) sum_c f (x) l with f the force on p by q and l = X_q + H s - X_p (current
configuration), tension positive, not divided by the strain and not symmetrised.

Output JSON:
  {"engine": "yade", "engine_version": ..., "mode": "frozen", "avoid_granular_ratcheting": ...,
   "kn": ..., "kt": ..., "e0": ..., "dt": ..., "contacts": Nc, "particles": Np,
   "paths": [{"direction": [6], "strain": [6] (= e0*direction), "applied_strain": [[3x3]] (measured
              from the cell), "stress": [[3x3]], "residual": ..., "residual_max": ..., "steps": ...,
              "seconds": ...}, ...]}
On any failure the script writes "probe.py: error: ..." on stderr and exits with status 1 (2 for bad
parameters).
"""
import csv
import json
import math
import os
import sys
import time

import numpy as np

from yade import *  # noqa: F401,F403
from yade import utils
import yade.config

REQUIRED = ("assembly", "kn", "kt", "strain", "paths", "tol", "max_steps", "mode", "out")
OPTIONAL = {"avoid_granular_ratcheting": True, "damping": 0.5}
HUGE = 1e100  # cohesion large enough that no contact ever breaks or slides (its square stays finite)
CHUNK = 50    # steps between residual evaluations


class ProbeError(Exception):
    pass


def fail(msg, code=1):
    sys.stderr.write("probe.py: error: %s\n" % msg)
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
        fail("unknown parameter(s): %s" % ", ".join(unknown), 2)
    p = dict(OPTIONAL)
    p.update(params)
    try:
        for k in ("kn", "kt", "strain", "tol", "damping"):
            p[k] = float(p[k])
        p["max_steps"] = int(p["max_steps"])
        p["paths"] = [[float(x) for x in path] for path in p["paths"]]
    except (TypeError, ValueError) as exc:
        fail("bad parameter type: %s" % exc, 2)
    if p["mode"] != "frozen":
        fail("mode %r not implemented (only \"frozen\")" % p["mode"], 2)
    if not isinstance(p["avoid_granular_ratcheting"], bool):
        fail("avoid_granular_ratcheting must be true or false", 2)
    if not p["paths"] or any(len(path) != 6 for path in p["paths"]):
        fail("paths must be a non-empty list of 6-component strains [e11,e22,e33,e23,e13,e12]", 2)
    if not (p["kn"] > 0 and p["kt"] >= 0 and p["strain"] > 0 and p["tol"] > 0 and p["max_steps"] > 0):
        fail("need kn > 0, kt >= 0, strain > 0, tol > 0, max_steps > 0", 2)
    if not 0 <= p["damping"] < 1:
        fail("damping must be in [0, 1)", 2)
    return p


def read_assembly(d):
    try:
        with open(os.path.join(d, "meta.json")) as fh:
            meta = json.load(fh)
        H = np.array(meta["cell"], dtype=float)
        with open(os.path.join(d, "particles.csv")) as fh:
            rows = list(csv.DictReader(fh))
        ids = [int(r["id"]) for r in rows]
        X = np.array([[float(r["x"]), float(r["y"]), float(r["z"])] for r in rows])
        R = np.array([float(r["radius"]) for r in rows])
        with open(os.path.join(d, "contacts.csv")) as fh:
            crows = list(csv.DictReader(fh))
        contacts = [(int(r["p"]), int(r["q"]), (int(r["sx"]), int(r["sy"]), int(r["sz"]))) for r in crows]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ProbeError("cannot read assembly %r: %s" % (d, exc))
    if H.shape != (3, 3) or abs(np.linalg.det(H)) <= 0:
        raise ProbeError("meta.json: cell must be a non-singular 3x3 matrix")
    if len(set(ids)) != len(ids):
        raise ProbeError("particles.csv: duplicate ids")
    index = {pid: i for i, pid in enumerate(ids)}
    pairs = set()
    out = []
    for a, b, s in contacts:
        if a not in index or b not in index:
            raise ProbeError("contacts.csv: contact %d-%d refers to an unknown particle" % (a, b))
        if a == b:
            raise ProbeError("contacts.csv: contact of particle %d with its own image (YADE cannot represent it;"
                             " cell too small)" % a)
        # YADE holds at most one interaction per pair of bodies, whatever the image.
        key = (min(a, b), max(a, b))
        if key in pairs:
            raise ProbeError("contacts.csv: pair %d-%d listed twice (duplicate, or two images in contact: YADE "
                             "cannot represent the latter; cell too small)" % key)
        pairs.add(key)
        out.append((index[a], index[b], np.array(s, dtype=int)))
    if not out:
        raise ProbeError("contacts.csv: no contacts")
    return ids, H, X, R, out


def mat3(a):
    return Matrix3(*[float(x) for x in np.asarray(a).reshape(9)])


def np3(m):
    return np.array([[m[i, j] for j in range(3)] for i in range(3)])


def build_scene(p, H, X, R, contacts):
    """Fresh scene at the reference state: zero force in every listed contact, nothing moving."""
    O.reset()
    O.periodic = True
    O.cell.hSize = mat3(H)
    # Elastic constants are overwritten per contact below; the huge cohesions make the contacts
    # unbreakable, tension-carrying and non-sliding; momentRotationLaw=False: no rolling/twisting moment.
    mat = O.materials.append(CohFrictMat(young=1.0, poisson=1.0, frictionAngle=0.0, density=1.0,
                                         isCohesive=True, normalCohesion=HUGE, shearCohesion=HUGE,
                                         fragile=False, momentRotationLaw=False))
    for x, r in zip(X, R):
        O.bodies.append(utils.sphere(Vector3(*x), float(r), material=mat, fixed=False))
    O.engines = [
        ForceResetter(),
        # No collider: the interaction loop runs over the listed contacts only, so none can appear.
        InteractionLoop(
            [Ig2_Sphere_Sphere_ScGeom6D(avoidGranularRatcheting=p["avoid_granular_ratcheting"])],
            [Ip2_CohFrictMat_CohFrictMat_CohFrictPhys(setCohesionNow=True)],
            [Law2_ScGeom6D_CohFrictPhys_CohesionMoment(neverErase=True)]),
        NewtonIntegrator(damping=p["damping"]),
    ]
    inters = []
    for a, b, s in contacts:
        I = utils.createInteraction(a, b)
        # createInteraction picks an image of its own (wrong for some periodic contacts); the assembly's
        # image shift is authoritative. YADE may store the pair as (b, a): then the shift is reversed.
        if I.id1 == a and I.id2 == b:
            I.cellDist = Vector3i(*[int(x) for x in s])
            flip = False
        elif I.id1 == b and I.id2 == a:
            I.cellDist = Vector3i(*[int(-x) for x in s])
            flip = True
        else:
            raise ProbeError("createInteraction(%d, %d) returned interaction %d-%d" % (a, b, I.id1, I.id2))
        inters.append((I, flip))
    for b in O.bodies:
        b.state.blockedDOFs = "xyzXYZ"
        b.state.vel = Vector3.Zero
        b.state.angVel = Vector3.Zero
    # The time step: the stiffest mode is rotational (inertia 0.4 m R^2 against kt R^2 per contact);
    # bound the largest frequency per sphere by Gershgorin on its generalised 6x6 rows.
    ncont = np.zeros(len(X))
    for a, b, _ in contacts:
        ncont[a] += 1
        ncont[b] += 1
    k = max(p["kn"], p["kt"])
    w2 = max(4.0 * k * ncont[i] / (0.4 * O.bodies[i].state.mass) for i in range(len(X)))
    O.dt = 0.9 * 2.0 / math.sqrt(w2)
    # One step with every DOF blocked: the geometry is recomputed with the right images.
    O.run(1, True)
    for I, flip in inters:
        ph = I.phys
        ph.kn, ph.ks, ph.kr, ph.ktw = p["kn"], p["kt"], 0.0, 0.0
        ph.normalAdhesion = ph.shearAdhesion = HUGE
        ph.cohesionBroken = False
        ph.fragile = False
        ph.momentRotationLaw = False
        ph.tangensOfFrictionAngle = 0.0
        ph.unp = I.geom.penetrationDepth  # zero normal force at the reference positions
        ph.shearForce = Vector3.Zero
        ph.normalForce = Vector3.Zero
    for b in O.bodies:
        b.state.blockedDOFs = ""
    return inters


def check_reference(inters, H, X, R):
    for I, flip in inters:
        a, b = (I.id2, I.id1) if flip else (I.id1, I.id2)
        s = np.array(I.cellDist, dtype=float) * (-1 if flip else 1)
        l = X[b] + H.dot(s) - X[a]
        ov = R[a] + R[b] - np.linalg.norm(l)
        if abs(ov - I.geom.penetrationDepth) > 1e-9 * (R[a] + R[b]):
            raise ProbeError("contact %d-%d: YADE's overlap %r differs from the assembly's %r"
                             % (a, b, I.geom.penetrationDepth, ov))


def contact_forces(inters):
    return [-(I.phys.normalForce + I.phys.shearForce) for I, _ in inters]  # on id1 by id2


def residuals(inters, R):
    fc = np.mean([f.norm() for f in contact_forces(inters)])
    if not fc > 0:
        return float("inf"), float("inf")
    F = np.array([O.forces.f(i).norm() for i in range(len(R))])
    T = np.array([O.forces.t(i).norm() for i in range(len(R))]) / R
    return max(F.mean(), T.mean()) / fc, max(F.max(), T.max()) / fc


def stress(inters):
    H = np3(O.cell.hSize)
    sig = np.zeros((3, 3))
    for I, _ in inters:  # f (x) l is the same whichever way the pair is stored
        f = -np.array(I.phys.normalForce + I.phys.shearForce)
        l = (np.array(O.bodies[I.id2].state.pos) + H.dot(np.array(I.cellDist, dtype=float))
             - np.array(O.bodies[I.id1].state.pos))
        sig += np.outer(f, l)
    return sig / abs(np.linalg.det(H))


def check_intact(inters, nc):
    if O.interactions.countReal() != nc:
        raise ProbeError("number of interactions changed: %d, expected %d" % (O.interactions.countReal(), nc))
    for I, _ in inters:
        if not I.isReal or I.phys.cohesionBroken:
            raise ProbeError("contact %d-%d broke" % (I.id1, I.id2))


def probe_path(p, direction, H, X, R, contacts):
    t0 = time.time()
    e = p["strain"] * np.asarray(direction)
    eps = np.array([[e[0], e[5], e[4]], [e[5], e[1], e[3]], [e[4], e[3], e[2]]])
    inters = build_scene(p, H, X, R, contacts)
    check_reference(inters, H, X, R)
    nc = len(inters)
    check_intact(inters, nc)
    H0 = np3(O.cell.hSize)
    # Impose the strain through the cell velocity gradient for exactly one step. (Writing hSize or the
    # positions directly would bypass the shear increments of the contacts.)
    O.cell.velGrad = mat3(eps / O.dt)
    O.run(1, True)
    O.cell.velGrad = Matrix3.Zero
    steps = 1
    res = res_max = float("inf")
    while True:
        O.run(CHUNK, True)
        steps += CHUNK
        check_intact(inters, nc)
        res, res_max = residuals(inters, R)
        if not math.isfinite(res) or res > 1e6:
            raise ProbeError("relaxation diverged (residual %r at step %d; time step too large?)" % (res, steps))
        if res < p["tol"]:
            break
        if steps >= p["max_steps"]:
            raise ProbeError("no equilibrium within max_steps=%d: residual %r > tol %r"
                             % (p["max_steps"], res, p["tol"]))
    applied = np3(O.cell.hSize).dot(np.linalg.inv(H0)) - np.eye(3)
    if np.max(np.abs(applied - eps)) > 1e-6 * p["strain"]:
        raise ProbeError("cell strain %r differs from the imposed %r" % (applied.tolist(), eps.tolist()))
    sig = stress(inters)
    return {"direction": list(direction), "strain": [float(x) for x in e],
            "applied_strain": applied.tolist(), "stress": sig.tolist(),
            "residual": float(res), "residual_max": float(res_max), "steps": steps,
            "seconds": time.time() - t0}


def main():
    if len(sys.argv) != 2:
        fail("usage: yade -n -j1 -x probe.py params.json", 2)
    p = read_params(sys.argv[1])
    t0 = time.time()
    ids, H, X, R, contacts = read_assembly(p["assembly"])
    results = []
    for direction in p["paths"]:
        r = probe_path(p, direction, H, X, R, contacts)
        results.append(r)
        e0, sig = p["strain"], np.array(r["stress"])
        # human-readable self-check; the moduli proper are computed by the Rust side
        print("PATH %s steps=%d residual=%.3g tr(sigma)/(9 e0 kn)=%r (s11-s22)/(4 e0 kn)=%r %.2fs"
              % (direction, r["steps"], r["residual"], np.trace(sig) / (9 * e0 * p["kn"]),
                 (sig[0, 0] - sig[1, 1]) / (4 * e0 * p["kn"]), r["seconds"]))
        sys.stdout.flush()
    out = {"engine": "yade", "engine_version": yade.config.version, "mode": p["mode"],
           "avoid_granular_ratcheting": p["avoid_granular_ratcheting"], "kn": p["kn"], "kt": p["kt"],
           "e0": p["strain"], "tol": p["tol"], "damping": p["damping"], "dt": O.dt,
           "assembly": os.path.abspath(p["assembly"]), "paths": results,
           "contacts": len(contacts), "particles": len(ids), "seconds": time.time() - t0}
    tmp = p["out"] + ".tmp"
    with open(tmp, "w") as fh:
        json.dump(out, fh, indent=1)  # floats are written with repr()
        fh.write("\n")
    os.replace(tmp, p["out"])


def run():
    try:
        main()
    except ProbeError as exc:
        fail(str(exc))
    except SystemExit:
        raise
    except Exception as exc:
        import traceback
        traceback.print_exc()
        fail("%s: %s" % (type(exc).__name__, exc))
    sys.exit(0)


run()
