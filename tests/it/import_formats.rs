//! Importers on synthetic files written here from bundled fixtures: triclinic boxes, scaled coordinates,
//! columns in any order, ids not starting at 0, image flags, `dump local` contacts with keyword mapping,
//! frames, LAMMPS data files; and the clear errors for missing columns and truncated files.

use std::fs;
use std::path::PathBuf;

use lafield::io::assembly::Assembly;
use lafield::io::import::{self, Format, ImportError};

use crate::common::import_request;

/// A `dump custom` frame of an assembly in a triclinic description of its own periodic lattice:
/// b' = b + a (xy = Lx), scaled coordinates, columns shuffled, ids + 100, image flags, an unknown column.
fn triclinic_dump(a: &Assembly, timestep: i64) -> String {
    let (lx, ly, lz) = (a.cell[(0, 0)], a.cell[(1, 1)], a.cell[(2, 2)]);
    let (xy, xz, yz) = (lx, 0.0, 0.0);
    let h = nalgebra::Matrix3::new(lx, xy, xz, 0.0, ly, yz, 0.0, 0.0, lz);
    let inv = h.try_inverse().unwrap();
    // LAMMPS's bounding box of a tilted cell.
    let (xlo_b, xhi_b) = (
        0.0f64.min(xy).min(xz).min(xy + xz),
        lx + 0.0f64.max(xy).max(xz).max(xy + xz),
    );
    let mut s = format!(
        "ITEM: TIMESTEP\n{timestep}\nITEM: NUMBER OF ATOMS\n{}\nITEM: BOX BOUNDS xy xz yz pp pp pp\n{:.17e} {:.17e} {:.17e}\n{:.17e} {:.17e} {:.17e}\n{:.17e} {:.17e} {:.17e}\nITEM: ATOMS zs type diameter id ys xs iz ix iy\n",
        a.particles.len(),
        xlo_b,
        xhi_b,
        xy,
        0.0,
        ly,
        xz,
        0.0,
        lz,
        yz
    );
    for p in &a.particles {
        let f = inv * p.position;
        let w = f.map(|v| v.floor());
        let g = f - w;
        s.push_str(&format!(
            "{:.17} 1 {:.17} {} {:.17} {:.17} {} {} {}\n",
            g.z,
            2.0 * p.radius,
            p.id + 100,
            g.y,
            g.x,
            w.z,
            w.x,
            w.y
        ));
    }
    s
}

#[test]
fn triclinic_scaled_shuffled_dump_gives_the_fixture_network() {
    let a = crate::common::fixture("jammed-z6-500");
    let dir = tempfile::tempdir().unwrap();
    let dump = dir.path().join("t.dump");
    // Two frames (timesteps 5 and 10); the default is the last one.
    fs::write(&dump, triclinic_dump(&a, 5) + &triclinic_dump(&a, 10)).unwrap();
    let out = dir.path().join("out");
    let o = import::run(&import_request(Format::LiggghtsDump, &dump, &out)).unwrap();
    assert_eq!(o.summary.ambiguous, 0);
    assert_eq!(o.assembly.meta["provenance"]["details"]["timestep"], 10);
    // Scaled coordinates and diameters at 17 digits: the recomputed positions differ from the fixture's by
    // round-off only (~1e-15 · L).
    crate::common::assert_same_network(
        &crate::common::network(&o.assembly, 100),
        &crate::common::network(&a, 0),
        1e-12,
    );
    // The provenance names the source and its SHA-256.
    let prov = &o.assembly.meta["provenance"];
    assert_eq!(prov["import"], "liggghts-dump");
    assert_eq!(
        prov["sources"][0]["sha256"].as_str().unwrap(),
        import::file_sha256(&dump).unwrap()
    );
    // Frame selection by timestep.
    let mut r = import_request(Format::LiggghtsDump, &dump, &dir.path().join("out5"));
    r.frame = Some(5);
    assert_eq!(
        import::run(&r).unwrap().assembly.meta["provenance"]["details"]["timestep"],
        5
    );
    r.frame = Some(7);
    let e = import::run(&r).unwrap_err().to_string();
    assert!(
        e.contains("no frame of timestep 7") && e.contains("5, 10"),
        "{e}"
    );
}

fn orthogonal_dump(a: &Assembly, fmt: impl Fn(f64) -> String) -> String {
    let mut s = format!(
        "ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n{}\nITEM: BOX BOUNDS pp pp pp\n0 {:.17e}\n0 {:.17e}\n0 {:.17e}\nITEM: ATOMS id type x y z radius\n",
        a.particles.len(),
        a.cell[(0, 0)],
        a.cell[(1, 1)],
        a.cell[(2, 2)]
    );
    for p in &a.particles {
        s.push_str(&format!(
            "{} 1 {} {} {} {}\n",
            p.id + 1,
            fmt(p.position.x),
            fmt(p.position.y),
            fmt(p.position.z),
            fmt(p.radius)
        ));
    }
    s
}

/// `printf("%g")`-like: 6 significant digits (exact formatting of the exponent does not matter here).
fn g6(x: f64) -> String {
    let s = format!("{:.5e}", x);
    let v: f64 = s.parse().unwrap();
    format!("{v}")
}

#[test]
fn listed_contacts_map_keywords_and_keep_forces() {
    let a = crate::common::fixture("yade-p0.9e-3-2000");
    let dir = tempfile::tempdir().unwrap();
    let atoms = dir.path().join("a.dump");
    fs::write(&atoms, orthogonal_dump(&a, g6)).unwrap();
    // `compute cl all pair/gran/local id force delta`: columns 1-3 id1 id2 periodic, 4-6 force, 7 delta;
    // written in a shuffled order, named by index.
    let mut c = format!(
        "ITEM: TIMESTEP\n0\nITEM: NUMBER OF ENTRIES\n{}\nITEM: BOX BOUNDS pp pp pp\n0 1\n0 1\n0 1\nITEM: ENTRIES c_cl[7] c_cl[2] c_cl[1] c_cl[3] c_cl[4] c_cl[5] c_cl[6]\n",
        a.contacts.len()
    );
    for (k, ct) in a.contacts.iter().enumerate() {
        c.push_str(&format!(
            "{} {} {} 0 {} 0.5 -1\n",
            0.001 * k as f64,
            a.particles[ct.q].id + 1,
            a.particles[ct.p].id + 1,
            k
        ));
    }
    let contacts = dir.path().join("c.dump");
    fs::write(&contacts, &c).unwrap();
    let mut r = import_request(Format::LiggghtsDump, &atoms, &dir.path().join("out"));
    r.contacts = Some(contacts.clone());
    r.contact_keywords = vec!["id".into(), "force".into(), "delta".into()];
    let o = import::run(&r).unwrap();
    // 6-digit positions: the %g rounding hides gaps of a few 1e-5; every listed contact is kept.
    assert!(o.summary.accepted_gaps > 0);
    assert_eq!(o.summary.significant_digits, Some(6));
    crate::common::assert_same_network(
        &crate::common::network(&o.assembly, 1),
        &crate::common::network(&a, 0),
        2e-4,
    );
    assert_eq!(
        o.assembly.contact_extra.names,
        ["fx", "fy", "fz", "overlap"]
    );
    assert_eq!(
        o.assembly.contact_extra.rows[3],
        ["3", "0.5", "-1", "0.003"]
    );
    // The keyword order on the command line does not matter (the compute writes a fixed order).
    r.contact_keywords = vec!["delta".into(), "id".into(), "force".into()];
    r.out = dir.path().join("out2");
    assert_eq!(
        import::run(&r).unwrap().assembly.contact_extra.rows[3],
        ["3", "0.5", "-1", "0.003"]
    );
    // Without `id`, no pairs: refused.
    r.contact_keywords = vec!["force".into()];
    assert!(
        import::run(&r)
            .unwrap_err()
            .to_string()
            .contains("must include `id`")
    );
    // Geometric mode on the same %g file: pairs within the rounding of touching are refused …
    let e = import::run(&import_request(
        Format::LiggghtsDump,
        &atoms,
        &dir.path().join("geo"),
    ))
    .unwrap_err();
    let ImportError::Ambiguous { count, .. } = e else {
        panic!("{e}")
    };
    assert!(count > 0);
    assert!(e.to_string().contains("--max-gap"));
    // … until the user decides: --max-gap 0 takes the pairs that overlap as written.
    let mut r = import_request(Format::LiggghtsDump, &atoms, &dir.path().join("geo0"));
    r.max_gap = Some(0.0);
    let o = import::run(&r).unwrap();
    assert_eq!(o.summary.ambiguous, count);
    assert!(o.assembly.contacts.len() <= a.contacts.len() + count);
}

#[test]
fn lammps_data_file_gives_the_fixture_network() {
    let a = crate::common::fixture("yade-p7e-3-500");
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("a.data");
    // The harness's own writer of LIGGGHTS data files (17 digits, positions folded into the box).
    fs::write(&data, lafield::dem::liggghts::data_file(&a).unwrap()).unwrap();
    let o = import::run(&import_request(
        Format::LammpsData,
        &data,
        &dir.path().join("out"),
    ))
    .unwrap();
    // Folding moves positions by whole cell vectors: 1e-12 of round-off on ~15-long coordinates.
    crate::common::assert_same_network(
        &crate::common::network(&o.assembly, 1),
        &crate::common::network(&a, 0),
        1e-12,
    );
}

#[test]
fn malformed_files_are_refused_with_file_and_line() {
    let a = crate::common::fixture("sc-3");
    let dir = tempfile::tempdir().unwrap();
    let path: PathBuf = dir.path().join("x.dump");
    let good = orthogonal_dump(&a, |v| format!("{v:?}"));
    let run = |text: &str| {
        fs::write(&path, text).unwrap();
        import::run(&import_request(
            Format::LiggghtsDump,
            &path,
            &dir.path().join("out"),
        ))
        .unwrap_err()
        .to_string()
    };
    // Missing radius column.
    let e = run(&good.replace(" radius\n", "\n").replace(" 1.0\n", "\n"));
    assert!(
        e.contains("x.dump:9:") && e.contains("`radius` or `diameter`"),
        "{e}"
    );
    // Truncated: the frame announces 27 atoms, the file ends early.
    let cut: String = good.lines().take(20).map(|l| format!("{l}\n")).collect();
    let e = run(&cut);
    assert!(e.contains("x.dump:21:") && e.contains("truncated"), "{e}");
    // Truncated inside the header.
    let e = run("ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n");
    assert!(e.contains("x.dump:4:") && e.contains("truncated"), "{e}");
    // A bad number names its atom.
    let e = run(&good.replacen("1 1 0.0", "1 1 zero", 1));
    assert!(
        e.contains("x.dump:10:") && e.contains("atom 1") && e.contains("`zero`"),
        "{e}"
    );
    // A ragged row.
    let e = run(&good.replacen("1 1 0.0 0.0 0.0 1.0", "1 1 0.0 0.0 1.0", 1));
    assert!(
        e.contains("x.dump:10:") && e.contains("5 values for 6 columns"),
        "{e}"
    );
    // Not a dump at all.
    let e = run("id,x,y,z\n");
    assert!(
        e.contains("x.dump:1:") && e.contains("ITEM: TIMESTEP"),
        "{e}"
    );
    // A data file cut in its Atoms section.
    let data = dir.path().join("d.data");
    let text = lafield::dem::liggghts::data_file(&a).unwrap();
    let cut: String = text.lines().take(20).map(|l| format!("{l}\n")).collect();
    fs::write(&data, cut).unwrap();
    let e = import::run(&import_request(
        Format::LammpsData,
        &data,
        &dir.path().join("o"),
    ))
    .unwrap_err()
    .to_string();
    assert!(e.contains("d.data:") && e.contains("truncated"), "{e}");
}
