# -*- coding: utf-8 -*-
"""Frozen-contact and prestressed probes of a lafield assembly with YADE: the "true" (DEM) response to
small strains.

Usage:  yade -n -j1 -x probe.py params.json

The parameter file is a JSON object (keys marked * are required):
  assembly*     assembly directory (particles.csv, contacts.csv, meta.json; see generate.py)
  kn*, kt*      normal and tangential stiffness given to every listed contact
  strain*       magnitude e0 of the probe strains (each path is scaled by it)
  paths*        list of strain directions [e11,e22,e33,e23,e13,e12] (tensor components, not Voigt-doubled);
                the imposed strain is e0 times each
  tol*          equilibrium tolerance on the residual (see below)
  max_steps*    relaxation steps allowed per path; exceeding them is an error
  mode*         "frozen" (zero-force reference, the paper's problem) or "prestress" (the reference carries
                the assembly's contact forces; see below)
  out*          result JSON file to write
  avoid_granular_ratcheting   Ig2_Sphere_Sphere_ScGeom6D.avoidGranularRatcheting (default true, YADE's
                default; see CONVENTION.md for the kinematics either choice implies)
  damping       Cundall damping used for the relaxation (default 0.5)
  auto_safety   prestress mode: if > 0, the strain is lowered after the first path's reference relaxation
                to auto_safety * min_c delta_c/|l_c| (the smallest overlap of the state actually probed,
                contacts in compression only) when that is below `strain` (then the cap); every path
                uses the same strain. Output keys "strain_used", "reference_min_overlap_ratio" [0: off]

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

Prestress mode ("mode": "prestress") probes the compressed equilibrium state with its contact forces, as a
DEM user at pressure p would. contacts.csv must then have the columns fx,fy,fz (force on p by q) and overlap,
and meta.json the "kn" the forces were computed with (generate.py writes both). Differences from "frozen":
  - Normal force kn*delta with delta the actual overlap (unp = 0): the normal prestress is the real one.
  - Shear force initialised to the listed tangential force f - (f.n)n, set after the first (blocked) step,
    because the contact law zeroes the shear force of a fresh interaction on its first step. Still cohesive,
    never sliding or breaking, no rolling/twisting moment, no collider.
  - Forces are rescaled by force_scale = kn / meta["kn"] (the normal part then equals kn*delta exactly):
    the overlaps are geometry, so the prestress keeps the assembly's p*Rbar/kn whatever kn the probe uses
    (the Rust driver sends kn = 1 while generate.py uses e.g. 1e5).
  - Each path (fresh scene) first relaxes at the reference cell until residual < tol, with the residual
    normalised by mean_c |f_c|: the listed forces are not exactly balanced ("initial_residual" says how
    much). generate.py's own tolerance leaves ~1e-4; removing rattlers (< 3 contacts) from a frictional
    packing leaves far more, because its 2-contact particles carry force (two-force members): up to ~2x
    the mean contact force on single spheres, and the relaxation then puts a few contacts in tension
    (see "min_normal_force"). Probe the network the packing was equilibrated with where that matters.
  - Then the strain step and a second relaxation, whose residual is normalised by mean_c |f_c - f0_c|
    (f0 the relaxed reference forces), so that tol means the same as in frozen mode: relative to the
    forces the strain causes, not to the much larger prestress. max_steps applies to each relaxation.
  - "stress" is the total stress sigma (not sigma - sigma0), in the current configuration. Its increment
    therefore includes the change of V and l under the strain acting on sigma0 (for an isotropic sigma0 =
    -p I: +2 e p I for e I), part of what a DEM user measures; take differences of +d and -d paths.
  Extra output keys: top level "reference_state" ({"positions": Np x 3, "forces": Nc x 3}: the state
  after the reference relaxation, forces on p by q in contacts.csv order and orientation, in units of the
  probe's kn), "assembly_kn" (meta["kn"]), "force_scale" and "listed_normal_mismatch"
  (max_c |f.n + meta_kn*overlap| / mean_c |f| of the listed forces: the normal component of YADE's stored
  shear force, dropped here, see check_listed_forces); per path "initial_stress",
  "initial_residual", "initial_residual_max" (the listed, rescaled forces, before any motion),
  "reference_stress" (sigma0, 3x3), "reference_residual", "reference_residual_max", "reference_steps",
  "min_normal_force" (smallest kn*delta over all contacts and all residual evaluations of the path, i.e.
  compression positive: negative means a contact went into tension, which a real contact could not carry)
  and "tension_contacts" (contacts in tension at the end of the path), "opened_contacts" (in compression
  after the reference relaxation and in tension at the end).

Two dimensions (meta.json "dimension": 2; frozen mode only): the disks are YADE spheres at z = Z_PERIOD/2 in a
periodic cell of z period Z_PERIOD_DIAMETERS largest diameters, with blockedDOFs 'zXY' while they relax (as
generate.py compresses them), so only u_x, u_y and the spin about z move; the paths must be in-plane
(e33 = e23 = e13 = 0), and "stress" is the 2D stress (1/A) sum_c f (x) l (force per length; its z row and
column are zero), A the cell's area. The output has "dimension": 2.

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
OPTIONAL = {"avoid_granular_ratcheting": True, "damping": 0.5, "auto_safety": 0.0}
HUGE = 1e100  # cohesion large enough that no contact ever breaks or slides (its square stays finite)
CHUNK = 50    # steps between residual evaluations
MODES = ("frozen", "prestress")
Z_PERIOD_DIAMETERS = 3.0  # 2D: z period of the cell in largest diameters (as generate.py)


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
        for k in ("kn", "kt", "strain", "tol", "damping", "auto_safety"):
            p[k] = float(p[k])
        p["max_steps"] = int(p["max_steps"])
        p["paths"] = [[float(x) for x in path] for path in p["paths"]]
    except (TypeError, ValueError) as exc:
        fail("bad parameter type: %s" % exc, 2)
    if p["mode"] not in MODES:
        fail("mode %r not implemented (only %s)" % (p["mode"], ", ".join('"%s"' % m for m in MODES)), 2)
    if not isinstance(p["avoid_granular_ratcheting"], bool):
        fail("avoid_granular_ratcheting must be true or false", 2)
    if not p["paths"] or any(len(path) != 6 for path in p["paths"]):
        fail("paths must be a non-empty list of 6-component strains [e11,e22,e33,e23,e13,e12]", 2)
    if not (p["kn"] > 0 and p["kt"] >= 0 and p["strain"] > 0 and p["tol"] > 0 and p["max_steps"] > 0):
        fail("need kn > 0, kt >= 0, strain > 0, tol > 0, max_steps > 0", 2)
    if not 0 <= p["damping"] < 1:
        fail("damping must be in [0, 1)", 2)
    return p


def read_assembly(d, with_forces=False):
    """ids, cell, centres, radii, contacts; with_forces also the listed contact forces (on p by q), the
    listed overlaps and the kn they were computed with (prestress mode only: frozen needs none of them)."""
    try:
        with open(os.path.join(d, "meta.json")) as fh:
            meta = json.load(fh)
        H = np.array(meta["cell"], dtype=float)
        planar = meta.get("dimension", 3) == 2
        with open(os.path.join(d, "particles.csv")) as fh:
            rows = list(csv.DictReader(fh))
        ids = [int(r["id"]) for r in rows]
        R = np.array([float(r["radius"]) for r in rows])
        with open(os.path.join(d, "contacts.csv")) as fh:
            crows = list(csv.DictReader(fh))
        if planar:
            if with_forces:
                raise ProbeError("assembly %r is 2D: prestress mode is 3D only" % d)
            if H.shape != (2, 2):
                raise ProbeError("meta.json: a 2D cell must be a 2x2 matrix")
            # The plane z = lz/2 of a cell whose z period keeps the collider legal.
            lz = Z_PERIOD_DIAMETERS * 2.0 * float(np.max(R)) if len(R) else 1.0
            H = np.array([[H[0, 0], H[0, 1], 0.0], [H[1, 0], H[1, 1], 0.0], [0.0, 0.0, lz]])
            X = np.array([[float(r["x"]), float(r["y"]), 0.5 * lz] for r in rows])
            contacts = [(int(r["p"]), int(r["q"]), (int(r["sx"]), int(r["sy"]), 0)) for r in crows]
        else:
            X = np.array([[float(r["x"]), float(r["y"]), float(r["z"])] for r in rows])
            contacts = [(int(r["p"]), int(r["q"]), (int(r["sx"]), int(r["sy"]), int(r["sz"]))) for r in crows]
        if with_forces:
            missing = [k for k in ("fx", "fy", "fz", "overlap") if k not in (crows[0] if crows else {})]
            if missing or "kn" not in meta:
                raise ProbeError("assembly %r lacks the reference forces prestress mode needs (contacts.csv "
                                 "columns fx,fy,fz,overlap and meta.json kn, as generate.py writes them)" % d)
            F = np.array([[float(r["fx"]), float(r["fy"]), float(r["fz"])] for r in crows])
            overlaps = np.array([float(r["overlap"]) for r in crows])
            kn_assembly = float(meta["kn"])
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
    if not with_forces:
        return ids, H, X, R, out
    if not kn_assembly > 0:
        raise ProbeError("meta.json: kn must be > 0")
    return ids, H, X, R, out, (F, overlaps, kn_assembly)


def assembly_dimension(d):
    try:
        with open(os.path.join(d, "meta.json")) as fh:
            return int(json.load(fh).get("dimension", 3))
    except (OSError, ValueError, TypeError) as exc:
        raise ProbeError("cannot read assembly %r: %s" % (d, exc))


def mat3(a):
    return Matrix3(*[float(x) for x in np.asarray(a).reshape(9)])


def np3(m):
    return np.array([[m[i, j] for j in range(3)] for i in range(3)])


def build_scene(p, H, X, R, contacts, prestress=None):
    """Fresh scene at the reference state, nothing moving: zero force in every listed contact, or, given
    prestress (Nc x 3, the rescaled forces on p by q), the real normal force kn*delta and that tangential
    force. O.forces then holds the reference resultants."""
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
        if prestress is None:
            ph.unp = I.geom.penetrationDepth  # zero normal force at the reference positions
            ph.shearForce = Vector3.Zero
            ph.normalForce = Vector3.Zero
    if prestress is not None:
        expected = set_prestress(inters, prestress, p["kn"])
        # A second blocked step: the law now sees a non-fresh interaction and keeps the shear force, and
        # O.forces gets the resultants of the prestress (the first step's were computed without it).
        O.run(1, True)
        check_prestress(inters, expected)
    for b in O.bodies:
        b.state.blockedDOFs = p.get("free_dofs_blocked", "")
    return inters


def set_prestress(inters, prestress, kn):
    """Returns the forces on id1 by id2 the contacts should now carry."""
    expected = []
    for (I, flip), f in zip(inters, prestress):
        ph, n = I.phys, np.array(I.geom.normal)  # n from id1 to id2
        ph.unp = 0.0  # Fn = kn*penetrationDepth: the listed normal force, once rescaled
        ft = f - f.dot(n) * n  # the tangential part does not depend on the sign of n
        # The force on id1 is -(normalForce + shearForce). Stored as (p, q), that is f, so shearForce = -ft;
        # stored as (q, p), it is -f (the force on q by p), so shearForce = +ft.
        ph.shearForce = Vector3(*(ft if flip else -ft))
        ph.normalForce = kn * I.geom.penetrationDepth * Vector3(*n)
        expected.append(-(np.array(ph.normalForce) + np.array(ph.shearForce)))
    return np.array(expected)


def check_prestress(inters, expected):
    """The law must have kept the shear forces set before the second step (it zeroes them on a fresh
    interaction, and would silently do so again if the step count were off)."""
    err = np.max(np.linalg.norm(np.array(contact_forces(inters)) - expected, axis=1))
    scale = np.mean(np.linalg.norm(expected, axis=1))
    if not err <= 1e-9 * scale:
        raise ProbeError("prestress not kept by the contact law: max |f_yade - f_set| = %r (mean |f| %r)"
                         % (err, scale))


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


def residuals(inters, R, ref=None):
    """Residual normalised by the mean contact force, or, given ref (Nc x 3, forces on id1), by the mean
    change of the contact forces from ref."""
    if ref is None:
        fc = np.mean([f.norm() for f in contact_forces(inters)])
    else:
        fc = np.mean(np.linalg.norm(np.array(contact_forces(inters)) - ref, axis=1))
    if not fc > 0:
        return float("inf"), float("inf")
    F = np.array([O.forces.f(i).norm() for i in range(len(R))])
    T = np.array([O.forces.t(i).norm() for i in range(len(R))]) / R
    return max(F.mean(), T.mean()) / fc, max(F.max(), T.max()) / fc


def stress(inters, planar=False):
    """Per volume; planar, per area of the cell's x-y face (V = A lz): the 2D stress."""
    H = np3(O.cell.hSize)
    sig = np.zeros((3, 3))
    for I, _ in inters:  # f (x) l is the same whichever way the pair is stored
        f = -np.array(I.phys.normalForce + I.phys.shearForce)
        l = (np.array(O.bodies[I.id2].state.pos) + H.dot(np.array(I.cellDist, dtype=float))
             - np.array(O.bodies[I.id1].state.pos))
        sig += np.outer(f, l)
    if planar:
        return sig / abs(H[0, 0] * H[1, 1] - H[0, 1] * H[1, 0])
    return sig / abs(np.linalg.det(H))


def normal_forces(inters):
    """kn*(penetrationDepth - unp) per contact, compression positive."""
    return np.array([I.phys.normalForce.dot(I.geom.normal) for I, _ in inters])


def check_intact(inters, nc):
    if O.interactions.countReal() != nc:
        raise ProbeError("number of interactions changed: %d, expected %d" % (O.interactions.countReal(), nc))
    for I, _ in inters:
        if not I.isReal or I.phys.cohesionBroken:
            raise ProbeError("contact %d-%d broke" % (I.id1, I.id2))


def relax(p, inters, R, nc, steps, ref=None, watch=None, what="relaxation"):
    """Run until residual < tol (see residuals() for ref); steps counts from the given value. watch, if
    given, is called at every residual evaluation; what names the relaxation in error messages (frozen
    mode's default keeps its messages as they were)."""
    where = "" if what == "relaxation" else " (%s)" % what
    res = res_max = float("inf")
    while True:
        O.run(CHUNK, True)
        steps += CHUNK
        check_intact(inters, nc)
        res, res_max = residuals(inters, R, ref)
        if watch is not None:
            watch()
        if not math.isfinite(res) or res > 1e6:
            raise ProbeError("%s diverged (residual %r at step %d; time step too large?)" % (what, res, steps))
        if res < p["tol"]:
            return res, res_max, steps
        if steps >= p["max_steps"]:
            raise ProbeError("no equilibrium within max_steps=%d%s: residual %r > tol %r"
                             % (p["max_steps"], where, res, p["tol"]))


def strain_tensor(p, direction):
    e = p["strain"] * np.asarray(direction)
    return e, np.array([[e[0], e[5], e[4]], [e[5], e[1], e[3]], [e[4], e[3], e[2]]])


def min_overlap_ratio(inters):
    """min delta/|l| over the contacts in compression (the strain that opens the first of them)."""
    best = float("inf")
    for I, _ in inters:
        if I.phys.normalForce.dot(I.geom.normal) > 0:
            d = I.geom.penetrationDepth
            l = O.bodies[I.id1].shape.radius + O.bodies[I.id2].shape.radius - d
            best = min(best, d / l)
    return best


def probe_path_prestress(p, direction, H, X, R, contacts, prestress):
    t0 = time.time()
    inters = build_scene(p, H, X, R, contacts, prestress)
    check_reference(inters, H, X, R)
    nc = len(inters)
    check_intact(inters, nc)
    H0 = np3(O.cell.hSize)
    init_res, init_res_max = residuals(inters, R)
    init_sig = stress(inters)
    fn_min = [float(np.min(normal_forces(inters)))]

    def watch():
        fn_min[0] = min(fn_min[0], float(np.min(normal_forces(inters))))

    # Static equilibrium at the reference cell first: the strained state must be compared with an
    # equilibrium, not with the listed forces' slight imbalance.
    ref_res, ref_res_max, ref_steps = relax(p, inters, R, nc, 0, watch=watch, what="reference relaxation")
    sig0 = stress(inters)
    f0 = np.array(contact_forces(inters))
    fn0 = normal_forces(inters)
    if "reference_state" not in p:
        # The state every path probes (the same relaxation each time): its positions and the forces on
        # p by q in the assembly's orientation, for the prestressed solution on exactly this state.
        p["reference_state"] = {
            "positions": [[float(O.bodies[i].state.pos[k]) for k in range(3)] for i in range(len(X))],
            "forces": [[float(x) for x in (-f if flip else f)] for f, (_, flip) in zip(f0, inters)]}
    if p["auto_safety"] > 0 and "strain_used" not in p:
        # The strain is chosen on the state probed: after this relaxation (the same for every path).
        ratio = min_overlap_ratio(inters)
        p["reference_min_overlap_ratio"] = ratio
        p["strain"] = min(p["strain"], p["auto_safety"] * ratio)
        p["strain_used"] = p["strain"]
    e, eps = strain_tensor(p, direction)
    # The same one-step strain as frozen mode (see probe_path).
    O.cell.velGrad = mat3(eps / O.dt)
    O.run(1, True)
    O.cell.velGrad = Matrix3.Zero
    res, res_max, steps = relax(p, inters, R, nc, 1, ref=f0, watch=watch)
    applied = np3(O.cell.hSize).dot(np.linalg.inv(H0)) - np.eye(3)
    if np.max(np.abs(applied - eps)) > 1e-6 * p["strain"]:
        raise ProbeError("cell strain %r differs from the imposed %r" % (applied.tolist(), eps.tolist()))
    sig = stress(inters)
    fn = normal_forces(inters)
    return {"direction": list(direction), "strain": [float(x) for x in e],
            "applied_strain": applied.tolist(), "stress": sig.tolist(),
            "residual": float(res), "residual_max": float(res_max), "steps": steps,
            "seconds": time.time() - t0,
            "initial_stress": init_sig.tolist(), "initial_residual": float(init_res),
            "initial_residual_max": float(init_res_max),
            "reference_stress": sig0.tolist(), "reference_residual": float(ref_res),
            "reference_residual_max": float(ref_res_max), "reference_steps": ref_steps,
            "min_normal_force": fn_min[0], "tension_contacts": int(np.sum(fn < 0)),
            "opened_contacts": int(np.sum((fn0 > 0) & (fn < 0)))}


def probe_path(p, direction, H, X, R, contacts):
    t0 = time.time()
    e, eps = strain_tensor(p, direction)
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
    res, res_max, steps = relax(p, inters, R, nc, 1)
    applied = np3(O.cell.hSize).dot(np.linalg.inv(H0)) - np.eye(3)
    if np.max(np.abs(applied - eps)) > 1e-6 * p["strain"]:
        raise ProbeError("cell strain %r differs from the imposed %r" % (applied.tolist(), eps.tolist()))
    planar = p.get("free_dofs_blocked") == "zXY"
    if planar:
        dz = max(abs(b.state.pos[2] - X[0][2]) for b in O.bodies)
        if dz > 1e-12 * H[2, 2]:
            raise ProbeError("a disk left its plane by %r" % dz)
    sig = stress(inters, planar)
    return {"direction": list(direction), "strain": [float(x) for x in e],
            "applied_strain": applied.tolist(), "stress": sig.tolist(),
            "residual": float(res), "residual_max": float(res_max), "steps": steps,
            "seconds": time.time() - t0}


def check_listed_forces(H, X, R, contacts, F, overlaps, kn_assembly):
    """The overlap column must match the geometry and the listed normal forces must be -kn_assembly times
    the overlaps: otherwise the prestress would not be the state these files describe. Returns the largest
    |f.n + kn_assembly*overlap| / mean |f|. It is not zero: YADE rotates a stored shear force by a
    linearised rotation and never projects it back onto the tangent plane, so the shear force of a long-lived
    contact has a small normal component (up to ~3e-4 of it on generate.py's packings, ~1e-4 of the mean
    contact force). Prestress mode drops it (normal force kn*delta exactly, shear force tangential)."""
    worst = 0.0
    for (a, b, s), f, ov in zip(contacts, F, overlaps):
        l = X[b] + H.dot(s) - X[a]
        d = np.linalg.norm(l)
        if abs(R[a] + R[b] - d - ov) > 1e-9 * (R[a] + R[b]):
            raise ProbeError("contacts.csv: contact %d-%d: overlap column %r differs from the geometry's %r"
                             % (a, b, ov, R[a] + R[b] - d))
        worst = max(worst, abs(f.dot(l / d) + kn_assembly * ov))  # f on p by q points from q to p
    scale = np.mean(np.linalg.norm(F, axis=1))
    if not worst <= 1e-3 * scale:  # a wrong kn or sign gives O(1)
        raise ProbeError("contacts.csv: normal forces differ from -meta.kn * overlap by up to %r (mean |f| %r);"
                         " wrong kn in meta.json or wrong sign of the forces?" % (worst, scale))
    return worst / scale


def main():
    if len(sys.argv) != 2:
        fail("usage: yade -n -j1 -x probe.py params.json", 2)
    p = read_params(sys.argv[1])
    t0 = time.time()
    extra = {}
    if p["mode"] == "prestress":
        ids, H, X, R, contacts, (F, overlaps, kn_assembly) = read_assembly(p["assembly"], with_forces=True)
        mismatch = check_listed_forces(H, X, R, contacts, F, overlaps, kn_assembly)
        scale = p["kn"] / kn_assembly
        prestress = F * scale
        extra = {"assembly_kn": kn_assembly, "force_scale": scale, "listed_normal_mismatch": mismatch}
    else:
        ids, H, X, R, contacts = read_assembly(p["assembly"])
    planar = assembly_dimension(p["assembly"]) == 2
    if planar:
        if any(abs(x) > 0 for path in p["paths"] for x in path[2:5]):
            raise ProbeError("a 2D assembly takes in-plane paths only (e33 = e23 = e13 = 0)")
        p["free_dofs_blocked"] = "zXY"  # u_z, R omega_x, R omega_y stay zero: the planar problem
    results = []
    for direction in p["paths"]:
        if p["mode"] == "prestress":
            r = probe_path_prestress(p, direction, H, X, R, contacts, prestress)
            sig = np.array(r["stress"]) - np.array(r["reference_stress"])
        else:
            r = probe_path(p, direction, H, X, R, contacts)
            sig = np.array(r["stress"])
        results.append(r)
        e0 = p["strain"]
        # human-readable self-check; the moduli proper are computed by the Rust side
        print("PATH %s steps=%d residual=%.3g tr(sigma)/(%d e0 kn)=%r (s11-s22)/(4 e0 kn)=%r %.2fs"
              % (direction, r["steps"], r["residual"], 4 if planar else 9,
                 np.trace(sig) / ((4 if planar else 9) * e0 * p["kn"]),
                 (sig[0, 0] - sig[1, 1]) / (4 * e0 * p["kn"]), r["seconds"]))
        sys.stdout.flush()
    out = {"engine": "yade", "engine_version": yade.config.version, "mode": p["mode"],
           "avoid_granular_ratcheting": p["avoid_granular_ratcheting"], "kn": p["kn"], "kt": p["kt"],
           "e0": p["strain"], "tol": p["tol"], "damping": p["damping"], "dt": O.dt,
           "assembly": os.path.abspath(p["assembly"]), "paths": results,
           "contacts": len(contacts), "particles": len(ids), "seconds": time.time() - t0}
    if planar:
        out["dimension"] = 2
    out.update(extra)
    if "reference_state" in p:
        out["reference_state"] = p["reference_state"]
    if "strain_used" in p:
        out["strain_used"] = p["strain_used"]
        out["reference_min_overlap_ratio"] = p["reference_min_overlap_ratio"]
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
