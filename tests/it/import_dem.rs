//! Importers on files the DEM programs write themselves (feature `external-dem`): LIGGGHTS dumps a
//! relaxed fixture (`dump custom` at `%g` and at `%.17g`, `compute pair/gran/local` contacts), and a YADE
//! session runs `yade_scripts/export.py` on a scene built from a fixture.
#![cfg(feature = "external-dem")]

use std::fs;
use std::process::Command;

use lafield::io::assembly::Assembly;
use lafield::io::import::{self, Format, ImportError};

use crate::common::{import_request, root};

/// The issue's target packing, p R̄/kn = 0.9e-3 (smallest overlaps ≈ 5e-6 R̄).
#[test]
fn liggghts_dumps_of_the_loosest_fixture_import_to_its_network_and_moduli() {
    let fixture = crate::common::fixture("yade-p0.9e-3-2000");
    let dir = tempfile::tempdir().unwrap();
    let w = dir.path();
    fs::write(
        w.join("ref.data"),
        lafield::dem::liggghts::data_file(&fixture).unwrap(),
    )
    .unwrap();
    let status = Command::new("liggghts")
        .arg("-in")
        .arg(root().join("liggghts_inputs/dump_formats.in"))
        .args(["-var", "indir"])
        .arg(root().join("liggghts_inputs"))
        .args(["-var", "data"])
        .arg(w.join("ref.data"))
        .args(["-var", "out"])
        .arg(w.join("ref"))
        .arg("-log")
        .arg(w.join("ref.log"))
        .args(["-echo", "none", "-screen", "none"])
        .status()
        .expect("liggghts runs (apt-get install -y liggghts)");
    assert!(
        status.success(),
        "{}",
        fs::read_to_string(w.join("ref.log")).unwrap_or_default()
    );
    let source = crate::common::network(&fixture, 0);

    // %g atoms + pair/gran/local contacts (+ the box of write_data): the source network, and moduli within
    // 1e-4 of the full-precision fixture (the issue's tolerance; the rounding moves them by ~1e-6).
    let mut r = import_request(Format::LiggghtsDump, &w.join("ref.g.atoms"), &w.join("g"));
    r.contacts = Some(w.join("ref.g.contacts"));
    r.contact_keywords = ["id", "force", "contactPoint", "delta"]
        .map(String::from)
        .to_vec();
    r.box_from = Some(w.join("ref.data"));
    let g = import::run(&r).unwrap();
    assert_eq!(g.summary.significant_digits, Some(6));
    assert!(
        g.summary.accepted_gaps > 0,
        "the %g rounding opens some contacts: {:?}",
        g.summary
    );
    // Positions below 25 at 6 digits: ≤ 5e-5 per coordinate, branch vectors within 1e-4.
    crate::common::assert_same_network(&crate::common::network(&g.assembly, 1), &source, 1e-4);
    assert_eq!(
        g.assembly.contact_extra.names,
        ["fx", "fy", "fz", "overlap"]
    );
    let a = crate::common::run(&g.assembly, 0.8, &[1, 2, 3], 1e-12);
    let b = crate::common::run(&fixture, 0.8, &[1, 2, 3], 1e-12);
    crate::common::assert_same_moduli(&a, &b, 1e-4, "LIGGGHTS %g dump against the fixture");

    // %.17g atoms without contacts: the geometric network equals the listed one (and the source).
    let mut r = import_request(
        Format::LiggghtsDump,
        &w.join("ref.17.atoms"),
        &w.join("geo"),
    );
    r.box_from = Some(w.join("ref.data"));
    let geo = import::run(&r).unwrap();
    assert_eq!(geo.summary.ambiguous, 0);
    crate::common::assert_same_network(
        &crate::common::network(&geo.assembly, 1),
        &crate::common::network(&g.assembly, 1),
        1e-4,
    );
    crate::common::assert_same_network(&crate::common::network(&geo.assembly, 1), &source, 1e-9);

    // Without --box, the dump's own 6-digit box blurs every periodic pair: refused, naming --max-gap.
    let e = import::run(&import_request(
        Format::LiggghtsDump,
        &w.join("ref.17.atoms"),
        &w.join("nobox"),
    ))
    .unwrap_err();
    assert!(matches!(e, ImportError::Ambiguous { .. }), "{e}");
    assert!(e.to_string().contains("--max-gap"));
}

/// A user's YADE script (a periodic scene built from an assembly, contacts detected by YADE), ending with
/// the two lines the README tells users to add.
const USER_SCENE: &str = r#"
import csv, json, sys
from yade import *
from yade import utils
src, out, scripts = sys.argv[1], sys.argv[2], sys.argv[3]
H = json.load(open(src + "/meta.json"))["cell"]
O.periodic = True
O.cell.hSize = Matrix3(*[H[i][j] for i in range(3) for j in range(3)])
O.materials.append(FrictMat(young=1e7, poisson=0.5, frictionAngle=0.3, density=1000))
for r in csv.DictReader(open(src + "/particles.csv")):
    O.bodies.append(utils.sphere((float(r["x"]), float(r["y"]), float(r["z"])), float(r["radius"]), fixed=True))
O.engines = [
    ForceResetter(),
    InsertionSortCollider([Bo1_Sphere_Aabb()]),
    InteractionLoop([Ig2_Sphere_Sphere_ScGeom()],
                    [Ip2_FrictMat_FrictMat_FrictPhys(kn=MatchMaker(algo='val', val=1e5), ks=MatchMaker(algo='val', val=8e4))],
                    [Law2_ScGeom_FrictPhys_CundallStrack()]),
    NewtonIntegrator(damping=0.4),
]
O.dt = 1e-6
O.step()
exec(open(scripts + "/export.py").read())
export_assembly(out)
"#;

#[test]
fn yade_export_of_a_scene_imports_to_the_source_assembly() {
    let fixture_dir = root().join("fixtures/yade-p7e-3-500");
    let source = Assembly::read(&fixture_dir).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let script = dir.path().join("scene.py");
    fs::write(&script, USER_SCENE).unwrap();
    let export = dir.path().join("export");
    let output = Command::new("yade")
        .args(["-n", "-j1", "-x"])
        .arg(&script)
        .arg(&fixture_dir)
        .arg(&export)
        .arg(root().join("yade_scripts"))
        .output()
        .expect("yade runs (apt-get install -y yade)");
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let mut r = import_request(Format::LiggghtsDump, &export, &dir.path().join("imported"));
    r.format = Format::YadeExport;
    let o = import::run(&r).unwrap();
    // Same particles, bit for bit up to the wrap into the cell (YADE's bodies sit where the fixture put
    // them: they are fixed), same contacts as the fixture lists, with YADE's kn and ks.
    assert_eq!(o.assembly.particles.len(), source.particles.len());
    for (p, q) in o.assembly.particles.iter().zip(&source.particles) {
        assert_eq!((p.id, p.radius), (q.id, q.radius));
        let d = source.cell.try_inverse().unwrap() * (p.position - q.position);
        assert!(
            d.iter().all(|v| (v - v.round()).abs() < 1e-12),
            "particle {}: {d:?}",
            p.id
        );
    }
    crate::common::assert_same_network(
        &crate::common::network(&o.assembly, 0),
        &crate::common::network(&source, 0),
        1e-12,
    );
    assert_eq!(o.assembly.meta["kn"], 1e5);
    let details = &o.assembly.meta["provenance"]["details"]["stiffness"];
    assert_eq!(
        (details["kn"].as_f64(), details["ks"].as_f64()),
        (Some(1e5), Some(8e4))
    );
}
