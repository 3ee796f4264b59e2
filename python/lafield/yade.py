"""The running YADE scene as a lafield assembly (inside ``yade -n -x script.py``).

>>> import lafield, lafield.yade
>>> a = lafield.yade.from_scene(O)                       # O: YADE's Omega, in the script's namespace
>>> lafield.predict(a, kt_kn=0.8, shells=(3,)).get("laf", m=3).k

The same export as ``yade_scripts/generate.py`` (so the same state gives the same assembly): centres wrapped
into the cell, image shifts from ``I.cellDist`` plus the wrap, forces on id1 by id2 and overlaps as the
``fx, fy, fz, overlap`` columns that ``predict(..., prestress="columns")`` reads.
"""

from __future__ import annotations

from typing import Any, Optional

import numpy as np

from . import Assembly

__all__ = ["from_scene"]


def _matrix(m: Any) -> np.ndarray:
    return np.array([[m[i, j] for j in range(3)] for i in range(3)], dtype=float)


def from_scene(O: Any, forces: bool = False, kn: Optional[float] = None, kt: Optional[float] = None) -> Assembly:
    """Builds the assembly of the running periodic YADE scene.

    Args:
        O: YADE's ``Omega`` (the ``O`` of a YADE script).
        forces: also export each contact's force (on id1 by id2, ``-(normalForce + shearForce)``) and overlap
            (``R1 + R2 - |l|`` at the current positions) as the ``fx, fy, fz, overlap`` columns, and ``kn``/``kt`` in the meta,
            for ``prestress="columns"``.
        kn, kt: the contact stiffnesses to record in the meta; by default the (common) ``phys.kn`` and
            ``phys.ks`` of the contacts (``ValueError`` if they differ from contact to contact).

    Spheres are ``O.bodies`` with a ``Sphere`` shape (other bodies are skipped, and so are their
    interactions); contacts are the real ``O.interactions`` between spheres whose centres, at the current
    positions, are at most ``R1 + R2`` apart (a real interaction can lag the positions by one step and have
    just opened). Ids are YADE's body ids.

    Raises:
        ValueError: a scene that is not periodic, has no spheres, or is not a valid assembly (the library's
            message, e.g. a duplicate contact).
    """
    if not O.periodic:
        raise ValueError("the YADE scene is not periodic (O.periodic is False): lafield needs a periodic cell")
    spheres = [b for b in O.bodies if b is not None and type(b.shape).__name__ == "Sphere"]
    if not spheres:
        raise ValueError("the YADE scene has no spheres")
    H = _matrix(O.cell.hSize)
    Hinv = np.linalg.inv(H)
    ids = np.array([b.id for b in spheres], dtype=np.int64)
    row = {int(i): k for k, i in enumerate(ids)}
    pos = np.array([list(b.state.pos) for b in spheres], dtype=float)
    rad = np.array([b.shape.radius for b in spheres], dtype=float)
    # Wrap the centres into the cell (fractional coordinates in [0, 1)); the image shifts absorb the wrap.
    # Same arithmetic as yade_scripts/generate.py, so that both exports of one state are identical.
    k = np.floor(pos.dot(Hinv.T))
    wrapped = pos - k.dot(H.T)
    ki = k.astype(np.int64)

    pairs, shifts, f, ov, kns, kts = [], [], [], [], set(), set()
    for I in O.interactions:
        if not I.isReal:
            continue
        a, b = row.get(I.id1), row.get(I.id2)
        if a is None or b is None:
            continue
        s = np.array(list(I.cellDist), dtype=np.int64) + ki[b] - ki[a]
        l = wrapped[b] + H.dot(s) - wrapped[a]
        overlap = rad[a] + rad[b] - np.linalg.norm(l)
        if overlap < 0:
            continue
        pairs.append((I.id1, I.id2))
        shifts.append(s)
        if forces:
            f.append(-np.array(I.phys.normalForce + I.phys.shearForce, dtype=float))
            ov.append(float(overlap))
            kns.add(float(I.phys.kn))
            kts.add(float(I.phys.ks))
    contacts = np.array(pairs, dtype=np.int64).reshape(-1, 2)
    shift_array = np.array(shifts, dtype=np.int64).reshape(-1, 3)
    meta = {"provenance": {"engine": "yade", "source": "lafield.yade.from_scene", "iteration": int(O.iter)}}
    if not forces:
        return Assembly(wrapped, rad, contacts, shift_array, H, ids=ids, meta=meta)
    for name, given, seen in (("kn", kn, kns), ("kt", kt, kts)):
        if given is not None:
            meta[name] = float(given)
        elif len(seen) == 1:
            meta[name] = seen.pop()
        elif seen:
            raise ValueError(
                f"the contacts have {len(seen)} different {name} values: give from_scene(O, forces=True, {name}=...)"
            )
    return Assembly(
        wrapped,
        rad,
        contacts,
        shift_array,
        H,
        ids=ids,
        forces=np.array(f, dtype=float).reshape(-1, 3),
        overlaps=np.array(ov, dtype=float),
        meta=meta,
    )
