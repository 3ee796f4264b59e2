//! `Assembly::from_rows` (in-memory arrays, the Python bindings' constructor): the reader's checks and
//! messages, with the array name and 0-based row in place of file and line.

use lafield::io::assembly::{Assembly, ReadOptions, Rows};

use crate::common::fixture;
use nalgebra::Matrix3;

struct Owned {
    particles: Vec<(i64, [f64; 4])>,
    contacts: Vec<(i64, i64, [i32; 3])>,
    cell: Matrix3<f64>,
}

fn rows_of(a: &Assembly) -> Owned {
    Owned {
        particles: a
            .particles
            .iter()
            .map(|p| (p.id, [p.position.x, p.position.y, p.position.z, p.radius]))
            .collect(),
        contacts: a
            .contacts
            .iter()
            .map(|c| (a.particles[c.p].id, a.particles[c.q].id, c.shift))
            .collect(),
        cell: a.cell,
    }
}

fn build(o: &Owned) -> Result<Assembly, String> {
    Assembly::from_rows(
        Rows {
            particles: &o.particles,
            contacts: &o.contacts,
            cell: o.cell,
        },
        ReadOptions::default(),
    )
    .map_err(|e| e.to_string())
}

#[test]
fn rows_of_a_fixture_give_the_same_assembly_as_its_files() {
    for name in ["sc-3", "jammed-z6-500", "yade-p7e-3-500"] {
        let a = fixture(name);
        let mut b = build(&rows_of(&a)).unwrap();
        // Rows carry no metadata or extra columns: copy those, and the rest must be identical.
        b.meta = a.meta.clone();
        b.contact_extra = a.contact_extra.clone();
        b.particle_extra = a.particle_extra.clone();
        assert_eq!(a, b, "{name}");
    }
}

#[test]
fn each_rejection_names_array_and_row() {
    let good = rows_of(&fixture("sc-3"));
    let case = |edit: &dyn Fn(&mut Owned), expected: &str| {
        let mut o = Owned {
            particles: good.particles.clone(),
            contacts: good.contacts.clone(),
            cell: good.cell,
        };
        edit(&mut o);
        let message = build(&o).unwrap_err();
        assert!(
            message.starts_with(expected),
            "{message:?} should start with {expected:?}"
        );
    };
    case(
        &|o| o.particles[5].1[1] = f64::NAN,
        "particles:5: column `y` is `NaN`",
    );
    case(
        &|o| o.particles[3].1[3] = 0.0,
        "particles:3: particle 3: radius 0.0 is not positive",
    );
    case(
        &|o| o.particles[4].0 = 2,
        "particles:4: particle id 2 is already defined on line 2",
    );
    case(&|o| o.particles.clear(), "particles: no particles");
    case(&|o| o.contacts[7].1 = 999, "contacts:7: contact");
    case(
        &|o| o.contacts[2].1 = o.contacts[2].0,
        "contacts:2: self-contact of particle",
    );
    case(&|o| o.contacts[0].2[2] += 1, "contacts:0: contact");
    case(&|o| o.cell[(2, 2)] = 0.0, "cell: the cell is singular");
    case(
        &|o| o.cell[(1, 2)] = f64::INFINITY,
        "cell: `cell` entry [1][2] = inf is not a finite number",
    );
    case(
        &|o| {
            let (p, q, s) = o.contacts[4];
            o.contacts.push((q, p, [-s[0], -s[1], -s[2]]));
        },
        "contacts:81: duplicate contact",
    );
}

#[test]
fn unknown_id_and_gap_messages_match_the_reader() {
    let good = rows_of(&fixture("sc-3"));
    let mut o = Owned {
        particles: good.particles.clone(),
        contacts: good.contacts.clone(),
        cell: good.cell,
    };
    o.contacts[7].1 = 999;
    let message = build(&o).unwrap_err();
    let p = o.contacts[7].0;
    assert_eq!(
        message,
        format!("contacts:7: contact {p}-999 refers to unknown particle id 999")
    );
    o.contacts[7] = good.contacts[7];
    o.contacts[6].2[0] += 1;
    let message = build(&o).unwrap_err();
    assert!(
        message.contains(": particles do not touch: gap "),
        "{message}"
    );
    assert!(message.contains("tolerance 1.0e-9 relative"), "{message}");
}
