"""lafield in-process: elastic moduli of periodic sphere packings from their contact networks.

The Rust library does the work (``lafield._native``); this package adds numpy-friendly results.

>>> import lafield
>>> a = lafield.Assembly.read("fixtures/yade-p7e-3-500")
>>> p = lafield.predict(a, kt_kn=0.8, shells=(3,))
>>> p.get("laf", m=3).k                                      # K R̄/kn, stress-based
>>> p.to_records()                                           # a list of dicts, e.g. for pandas

Moduli are dimensionless (``K R̄/kn``, ``G R̄/kn``, R̄ the mean radius of the non-rattlers), as in
``lafield-validate predict --json``. Bad input raises ``ValueError`` with the library's message, an
unreadable or unwritable file ``OSError``, a failed solve ``RuntimeError``; Ctrl-C stops a prediction
between its solves (``KeyboardInterrupt``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any, Dict, Iterable, List, Optional, Sequence, Union

import numpy as np

from . import _native
from ._native import Assembly

__all__ = ["Assembly", "Estimate", "Prediction", "predict", "fields", "__version__"]
__version__: str = _native.__version__


@dataclass(frozen=True)
class Estimate:
    """One row of a prediction: an estimator, its shell order and basis, the moduli.

    The fields are those of a ``predict --json`` ``estimates`` entry; ``stiffness`` is the dimensionless
    Mandel stiffness ``M R̄/kn`` as a (6, 6) array (None for ``uniform-analytical``).
    """

    method: str
    m: Optional[int]
    basis: str
    k: float
    g: float
    k_iso: float
    g_iso: float
    dev_k: Optional[float]
    dev_g: Optional[float]
    seconds: float
    stiffness: Optional[np.ndarray]
    warning: Optional[str] = None

    @classmethod
    def from_json(cls, row: Dict[str, Any]) -> "Estimate":
        s = row.get("stiffness")
        return cls(
            method=row["method"],
            m=row.get("m"),
            basis=row["basis"],
            k=row["k"],
            g=row["g"],
            k_iso=row["k_iso"],
            g_iso=row["g_iso"],
            dev_k=row.get("dev_k"),
            dev_g=row.get("dev_g"),
            seconds=row["seconds"],
            stiffness=None if s is None else np.array(s, dtype=float),
            warning=row.get("warning"),
        )

    def to_dict(self) -> Dict[str, Any]:
        """The row as a dict (``stiffness`` stays a (6, 6) array)."""
        return {
            "method": self.method,
            "m": self.m,
            "basis": self.basis,
            "k": self.k,
            "g": self.g,
            "k_iso": self.k_iso,
            "g_iso": self.g_iso,
            "dev_k": self.dev_k,
            "dev_g": self.dev_g,
            "seconds": self.seconds,
            "stiffness": self.stiffness,
            "warning": self.warning,
        }


@dataclass(frozen=True)
class Prediction:
    """Every estimate at one stiffness ratio: the object of ``predict --json``.

    ``assembly`` (particles, rattlers, contacts, network_contacts, z, solid fractions), ``shells`` (per
    shell order: sizes, singular shells, condition bound, seconds) and ``exact`` (residual, iterations,
    condition estimate, seconds) are the CLI's dicts; ``estimates`` its rows as ``Estimate``.
    """

    kt_kn: float
    assembly: Dict[str, Any]
    estimates: List[Estimate]
    shells: List[Dict[str, Any]]
    exact: Optional[Dict[str, Any]]
    raw: Dict[str, Any] = field(repr=False)

    def get(self, method: str, m: Optional[int] = None, basis: str = "stress") -> Estimate:
        """The row of a method (``uniform-analytical``, ``uniform``, ``exact``, ``exact-prestressed``,
        ``laf``), shell order and basis; ``KeyError`` if the prediction has none."""
        for e in self.estimates:
            if e.method == method and e.m == m and e.basis == basis:
                return e
        raise KeyError(f"no estimate {method!r} m={m!r} basis={basis!r}")

    def to_records(self) -> List[Dict[str, Any]]:
        """One dict per row (``pandas.DataFrame(p.to_records())``), with ``kt_kn`` added."""
        return [dict(e.to_dict(), kt_kn=self.kt_kn) for e in self.estimates]


def predict(
    assembly: Union[Assembly, str, os.PathLike],
    kt_kn: float = 0.8,
    shells: Iterable[int] = (1, 2, 3),
    exact: bool = True,
    convention: str = "paper",
    prestress: Optional[str] = None,
    max_gap: Optional[float] = None,
    *,
    lever: str = "mid-overlap",
    tolerance: float = 1e-10,
) -> Prediction:
    """Predicts the moduli of the assembly's non-rattler network by every estimator.

    Same computation and numbers as ``lafield-validate predict --json`` on the same assembly.

    Args:
        assembly: an ``Assembly`` (from arrays, ``Assembly.read`` or ``lafield.yade.from_scene``), or the
            path of an assembly directory, read with ``max_gap``.
        kt_kn: tangential over normal contact stiffness, finite and >= 0.
        shells: LAF shell orders m (each >= 1); empty for none.
        exact: also solve the exact global problem (Eq. 22), which the deviations refer to.
        convention: contact kinematics, ``"paper"``, ``"mid-overlap"`` or ``"yade"`` (the latter is
            non-symmetric: give ``shells=()``).
        prestress: ``None``, ``"columns"`` (reference forces from the ``fx, fy, fz`` contact columns) or
            ``"overlaps"`` (``kn δ``, normal only): adds the ``exact-prestressed`` row; needs ``kn`` in
            the assembly's meta.
        max_gap: the largest gap (absolute) a listed contact may show when ``assembly`` is a path
            (limited-precision files; ``None``: detected from the file's digits). For an ``Assembly``,
            give it when the assembly is built or read instead (a value here raises ``ValueError``).
        lever: lever arm of the prestressed solution, ``"mid-overlap"`` or ``"radius"``.
        tolerance: relative residual of the exact solve.

    Raises:
        ValueError: bad options, an empty network. RuntimeError: a solve that did not converge.
        KeyboardInterrupt: Ctrl-C (honoured between solves; the GIL is released while solving).
    """
    if not isinstance(assembly, Assembly):
        assembly = Assembly.read(os.fspath(assembly), max_gap=max_gap)
    elif max_gap is not None:
        raise ValueError(
            "max_gap applies when an assembly is read or built: use Assembly.read(dir, max_gap=...) "
            "or Assembly(..., max_gap=...), or pass the directory's path to predict"
        )
    shells = [int(m) for m in shells]
    raw = _native.predict(
        assembly,
        kt_kn=float(kt_kn),
        shells=shells,
        exact=bool(exact),
        convention=convention,
        prestress=prestress,
        lever=lever,
        tolerance=float(tolerance),
    )
    return Prediction(
        kt_kn=raw["kt_kn"],
        assembly=raw["assembly"],
        estimates=[Estimate.from_json(r) for r in raw["estimates"]],
        shells=raw["shells"],
        exact=raw.get("exact"),
        raw=raw,
    )


def fields(
    assembly: Assembly,
    kt_kn: float = 0.8,
    shells: Sequence[int] = (1, 2, 3),
    exact: bool = True,
    convention: str = "paper",
    *,
    tolerance: float = 1e-10,
) -> Dict[str, np.ndarray]:
    """The fluctuation fields U' of the non-rattler network, per estimator.

    Returns a dict: ``"ids"`` the network's particle ids (N,), then ``"exact"`` and ``"laf-<m>"`` for
    each shell order, each a (6, N, 6) array ``F`` with ``F[b]`` the (N, 6) field of Mandel unit probe b
    (columns: the generalised displacement ``[u_x, u_y, u_z, R ω_x, R ω_y, R ω_z]`` per unit strain).
    """
    return _native.fields(
        assembly,
        kt_kn=float(kt_kn),
        shells=[int(m) for m in shells],
        exact=bool(exact),
        convention=convention,
        tolerance=float(tolerance),
    )
