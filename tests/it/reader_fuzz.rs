//! Property tests of the readers: arbitrary, mostly-broken assembly files and scenes never panic, and
//! every error names the file it is about (and, for CSV content and scenes, a line).

use std::fs;

use lafield::io::assembly::Assembly;
use proptest::prelude::*;

const META: &str = r#"{"cell": [[10.0, 0.0, 0.0], [0.0, 10.0, 0.0], [0.0, 0.0, 10.0]]}"#;

/// Tokens that exercise every parser path: numbers, bad numbers, specials, empty fields.
fn token() -> impl Strategy<Value = String> {
    prop_oneof![
        (-5i64..20).prop_map(|v| v.to_string()),
        (-20.0f64..20.0).prop_map(|v| format!("{v:?}")),
        Just("NaN".to_string()),
        Just("inf".to_string()),
        Just("".to_string()),
        Just("1e400".to_string()),
        Just("x".to_string()),
        Just("0.5".to_string()),
    ]
}

fn line(width: usize) -> impl Strategy<Value = String> {
    prop::collection::vec(token(), width..=width).prop_map(|t| t.join(","))
}

fn table(header: &'static str, width: usize) -> impl Strategy<Value = String> {
    (prop::collection::vec(line(width), 0..12), prop::bool::ANY).prop_map(move |(rows, ragged)| {
        let mut text = format!("{header}\n{}\n", rows.join("\n"));
        if ragged {
            text.push_str("1,2\n");
        }
        text
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1024))]

    #[test]
    fn reader_never_panics_and_names_the_file(
        particles in table("id,x,y,z,radius", 5),
        contacts in table("p,q,sx,sy,sz", 5),
        meta_choice in 0usize..10,
    ) {
        let dir = tempfile::tempdir().unwrap();
        let meta = [META, "{", r#"{"cell": [[1,0,0],[0,0,0],[0,0,1]]}"#, r#"{"cell": "x"}"#][meta_choice.saturating_sub(6)];
        fs::write(dir.path().join("meta.json"), meta).unwrap();
        fs::write(dir.path().join("particles.csv"), &particles).unwrap();
        fs::write(dir.path().join("contacts.csv"), &contacts).unwrap();
        match Assembly::read(dir.path()) {
            Ok(a) => {
                // Whatever was accepted is valid: positive finite radii, contacts between known particles.
                prop_assert!(a.particles.iter().all(|p| p.radius > 0.0 && p.radius.is_finite()));
                prop_assert!(a.contacts.iter().all(|c| c.p != c.q && c.p < a.particles.len() && c.q < a.particles.len()));
            }
            Err(e) => {
                let msg = e.to_string();
                prop_assert!(
                    msg.contains("meta.json") || msg.contains("particles.csv") || msg.contains("contacts.csv"),
                    "error names no file: {}", msg
                );
                // Whole-file problems (unreadable, no rows) have no line; every other CSV error has one.
                let whole_file = msg.contains("cannot read") || msg.contains("no particles");
                if msg.contains(".csv:") && !whole_file {
                    // file:line:
                    let after = msg.split(".csv:").nth(1).unwrap();
                    prop_assert!(after.chars().next().is_some_and(|c| c.is_ascii_digit()), "no line in {}", msg);
                }
            }
        }
    }
}

/// The default scene, mutated line by line: deleted, duplicated, or with one token replaced.
fn mutated_scene() -> impl Strategy<Value = String> {
    let lines: Vec<String> = lafield::report::scene::DEFAULT_SCENE
        .lines()
        .map(str::to_string)
        .collect();
    let n = lines.len();
    let edit = prop_oneof![
        (0..n).prop_map(|i| (i, 0usize, String::new())),
        (0..n).prop_map(|i| (i, 1, String::new())),
        (
            0..n,
            prop_oneof![
                Just("\"nope\"".to_string()),
                Just("-1".to_string()),
                Just("[".to_string()),
                Just("1e400".to_string()),
                Just("\"laf\"".to_string()),
                Just("{ x = 1 }".to_string()),
                Just("]".to_string()),
                Just("nan".to_string()),
            ]
        )
            .prop_map(|(i, t)| (i, 2, t)),
    ];
    prop::collection::vec(edit, 1..4).prop_map(move |edits| {
        let mut l = lines.clone();
        for (i, kind, token) in edits {
            let i = i.min(l.len().saturating_sub(1));
            match kind {
                0 => {
                    l.remove(i);
                }
                1 => {
                    let x = l[i].clone();
                    l.insert(i, x);
                }
                _ => {
                    // Replace the value after the first `=`, or the whole line.
                    l[i] = match l[i].split_once('=') {
                        Some((k, _)) => format!("{k}= {token}"),
                        None => token,
                    };
                }
            }
            if l.is_empty() {
                l.push(String::new());
            }
        }
        l.join("\n")
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn scene_parser_never_panics_and_names_file_and_line(text in mutated_scene()) {
        let base = crate::common::root().join("scenes");
        match lafield::report::scene::Scene::parse(&text, std::path::Path::new("fuzz.toml"), &base) {
            Ok(s) => {
                // Whatever was accepted is a plan over declared assemblies with sane parameters.
                prop_assert!(s.jobs.iter().all(|j| j.assembly < s.assemblies.len() && j.kt_kn >= 0.0 && j.kt_kn.is_finite()));
            }
            Err(e) => {
                let msg = e.to_string();
                prop_assert!(msg.starts_with("fuzz.toml:"), "{}", msg);
                // A whole-scene problem (no assembly, no run) has line 0; any other names a real line.
                prop_assert!(e.line <= text.lines().count() + 1, "line {} of {}", e.line, msg);
            }
        }
    }
}
