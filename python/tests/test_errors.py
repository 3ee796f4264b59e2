"""Bad arrays and options raise ValueError with the library's message (array name and row for file and line)."""

import shutil

import numpy as np
import pytest

import lafield
from conftest import FIXTURES, run_cli


def parts(name="sc-3"):
    a = lafield.Assembly.read(FIXTURES / name)
    return dict(positions=a.positions, radii=a.radii, contacts=a.contacts, shifts=a.shifts, cell=a.cell,
                ids=a.ids)


def build(**changes):
    kw = parts()
    kw.update(changes)
    return lafield.Assembly(**kw)


@pytest.mark.parametrize("key,value,message", [
    ("positions", np.zeros((27, 2)), "positions must have shape (N, 3), got (27, 2)"),
    ("radii", np.ones(26), "radii must have shape (27,), got (26,)"),
    ("contacts", np.zeros((81, 3), dtype=int), "contacts must have shape (M, 2), got (81, 3)"),
    ("shifts", np.zeros((80, 3), dtype=int), "shifts must have shape (81, 3), got (80, 3)"),
    ("cell", np.eye(2), "cell must have shape (3, 3), got (2, 2)"),
    ("ids", np.arange(5), "ids must have shape (27,), got (5,)"),
    ("contacts", np.zeros((81, 2)), "contacts must be an integer array (got dtype float64)"),
    ("shifts", np.zeros((81, 3)), "shifts must be an integer array (got dtype float64)"),
])
def test_wrong_shapes_and_dtypes(key, value, message):
    with pytest.raises(ValueError) as e:
        build(**{key: value})
    assert str(e.value) == message


def test_nan_position_names_row_and_column():
    kw = parts()
    kw["positions"] = kw["positions"].copy()
    kw["positions"][5, 1] = np.nan
    with pytest.raises(ValueError, match=r"^particles:5: column `y` is `NaN`: only finite numbers are allowed$"):
        lafield.Assembly(**kw)


def test_nan_cell():
    cell = np.eye(3) * 3.0
    cell[1, 2] = np.inf
    with pytest.raises(ValueError, match=r"`cell` entry \[1\]\[2\] = inf is not a finite number"):
        build(cell=cell)


def test_singular_cell():
    with pytest.raises(ValueError, match="the cell is singular"):
        build(cell=np.diag([3.0, 3.0, 0.0]))


def test_non_positive_radius():
    kw = parts()
    kw["radii"] = kw["radii"].copy()
    kw["radii"][3] = -1.0
    with pytest.raises(ValueError, match=r"^particles:3: particle 3: radius -1.0 is not positive$"):
        lafield.Assembly(**kw)


def test_duplicate_id():
    kw = parts()
    kw["ids"] = kw["ids"].copy()
    kw["ids"][4] = kw["ids"][2]
    with pytest.raises(ValueError, match=r"^particles:4: particle id 2 is already defined on line 2$"):
        lafield.Assembly(**kw)


def test_unknown_id():
    kw = parts()
    kw["contacts"] = kw["contacts"].copy()
    p = kw["contacts"][7, 0]
    kw["contacts"][7, 1] = 999
    with pytest.raises(ValueError, match=rf"^contacts:7: contact {p}-999 refers to unknown particle id 999$"):
        lafield.Assembly(**kw)


def test_self_contact():
    kw = parts()
    kw["contacts"] = kw["contacts"].copy()
    kw["contacts"][2, 1] = kw["contacts"][2, 0]
    with pytest.raises(ValueError, match=r"^contacts:2: self-contact of particle"):
        lafield.Assembly(**kw)


def test_duplicate_contact_in_the_other_orientation():
    kw = parts()
    c, s = kw["contacts"], kw["shifts"]
    kw["contacts"] = np.vstack([c, c[4:5, ::-1]])
    kw["shifts"] = np.vstack([s, -s[4:5]])
    with pytest.raises(ValueError, match=r"^contacts:81: duplicate contact .* \(the same pair and image as line 4\)$"):
        lafield.Assembly(**kw)


def test_non_touching_pair():
    kw = parts()
    kw["shifts"] = kw["shifts"].copy()
    kw["shifts"][0] += np.array([0, 0, 1])
    with pytest.raises(ValueError, match=r"^contacts:0: contact .*: particles do not touch: gap "):
        lafield.Assembly(**kw)


def test_same_message_as_the_cli(tmp_path):
    """The array message is the CLI's, with `contacts:row` in place of `contacts.csv:line`."""
    kw = parts()
    kw["shifts"] = kw["shifts"].copy()
    kw["shifts"][6] += np.array([1, 0, 0])
    with pytest.raises(ValueError) as e:
        lafield.Assembly(**kw)
    mine = str(e.value)
    bad = tmp_path / "bad"
    shutil.copytree(FIXTURES / "sc-3", bad)
    lines = (bad / "contacts.csv").read_text().splitlines()
    cols = lines[7].split(",")  # row 6 is line 8 (1-based, after the header)
    cols[2] = str(int(cols[2]) + 1)
    lines[7] = ",".join(cols)
    (bad / "contacts.csv").write_text("\n".join(lines) + "\n")
    out = run_cli("stats", "--assembly", str(bad))
    assert out.returncode != 0
    tail = mine.split(": ", 1)[1]
    assert mine.startswith("contacts:6: ")
    assert f"contacts.csv:8: {tail}" in out.stderr


def test_file_errors():
    with pytest.raises(OSError, match="cannot read"):
        lafield.Assembly.read(FIXTURES / "no-such-fixture")


@pytest.mark.parametrize("kwargs,message", [
    (dict(kt_kn=-1.0), "kt/kn = -1 is not allowed"),
    (dict(kt_kn=float("nan")), "kt/kn = NaN is not allowed"),
    (dict(shells=(0,)), "shell order 0 is not allowed"),
    (dict(convention="lammps"), 'convention "lammps"'),
    (dict(convention="yade"), "non-symmetric stiffness"),
    (dict(prestress="columns"), "prestress needs the `kn` of meta.json"),
    (dict(prestress="forces"), 'prestress "forces"'),
])
def test_bad_options(kwargs, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        lafield.predict(lafield.Assembly.read(FIXTURES / "sc-3"), **kwargs)


def test_prestress_without_force_columns():
    a = lafield.Assembly.read(FIXTURES / "yade-p7e-3-500")
    b = lafield.Assembly(a.positions, a.radii, a.contacts, a.shifts, a.cell, ids=a.ids, meta={"kn": 1e5})
    with pytest.raises(ValueError, match="contacts.csv has no `fx` column"):
        lafield.predict(b, shells=(), prestress="columns")


def test_empty_network():
    a = lafield.Assembly.read(FIXTURES / "sc-3")
    lone = lafield.Assembly(a.positions[:2], a.radii[:2], np.zeros((0, 2), dtype=int), np.zeros((0, 3), dtype=int),
                            a.cell, ids=a.ids[:2])
    with pytest.raises(ValueError, match="no particles left after removing rattlers"):
        lafield.predict(lone)


def test_max_gap_reaches_the_reader():
    sc = FIXTURES / "sc-3"
    a = lafield.Assembly.read(sc)
    # A gap of 1e-3 R between two touching spheres: refused by the strict rule, accepted with max_gap.
    pos = a.positions.copy()
    c = a.contacts[0]
    i = int(np.where(a.ids == c[1])[0][0])
    j = int(np.where(a.ids == c[0])[0][0])
    l = pos[i] - pos[j]
    pos[i] = pos[i] + 1e-3 * l / np.linalg.norm(l)
    others = np.array([k for k in range(len(a.contacts)) if set(a.contacts[k]) & {c[1]} and k != 0])
    keep = np.array([k for k in range(len(a.contacts)) if k == 0 or k not in set(others.tolist())])
    args = (pos, a.radii, a.contacts[keep], a.shifts[keep], a.cell)
    with pytest.raises(ValueError, match="max-gap"):
        lafield.Assembly(*args, ids=a.ids)
    b = lafield.Assembly(*args, ids=a.ids, max_gap=2e-3 * float(a.radii[0]) * 2)
    assert len(b.contacts) == len(keep)
    with pytest.raises(ValueError, match="max_gap applies when an assembly is read"):
        lafield.predict(a, max_gap=1e-6)
    p = lafield.predict(str(sc), shells=(1,), max_gap=0.0)
    assert p.get("exact").k > 0
