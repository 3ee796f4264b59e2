"""read → write → read is exact, from files and from arrays; extra columns and meta survive."""

import numpy as np
import pytest

import lafield
from conftest import FIXTURES

NAMES = sorted(p.name for p in FIXTURES.iterdir() if (p / "particles.csv").exists())


@pytest.mark.parametrize("name", NAMES)
def test_read_write_read(name, tmp_path):
    a = lafield.Assembly.read(FIXTURES / name)
    a.write(tmp_path / "a")
    b = lafield.Assembly.read(tmp_path / "a")
    assert a == b
    assert np.array_equal(a.positions, b.positions) and np.array_equal(a.radii, b.radii)
    assert a.meta == b.meta and a.contact_columns == b.contact_columns
    b.write(tmp_path / "b")
    for f in ("particles.csv", "contacts.csv", "meta.json"):
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes()


def test_arrays_round_trip(tmp_path):
    a = lafield.Assembly.read(FIXTURES / "yade-p7e-3-500")
    cols = a.contact_columns
    forces = np.array([[float(x) for x in cols[k]] for k in ("fx", "fy", "fz")]).T
    b = lafield.Assembly(a.positions, a.radii, a.contacts, a.shifts, a.cell, ids=a.ids, forces=forces,
                         overlaps=np.array([float(x) for x in cols["overlap"]]), meta=a.meta)
    b.write(tmp_path / "b")
    c = lafield.Assembly.read(tmp_path / "b")
    assert c == b
    # The columns come back as the same numbers (Rust writes 1e-5 where the file had Python's 1e-05).
    for k in ("fx", "fy", "fz", "overlap"):
        assert [float(x) for x in c.contact_columns[k]] == [float(x) for x in cols[k]]
    for k in ("ids", "positions", "radii", "contacts", "shifts", "cell"):
        assert np.array_equal(getattr(a, k), getattr(c, k))


def test_network_removes_rattlers():
    a = lafield.Assembly.read(FIXTURES / "yade-p7e-3-500")
    s = a.stats()
    n = a.network()
    assert len(n) == s["particles"] - s["rattlers"]
    assert n.stats()["rattlers"] == 0
    assert len(n.contacts) == s["network_contacts"]
    assert set(n.ids) <= set(a.ids)
    # The prediction only sees the network, so removing the rattlers first changes nothing.
    pa, pn = lafield.predict(a, shells=(1,)), lafield.predict(n, shells=(1,))
    assert pa.get("exact").k == pn.get("exact").k and pa.get("laf", 1).g == pn.get("laf", 1).g
