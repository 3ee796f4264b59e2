# Run by test_yade.py as:  yade -n -j1 -x yade_from_scene.py generate.py params.json result.json
# Generates a packing with the repository's own generate.py (which leaves the final state in the scene and
# writes the assembly to params["out"]), then exports the running scene with lafield.yade.from_scene and
# predicts from it in-process; the result JSON holds both predictions for the test to compare with the CLI.
import json
import sys

import lafield
import lafield.yade

generate, params, result = sys.argv[1:4]
sys.argv = [generate, params]
try:
    exec(compile(open(generate).read(), generate, "exec"), globals())
except SystemExit as e:
    if e.code not in (0, None):
        raise
out = json.load(open(params))["out"]

scene = lafield.yade.from_scene(O, forces=True)  # noqa: F821 (O is YADE's)
plain = lafield.yade.from_scene(O)  # noqa: F821
written = lafield.Assembly.read(out)
import numpy as np


def forces(a):
    c = a.contact_columns
    return np.array([[float(x) for x in c[k]] for k in ("fx", "fy", "fz", "overlap")])


same = all(np.array_equal(getattr(scene, k), getattr(written, k))
           for k in ("ids", "positions", "radii", "contacts", "shifts", "cell"))
diff = [k for k in ("ids", "positions", "radii", "contacts", "shifts", "cell")
        if not np.array_equal(getattr(scene, k), getattr(written, k))]
if not np.array_equal(forces(scene), forces(written)):
    diff.append("forces")
print("DIFFERENT", diff)
res = {
    "same_assembly": bool(same and np.array_equal(forces(scene), forces(written))),
    "kn": [scene.meta.get("kn"), written.meta.get("kn")],
    "scene": lafield.predict(scene, kt_kn=0.8, shells=(1, 3)).raw,
    "plain": lafield.predict(plain, kt_kn=0.8, shells=(1,)).raw,
    "prestressed": lafield.predict(scene, kt_kn=0.8, shells=(), prestress="columns").raw,
    "stats": scene.stats(),
}
json.dump(res, open(result, "w"))
print("FROM_SCENE_DONE")
