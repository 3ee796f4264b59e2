"""lafield.predict equals `lafield-validate predict --json` on the bundled fixtures, row by row."""

import math

import numpy as np
import pytest

import lafield
from conftest import FIXTURES, cli_json

# Both sides run the same library code on the same floats; 1e-12 relative leaves room only for a
# difference in summation order, which there should not be (the solvers are deterministic).
TOL = 1e-12

CASES = [
    # fixture, kt/kn, shells, extra CLI args, extra Python kwargs
    ("yade-p7e-3-500", 0.8, (1, 2, 3), [], {}),
    ("jammed-z6-500", 0.2, (1, 2), [], {}),
    ("fcc-perturbed-3", 0.8, (1, 2, 3), [], {}),
    ("jammed-z4.5-500", 0.8, (1, 2), [], {}),  # floppy: LAF rows carry a warning
    ("jammed-poly10-600", 0.8, (2,), [], {}),
    ("yade-p7e-3-500", 0.8, (1,), ["--prestress", "columns"], {"prestress": "columns"}),
    ("yade-p7e-3-500", 0.8, (2,), ["--convention", "mid-overlap"], {"convention": "mid-overlap"}),
    ("yade-p3e-3-2000", 0.8, (), ["--convention", "yade"], {"convention": "yade"}),
    ("sc-3", 0.0, (1,), ["--no-exact"], {"exact": False}),
]


def close(a, b, scale):
    if a is None or b is None:
        return a is None and b is None
    return abs(a - b) <= TOL * max(abs(scale), 1e-300)


def shells_arg(shells):
    return ",".join(map(str, shells)) if shells else "none"


@pytest.mark.parametrize("name,kt_kn,shells,cli_args,kwargs", CASES, ids=[f"{c[0]}-{i}" for i, c in enumerate(CASES)])
def test_rows_equal_cli(name, kt_kn, shells, cli_args, kwargs):
    path = FIXTURES / name
    cli = cli_json("predict", "--assembly", str(path), "--kt-kn", str(kt_kn), "--shells", shells_arg(shells),
                   "--json", *cli_args)
    p = lafield.predict(lafield.Assembly.read(path), kt_kn=kt_kn, shells=shells, **kwargs)
    assert p.kt_kn == cli["kt_kn"]
    assert p.assembly == cli["assembly"]
    assert len(p.estimates) == len(cli["estimates"])
    for mine, theirs in zip(p.estimates, cli["estimates"]):
        assert (mine.method, mine.m, mine.basis) == (theirs["method"], theirs.get("m"), theirs["basis"])
        scale = max(abs(theirs["k"]), abs(theirs["g"]))
        for key in ("k", "g", "k_iso", "g_iso"):
            assert close(getattr(mine, key), theirs[key], scale), (mine.method, mine.m, key)
        for key in ("dev_k", "dev_g"):
            assert close(getattr(mine, key), theirs.get(key), 1.0), (mine.method, mine.m, key)
        assert mine.warning == theirs.get("warning")
        if theirs.get("stiffness") is None:
            assert mine.stiffness is None
        else:
            s = np.array(theirs["stiffness"])
            assert mine.stiffness.shape == (6, 6)
            assert np.max(np.abs(mine.stiffness - s)) <= TOL * np.max(np.abs(s))
        assert mine.seconds >= 0.0
    assert [s["m"] for s in p.shells] == [s["m"] for s in cli["shells"]]
    for mine, theirs in zip(p.shells, cli["shells"]):
        for key in ("inner_mean", "inner_min", "inner_max", "singular_shells", "zero_modes"):
            assert mine[key] == theirs[key]
    assert (p.exact is None) == (cli.get("exact") is None)
    if p.exact is not None:
        assert p.exact["iterations"] == cli["exact"]["iterations"]


def test_physics_of_the_rows():
    """Not only equal to the CLI, also right: exact below the uniform-strain bound, bulk probe = projection."""
    p = lafield.predict(lafield.Assembly.read(FIXTURES / "jammed-z6-500"), kt_kn=0.8, shells=(1, 2, 3))
    uniform, exact = p.get("uniform"), p.get("exact")
    assert 0 < exact.k <= uniform.k and 0 < exact.g <= uniform.g
    for e in p.estimates:
        if e.stiffness is None:
            continue
        assert math.isclose(e.k, e.k_iso, rel_tol=1e-12)
        # Energy-based stiffnesses are ΔᵀSΔ sums, symmetric to rounding; the exact stress-based one is
        # symmetric up to the solve's residual (1e-10 relative, times a modest condition number).
        scale = np.abs(e.stiffness).max()
        if e.basis == "energy":
            assert np.allclose(e.stiffness, e.stiffness.T, rtol=0, atol=1e-12 * scale)
        if e.method == "exact":
            assert np.allclose(e.stiffness, e.stiffness.T, rtol=0, atol=1e-8 * scale)
    # The energy-based LAF is an upper bound of the exact energy (minimum potential energy).
    for m in (1, 2, 3):
        assert p.get("laf", m, "energy").k >= exact.k * (1 - 1e-12)


def test_records_for_pandas():
    p = lafield.predict(lafield.Assembly.read(FIXTURES / "sc-3"), kt_kn=0.8, shells=(1,))
    records = p.to_records()
    assert len(records) == len(p.estimates)
    assert {"method", "m", "basis", "k", "g", "k_iso", "g_iso", "dev_k", "dev_g", "seconds", "stiffness",
            "kt_kn"} <= set(records[0])
    assert records[0]["kt_kn"] == 0.8
    with pytest.raises(KeyError):
        p.get("laf", 7)


def test_arrays_give_the_same_prediction_as_files():
    a = lafield.Assembly.read(FIXTURES / "yade-p7e-3-500")
    b = lafield.Assembly(a.positions, a.radii, a.contacts, a.shifts, a.cell, ids=a.ids)
    pa = lafield.predict(a, shells=(1,))
    pb = lafield.predict(b, shells=(1,))
    for x, y in zip(pa.estimates, pb.estimates):
        assert (x.k, x.g, x.k_iso, x.g_iso) == (y.k, y.g, y.k_iso, y.g_iso)
