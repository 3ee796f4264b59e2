"""Type stubs of the compiled half of lafield (``lafield._native``)."""

from os import PathLike
from typing import Any, Dict, Mapping, Optional, Sequence, Union

import numpy as np
import numpy.typing as npt

_Path = Union[str, "PathLike[str]"]

__version__: str

class Assembly:
    """A periodic sphere assembly: particles, contacts with image shifts, the cell.

    Validated on construction with the library's checks and messages (as ``predict`` reading files, with
    the array name and 0-based row in place of file and line): non-finite numbers, non-positive radii,
    duplicate ids, unknown ids, self-contacts, duplicate contacts (either orientation), a singular cell,
    zero-length branch vectors, particles that do not touch (gap > 1e-9 (R_p + R_q)). ``ValueError``.
    """

    def __init__(
        self,
        positions: npt.ArrayLike,
        radii: npt.ArrayLike,
        contacts: npt.ArrayLike,
        shifts: npt.ArrayLike,
        cell: npt.ArrayLike,
        ids: Optional[npt.ArrayLike] = None,
        forces: Optional[npt.ArrayLike] = None,
        overlaps: Optional[npt.ArrayLike] = None,
        meta: Optional[Mapping[str, Any]] = None,
        max_gap: Optional[float] = None,
    ) -> None:
        """positions (N, 3); radii (N,); contacts (M, 2) particle ids (p, q); shifts (M, 3) integer image
        shift of q, branch vector ``l = X_q + H s - X_p``; cell (3, 3) H, its columns the cell vectors;
        ids (N,) (default 0..N-1); forces (M, 3) force on p by q and overlaps (M,), kept as the
        ``fx, fy, fz`` and ``overlap`` contact columns; meta: the other keys of meta.json (e.g. ``kn``);
        max_gap: the largest gap (absolute) a contact may show (arrays: strict rule by default)."""
    @staticmethod
    def read(dir: _Path, max_gap: Optional[float] = None) -> Assembly:
        """Reads and validates an assembly directory (particles.csv, contacts.csv, meta.json); max_gap:
        the largest gap a listed contact may show (default: detected from the file's digits)."""
    def write(self, dir: _Path) -> None:
        """Writes the three files into dir with shortest round-trip floats (read after write is exact)."""
    def stats(self) -> Dict[str, Any]:
        """The statistics of ``lafield-validate stats --json``."""
    def network(self) -> Assembly:
        """The non-rattler network (particles with < 3 contacts removed iteratively), extra columns kept."""
    @property
    def ids(self) -> npt.NDArray[np.int64]: ...
    @property
    def positions(self) -> npt.NDArray[np.float64]: ...
    @property
    def radii(self) -> npt.NDArray[np.float64]: ...
    @property
    def contacts(self) -> npt.NDArray[np.int64]: ...
    @property
    def shifts(self) -> npt.NDArray[np.int64]: ...
    @property
    def cell(self) -> npt.NDArray[np.float64]: ...
    @property
    def meta(self) -> Dict[str, Any]: ...
    @property
    def contact_columns(self) -> Dict[str, list[str]]: ...
    def __len__(self) -> int: ...
    def __eq__(self, other: object) -> bool: ...

def predict(
    assembly: Assembly,
    kt_kn: float = 0.8,
    shells: Sequence[int] = ...,
    exact: bool = True,
    convention: str = "paper",
    prestress: Optional[str] = None,
    lever: str = "mid-overlap",
    tolerance: float = 1e-10,
) -> Dict[str, Any]:
    """The ``predict --json`` object as a dict (use ``lafield.predict`` for rows with arrays)."""

def fields(
    assembly: Assembly,
    kt_kn: float = 0.8,
    shells: Sequence[int] = ...,
    exact: bool = True,
    convention: str = "paper",
    tolerance: float = 1e-10,
) -> Dict[str, npt.NDArray[Any]]:
    """``ids`` and, per estimator (``exact``, ``laf-<m>``), a (6, N, 6) array: [probe, particle, dof]."""
