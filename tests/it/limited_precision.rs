//! Limited-precision input: a packing whose positions were written with 6 significant digits (`%g`, the
//! default of a LAMMPS/LIGGGHTS `dump custom`) is read with the gaps its rounding can hide accepted, gives
//! the moduli of the full-precision file, and a larger gap is still refused, naming `--max-gap`.

use std::fs;
use std::path::Path;

use lafield::io::assembly::{Assembly, MaxGap, ReadOptions};

use crate::common::fixture_dir;

/// `printf("%g")`: 6 significant digits, trailing zeros stripped, exponent form outside 1e-4..1e6.
fn c_g(x: f64) -> String {
    if x == 0.0 {
        return "0".into();
    }
    let e = x.abs().log10().floor() as i32;
    let s = if (-4..6).contains(&e) {
        format!("{:.*}", (5 - e).max(0) as usize, x)
    } else {
        format!("{:.5e}", x)
    };
    // Strip trailing zeros of the mantissa as %g does.
    let (m, exp) = match s.split_once('e') {
        Some((m, x)) => (m.to_string(), format!("e{x}")),
        None => (s, String::new()),
    };
    let m = if m.contains('.') {
        m.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        m
    };
    format!("{m}{exp}")
}

/// A copy of fixture `name` with every position and radius rewritten at `%g`.
fn rounded_copy(name: &str, to: &Path) {
    let src = fixture_dir(name);
    fs::create_dir_all(to).unwrap();
    for f in ["meta.json", "contacts.csv"] {
        fs::copy(src.join(f), to.join(f)).unwrap();
    }
    let text = fs::read_to_string(src.join("particles.csv")).unwrap();
    let mut out = String::new();
    for (i, line) in text.lines().enumerate() {
        if i == 0 {
            out.push_str(line);
        } else {
            let f: Vec<&str> = line.split(',').collect();
            out.push_str(f[0]);
            for v in &f[1..5] {
                out.push(',');
                out.push_str(&c_g(v.parse().unwrap()));
            }
        }
        out.push('\n');
    }
    fs::write(to.join("particles.csv"), out).unwrap();
}

#[test]
fn c_g_formats_like_printf() {
    // Values checked against C's printf("%g").
    assert_eq!(c_g(17.581858228421613), "17.5819");
    assert_eq!(c_g(0.975), "0.975");
    assert_eq!(c_g(1.0), "1");
    assert_eq!(c_g(0.000123456789), "0.000123457");
    // printf writes 1.5e-05: the exponent's leading zero carries no digit.
    assert_eq!(c_g(1.5e-5), "1.5e-5");
}

#[test]
fn a_g_dump_of_the_loosest_packing_reads_and_gives_the_full_precision_moduli() {
    let dir = tempfile::tempdir().unwrap();
    rounded_copy("yade-p0.9e-3-2000", dir.path());
    // With the strict relative tolerance alone the rounded file is refused, and the message names the
    // option that decides.
    let strict = ReadOptions {
        max_gap: MaxGap::Absolute(0.0),
        ..ReadOptions::default()
    };
    let e = Assembly::read_with(dir.path(), strict)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("do not touch") && e.contains("--max-gap") && e.contains("contacts.csv:"),
        "{e}"
    );

    let (rounded, gaps) = Assembly::read_reporting(dir.path(), ReadOptions::default()).unwrap();
    assert_eq!(gaps.source, "digits");
    assert_eq!(gaps.significant_digits, Some(6));
    assert!(gaps.accepted > 0, "{gaps:?}");
    // Coordinates below 100 at 6 digits are rounded by at most 5e-5 each (radii by 5e-7): no gap the
    // rounding makes can exceed |n|₁·2·5e-5 + 2·5e-7 ≤ √3·1e-4 + 1e-6.
    assert!(gaps.largest_gap > 0.0 && gaps.largest_gap <= 3f64.sqrt() * 1e-4 + 1e-6);

    let full = crate::common::fixture("yade-p0.9e-3-2000");
    assert_eq!(rounded.contacts, full.contacts);
    // The issue's target: moduli within 1e-4 relative of the full-precision assembly (exact and LAF
    // m = 1..3). Position errors of ~1e-5 R̄ change each branch vector by ~1e-5 relative; the moduli move
    // by about as much or less, so 1e-4 is a margin of ~10, not a fit.
    let a = crate::common::run(&rounded, 0.8, &[1, 2, 3], 1e-12);
    let b = crate::common::run(&full, 0.8, &[1, 2, 3], 1e-12);
    crate::common::assert_same_moduli(&a, &b, 1e-4, "%g against full precision");
}

#[test]
fn every_fixture_reads_as_before_with_nothing_accepted() {
    for entry in fs::read_dir(fixture_dir("")).unwrap() {
        let path = entry.unwrap().path();
        if !path.join("meta.json").is_file() {
            continue;
        }
        let (a, gaps) = Assembly::read_reporting(&path, ReadOptions::default()).unwrap();
        assert_eq!(gaps.accepted, 0, "{}: {gaps:?}", path.display());
        let strict = ReadOptions {
            max_gap: MaxGap::Absolute(0.0),
            ..ReadOptions::default()
        };
        assert_eq!(Assembly::read_with(&path, strict).unwrap(), a);
    }
}

/// Two unit spheres along x, written with 6 digits, the second `gap` beyond touching.
fn pair(dir: &Path, gap: f64, meta_extra: &str) {
    fs::write(
        dir.join("meta.json"),
        format!(
            r#"{{"cell": [[10.0, 0.0, 0.0], [0.0, 10.0, 0.0], [0.0, 0.0, 10.0]]{meta_extra}}}"#
        ),
    )
    .unwrap();
    fs::write(
        dir.join("particles.csv"),
        format!(
            "id,x,y,z,radius\n1,1.23456,1.23456,1.23456,1\n2,{},1.23456,1.23456,1\n",
            c_g(3.23456 + gap)
        ),
    )
    .unwrap();
    fs::write(dir.join("contacts.csv"), "p,q,sx,sy,sz\n1,2,0,0,0\n").unwrap();
}

#[test]
fn the_bound_is_the_rounding_and_a_larger_gap_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    // 6 digits at 1.23456 and 3.23456: last place 1e-5, so each x is off by ≤ 5e-6, radii "1" by ≤ 5e-6:
    // bound 2·5e-6 + 2·5e-6 = 2e-5 along x.
    pair(dir.path(), 1e-5, "");
    let (_, g) = Assembly::read_reporting(dir.path(), ReadOptions::default()).unwrap();
    assert_eq!((g.accepted, g.significant_digits), (1, Some(6)));
    assert!((g.largest_gap - 1e-5).abs() < 1e-12);
    pair(dir.path(), 3e-5, "");
    let e = Assembly::read(dir.path()).unwrap_err().to_string();
    assert!(
        e.contains("contacts.csv:2") && e.contains("contact 1-2") && e.contains("--max-gap"),
        "{e}"
    );
    assert!(e.contains("2.000e-5 allowed"), "{e}");
    // By hand, larger; and meta.json's `max_gap` (written by importers) is the default when present.
    let hand = ReadOptions {
        max_gap: MaxGap::Absolute(4e-5),
        ..ReadOptions::default()
    };
    assert_eq!(
        Assembly::read_reporting(dir.path(), hand)
            .unwrap()
            .1
            .accepted,
        1
    );
    pair(dir.path(), 3e-5, r#", "max_gap": 4e-5"#);
    let (_, g) = Assembly::read_reporting(dir.path(), ReadOptions::default()).unwrap();
    assert_eq!((g.source, g.max_gap), ("meta", Some(4e-5)));
    pair(dir.path(), 3e-5, r#", "max_gap": -1"#);
    let e = Assembly::read(dir.path()).unwrap_err().to_string();
    assert!(e.contains("meta.json") && e.contains("max_gap"), "{e}");
}
