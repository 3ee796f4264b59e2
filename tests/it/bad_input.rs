//! Bad input: every rejection of the reader names the problem and where it is (file, line, particle id),
//! and nothing panics.

use std::fs;
use std::path::Path;

use lafield::io::assembly::Assembly;

const META: &str =
    r#"{"cell": [[10.0, 0.0, 0.0], [0.0, 10.0, 0.0], [0.0, 0.0, 10.0]], "note": "kept"}"#;

/// A regular tetrahedron of touching unit spheres (edge 2), ids 10..13.
fn particles() -> String {
    let s = 3f64.sqrt();
    let z = (8.0f64 / 3.0).sqrt();
    format!(
        "id,x,y,z,radius\n10,1.0,1.0,1.0,1.0\n11,3.0,1.0,1.0,1.0\n12,2.0,{},1.0,1.0\n13,2.0,{},{},1.0\n",
        1.0 + s,
        1.0 + s / 3.0,
        1.0 + z
    )
}

const CONTACTS: &str =
    "p,q,sx,sy,sz\n10,11,0,0,0\n10,12,0,0,0\n10,13,0,0,0\n11,12,0,0,0\n11,13,0,0,0\n12,13,0,0,0\n";

fn write(dir: &Path, meta: &str, particles: &str, contacts: &str) {
    fs::write(dir.join("meta.json"), meta).unwrap();
    fs::write(dir.join("particles.csv"), particles).unwrap();
    fs::write(dir.join("contacts.csv"), contacts).unwrap();
}

/// Reads a variant and returns the error message; panics if it was accepted.
fn reject(meta: &str, particles: &str, contacts: &str) -> String {
    let dir = tempfile::tempdir().unwrap();
    write(dir.path(), meta, particles, contacts);
    match Assembly::read(dir.path()) {
        Ok(_) => panic!("accepted bad input:\n{particles}\n{contacts}"),
        Err(e) => e.to_string(),
    }
}

fn assert_mentions(message: &str, parts: &[&str]) {
    for p in parts {
        assert!(
            message.contains(p),
            "message `{message}` does not mention `{p}`"
        );
    }
}

#[test]
fn the_valid_base_is_accepted_and_round_trips_exactly() {
    let dir = tempfile::tempdir().unwrap();
    write(dir.path(), META, &particles(), CONTACTS);
    let a = Assembly::read(dir.path()).unwrap();
    assert_eq!(a.contacts.len(), 6);
    assert_eq!(a.meta["note"], "kept");
    let out = tempfile::tempdir().unwrap();
    a.write(out.path()).unwrap();
    let b = Assembly::read(out.path()).unwrap();
    assert_eq!(a, b);
    // Bit-exact floats, not just close ones.
    for (p, q) in a.particles.iter().zip(&b.particles) {
        assert_eq!(p.position.x.to_bits(), q.position.x.to_bits());
    }
}

#[test]
fn missing_file() {
    let dir = tempfile::tempdir().unwrap();
    fs::write(dir.path().join("meta.json"), META).unwrap();
    fs::write(dir.path().join("particles.csv"), particles()).unwrap();
    let e = Assembly::read(dir.path()).unwrap_err().to_string();
    assert_mentions(&e, &["contacts.csv", "cannot read"]);
}

#[test]
fn missing_column() {
    let e = reject(META, &particles().replace("radius", "rad"), CONTACTS);
    assert_mentions(&e, &["particles.csv:1", "missing column `radius`"]);
    let e = reject(META, &particles(), &CONTACTS.replace(",sz", ",s3"));
    assert_mentions(&e, &["contacts.csv:1", "missing column `sz`"]);
}

#[test]
fn not_a_number() {
    let e = reject(META, &particles().replace("11,3.0", "11,three"), CONTACTS);
    assert_mentions(&e, &["particles.csv:3", "`x`", "`three` is not a number"]);
}

#[test]
fn nan_and_infinity() {
    let e = reject(META, &particles().replace("11,3.0", "11,NaN"), CONTACTS);
    assert_mentions(&e, &["particles.csv:3", "`NaN`", "finite"]);
    let e = reject(
        META,
        &particles().replace("11,3.0,1.0,1.0,1.0", "11,3.0,1.0,1.0,inf"),
        CONTACTS,
    );
    assert_mentions(&e, &["particles.csv:3", "radius", "finite"]);
}

#[test]
fn non_positive_radius() {
    let e = reject(
        META,
        &particles().replace("11,3.0,1.0,1.0,1.0", "11,3.0,1.0,1.0,-1.0"),
        CONTACTS,
    );
    assert_mentions(&e, &["particles.csv:3", "particle 11", "not positive"]);
    let e = reject(
        META,
        &particles().replace("11,3.0,1.0,1.0,1.0", "11,3.0,1.0,1.0,0"),
        CONTACTS,
    );
    assert_mentions(&e, &["particle 11", "not positive"]);
}

#[test]
fn duplicate_particle_id() {
    let e = reject(META, &particles().replace("\n13,", "\n12,"), CONTACTS);
    assert_mentions(&e, &["particles.csv:5", "particle id 12", "line 4"]);
}

#[test]
fn unknown_particle() {
    let e = reject(
        META,
        &particles(),
        &CONTACTS.replace("12,13,0,0,0", "12,99,0,0,0"),
    );
    assert_mentions(&e, &["contacts.csv:7", "unknown particle id 99"]);
}

#[test]
fn self_contact() {
    let e = reject(META, &particles(), &format!("{CONTACTS}11,11,1,0,0\n"));
    assert_mentions(&e, &["contacts.csv:8", "self-contact of particle 11"]);
}

#[test]
fn duplicate_contact_in_either_orientation() {
    let e = reject(META, &particles(), &format!("{CONTACTS}10,11,0,0,0\n"));
    assert_mentions(&e, &["contacts.csv:8", "duplicate contact 10-11", "line 2"]);
    let e = reject(META, &particles(), &format!("{CONTACTS}13,12,0,0,0\n"));
    assert_mentions(&e, &["contacts.csv:8", "duplicate contact 13-12", "line 7"]);
}

#[test]
fn singular_cell() {
    let meta = r#"{"cell": [[10.0, 10.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 10.0]]}"#;
    let e = reject(meta, &particles(), CONTACTS);
    assert_mentions(&e, &["meta.json", "singular"]);
    let e = reject(r#"{"cell": [[1, 0], [0, 1]]}"#, &particles(), CONTACTS);
    assert_mentions(&e, &["meta.json", "cell"]);
    let e = reject(r#"{"note": 1}"#, &particles(), CONTACTS);
    assert_mentions(&e, &["meta.json", "missing"]);
    let e = reject("{not json", &particles(), CONTACTS);
    assert_mentions(&e, &["meta.json", "invalid JSON"]);
}

#[test]
fn zero_length_branch() {
    // Particle 13 moved onto 12: the contact 12-13 has l = 0 (contacts with 13 come first, so move the
    // check to that line by listing it first).
    let p = particles();
    let line12 = p
        .lines()
        .find(|l| l.starts_with("12,"))
        .unwrap()
        .to_string();
    let moved = p
        .lines()
        .map(|l| {
            if l.starts_with("13,") {
                line12.replacen("12,", "13,", 1)
            } else {
                l.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n");
    let e = reject(META, &moved, "p,q,sx,sy,sz\n12,13,0,0,0\n");
    assert_mentions(&e, &["contacts.csv:2", "contact 12-13", "zero-length"]);
}

#[test]
fn particles_that_do_not_touch() {
    // Through the periodic image +x, particle 11 is 10 − 2 = 8 away from 10: a gap of 6.
    let e = reject(META, &particles(), &format!("{CONTACTS}11,10,1,0,0\n"));
    assert_mentions(
        &e,
        &["contacts.csv:8", "contact 11-10", "do not touch", "gap 6.0"],
    );
}

#[test]
fn non_integer_shift_and_ragged_rows() {
    let e = reject(
        META,
        &particles(),
        &CONTACTS.replace("10,12,0,0,0", "10,12,0.5,0,0"),
    );
    assert_mentions(&e, &["contacts.csv:3", "`sx`", "not an integer"]);
    let e = reject(
        META,
        &particles(),
        &CONTACTS.replace("10,12,0,0,0", "10,12,0,0"),
    );
    assert_mentions(&e, &["contacts.csv", "malformed CSV"]);
}

#[test]
fn extra_columns_are_kept() {
    let dir = tempfile::tempdir().unwrap();
    let contacts = CONTACTS
        .lines()
        .enumerate()
        .map(|(i, l)| {
            if i == 0 {
                format!("{l},fx,tag")
            } else {
                format!("{l},{i}.5e-3,c{i}")
            }
        })
        .collect::<Vec<_>>()
        .join("\n")
        + "\n";
    write(dir.path(), META, &particles(), &contacts);
    let a = Assembly::read(dir.path()).unwrap();
    assert_eq!(a.contact_extra.names, vec!["fx", "tag"]);
    let out = tempfile::tempdir().unwrap();
    a.write(out.path()).unwrap();
    assert_eq!(
        fs::read_to_string(out.path().join("contacts.csv")).unwrap(),
        contacts
    );
}
