# -*- coding: utf-8 -*-
"""Export the current YADE scene as a lafield assembly directory (read it with
`lafield-validate import --format yade-export DIR --out ASSEMBLY`).

In your own YADE script, once the packing is where you want it (periodic cell, spheres), add:

    exec(open('/path/to/lafield/yade_scripts/export.py').read())
    export_assembly('my-packing')

(`exec` rather than `import`: YADE's own `yade/export.py` is on the path under the same name.)

What is written (full precision, Python's repr):
  particles.csv  id,x,y,z,radius       every spherical body (wrapped into the cell)
  contacts.csv   p,q,sx,sy,sz,fx,fy,fz,overlap,kn,ks
                 every *real* interaction of O.interactions: sx,sy,sz is I.cellDist corrected for the
                 wrap of both centres; f the force on id1 by id2 (normal + shear); overlap the
                 penetration depth; kn, ks the contact's stiffnesses
  meta.json      cell = O.cell.hSize (row-major, columns the cell vectors) and a provenance block
The exported image of every contact is checked against YADE's own overlap and normal.
"""
import json
import os
import sys
import time

import numpy as np

from yade import O, Sphere
import yade.config


class ExportError(Exception):
    pass


def export_assembly(out, extra_meta=None):
    """Writes O's spheres, real interactions and periodic cell to the directory `out`."""
    if not O.periodic:
        raise ExportError("the scene is not periodic (O.periodic is False): lafield assemblies are periodic")
    h = O.cell.hSize
    H = np.array([[h[i, j] for j in range(3)] for i in range(3)])
    Hinv = np.linalg.inv(H)
    spheres = [b for b in O.bodies if b is not None and isinstance(b.shape, Sphere)]
    if not spheres:
        raise ExportError("no spherical bodies in O.bodies")
    ids = set(b.id for b in spheres)
    pos = {b.id: np.array(list(b.state.pos)) for b in spheres}
    rad = {b.id: float(b.shape.radius) for b in spheres}
    # Wrap the centres into the cell; the image shifts absorb the wrap.
    k = {i: np.floor(Hinv.dot(x)) for i, x in pos.items()}
    wrapped = {i: pos[i] - H.dot(k[i]) for i in pos}
    rows = []
    for I in O.interactions:
        if not I.isReal:
            continue
        a, b = I.id1, I.id2
        if a not in ids or b not in ids:
            raise ExportError("interaction %d-%d involves a body that is not a sphere" % (a, b))
        s = np.array(I.cellDist, dtype=int) + k[b].astype(int) - k[a].astype(int)
        l = wrapped[b] + H.dot(s) - wrapped[a]
        dist = np.linalg.norm(l)
        overlap = rad[a] + rad[b] - dist
        if abs(overlap - I.geom.penetrationDepth) > 1e-9 * (rad[a] + rad[b]):
            raise ExportError("interaction %d-%d: exported overlap %r differs from YADE's %r (image shift?)"
                              % (a, b, overlap, I.geom.penetrationDepth))
        if np.linalg.norm(l / dist - np.array(list(I.geom.normal))) > 1e-9:
            raise ExportError("interaction %d-%d: exported normal differs from YADE's" % (a, b))
        f = -np.array(list(I.phys.normalForce + I.phys.shearForce))  # on id1 by id2
        rows.append((a, b, s, f, overlap, float(I.phys.kn), float(I.phys.ks)))
    os.makedirs(out, exist_ok=True)
    with open(os.path.join(out, "particles.csv"), "w") as fh:
        fh.write("id,x,y,z,radius\n")
        for b in spheres:
            x = wrapped[b.id]
            fh.write("%d,%r,%r,%r,%r\n" % (b.id, float(x[0]), float(x[1]), float(x[2]), rad[b.id]))
    with open(os.path.join(out, "contacts.csv"), "w") as fh:
        fh.write("p,q,sx,sy,sz,fx,fy,fz,overlap,kn,ks\n")
        for a, b, s, f, ov, kn, ks in rows:
            fh.write("%d,%d,%d,%d,%d,%r,%r,%r,%r,%r,%r\n"
                     % (a, b, s[0], s[1], s[2], float(f[0]), float(f[1]), float(f[2]), float(ov), kn, ks))
    meta = {
        "cell": [[float(H[i, j]) for j in range(3)] for i in range(3)],
        "provenance": {
            "engine": "yade", "engine_version": yade.config.version, "script": "yade_scripts/export.py",
            "user_script": os.path.abspath(sys.argv[0]) if sys.argv and sys.argv[0] else None,
            "iteration": O.iter, "time": O.time, "exported_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "particles": len(spheres), "contacts": len(rows),
        },
    }
    if extra_meta:
        meta.update(extra_meta)
    with open(os.path.join(out, "meta.json"), "w") as fh:
        json.dump(meta, fh, indent=1)
        fh.write("\n")
    return len(spheres), len(rows)
