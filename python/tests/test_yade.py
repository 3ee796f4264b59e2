"""lafield.yade.from_scene(O) inside a real YADE run equals generate + predict on the same state (1e-9)."""

import json
import shutil
import subprocess

import numpy as np
import pytest

from conftest import ROOT, cli_json

pytestmark = pytest.mark.yade

# Same state, same library: equal to rounding; 1e-9 relative is the bound and covers a different
# summation order if the two exports ordered the contacts differently.
TOL = 1e-9


def compare(mine, theirs):
    assert len(mine) == len(theirs)
    for x, y in zip(mine, theirs):
        assert (x["method"], x.get("m"), x["basis"]) == (y["method"], y.get("m"), y["basis"])
        for key in ("k", "g", "k_iso", "g_iso"):
            assert abs(x[key] - y[key]) <= TOL * abs(y[key]), (x["method"], x.get("m"), key)
        if y.get("stiffness") is not None:
            a, b = np.array(x["stiffness"]), np.array(y["stiffness"])
            assert np.max(np.abs(a - b)) <= TOL * np.max(np.abs(b))


def test_from_scene_equals_generate_then_predict(tmp_path):
    if shutil.which("yade") is None:
        pytest.fail("yade is not installed (apt-get install yade); deselect with -m 'not yade'")
    out = tmp_path / "assembly"
    params = tmp_path / "params.json"
    params.write_text(json.dumps({
        "n": 300, "pressure": 5e-3, "friction": 0.3, "kt_kn": 0.8, "seed": 7, "kn": 1e5,
        "out": str(out), "max_seconds": 300,
    }))
    result = tmp_path / "result.json"
    run = subprocess.run(
        ["yade", "-n", "-j1", "-x", str(ROOT / "python/tests/yade_from_scene.py"),
         str(ROOT / "yade_scripts/generate.py"), str(params), str(result)],
        capture_output=True, text=True, timeout=600,
    )
    assert "FROM_SCENE_DONE" in run.stdout, run.stdout[-3000:] + run.stderr[-3000:]
    res = json.loads(result.read_text())
    # The exported files and the in-process export are the same assembly (positions, shifts, forces).
    assert res["same_assembly"]
    assert res["stats"]["network_contacts"] > 0
    cli = cli_json("predict", "--assembly", str(out), "--kt-kn", "0.8", "--shells", "1,3", "--json")
    compare(res["scene"]["estimates"], cli["estimates"])
    cli1 = cli_json("predict", "--assembly", str(out), "--kt-kn", "0.8", "--shells", "1", "--json")
    compare(res["plain"]["estimates"], cli1["estimates"])
    clip = cli_json("predict", "--assembly", str(out), "--kt-kn", "0.8", "--shells", "none", "--prestress",
                    "columns", "--json")
    compare(res["prestressed"]["estimates"], clip["estimates"])
    # The prestressed row is the compressed state's: it differs from the frozen exact one.
    pre = [e for e in res["prestressed"]["estimates"] if e["method"] == "exact-prestressed"][0]
    frozen = [e for e in res["prestressed"]["estimates"] if e["method"] == "exact" and e["basis"] == "stress"][0]
    assert pre["k"] != frozen["k"]
