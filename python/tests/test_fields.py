"""lafield.fields: shapes, ids, and physics of the fields."""

import numpy as np

import lafield
from conftest import FIXTURES


def test_shapes_and_ids():
    a = lafield.Assembly.read(FIXTURES / "jammed-z6-500")
    f = lafield.fields(a, kt_kn=0.8, shells=(1, 3))
    n = len(a.network())
    assert set(f) == {"ids", "exact", "laf-1", "laf-3"}
    assert np.array_equal(f["ids"], a.network().ids)
    for key in ("exact", "laf-1", "laf-3"):
        assert f[key].shape == (6, n, 6)
        assert np.all(np.isfinite(f[key]))
    # A disordered packing has genuine fluctuations, and larger shells approach the exact field
    # (measured: relative distance 0.78 at m = 1, 0.32 at m = 3 on this fixture).
    exact = f["exact"]
    assert np.abs(exact).max() > 1e-3
    err1 = np.linalg.norm(f["laf-1"] - exact) / np.linalg.norm(exact)
    err3 = np.linalg.norm(f["laf-3"] - exact) / np.linalg.norm(exact)
    assert err3 < 0.5 * err1 < 0.5


def test_perfect_lattice_deforms_affinely():
    """In the fcc lattice every particle is a centre of symmetry: the exact fluctuation vanishes."""
    f = lafield.fields(lafield.Assembly.read(FIXTURES / "fcc-2"), kt_kn=0.8, shells=(1,))
    assert np.abs(f["exact"]).max() < 1e-9
    assert np.abs(f["laf-1"]).max() < 1e-9


def test_no_tangential_stiffness_means_no_rotation_field():
    f = lafield.fields(lafield.Assembly.read(FIXTURES / "jammed-z6-500"), kt_kn=0.0, shells=(2,), exact=False)
    assert set(f) == {"ids", "laf-2"}
    assert np.abs(f["laf-2"][:, :, 3:]).max() == 0.0
