//! What a user sees when something is wrong: `error: …` and its causes, never a backtrace (even with
//! RUST_BACKTRACE=1), exit status 2 for a usage mistake and 1 for a failure; and every option documented.

use crate::common::{bin, fixture_dir};

#[test]
fn a_bad_input_prints_the_error_and_its_causes_not_a_backtrace() {
    let out = bin()
        .env("RUST_BACKTRACE", "1")
        .args(["predict", "--assembly", "/no/such/assembly"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.starts_with("error: reading assembly /no/such/assembly"),
        "{err}"
    );
    assert!(
        err.contains("caused by:") && err.contains("meta.json"),
        "{err}"
    );
    assert!(!err.to_lowercase().contains("backtrace"), "{err}");
}

#[test]
fn usage_mistakes_exit_with_status_2() {
    let fixture = fixture_dir("fcc-2");
    let fixture = fixture.to_str().unwrap();
    for args in [
        vec!["predict", "--assembly", fixture, "--shells", "0..3"],
        vec!["predict", "--assembly", fixture, "--shells", "13"],
        vec!["bench", "--assembly", fixture, "--replicate", "2,0,1"],
        vec![
            "probe",
            "--engine",
            "liggghts",
            "--prestress",
            "--assembly",
            fixture,
        ],
        vec!["probe", "--assembly", fixture, "--set", "damping"],
        vec![
            "predict",
            "--assembly",
            fixture,
            "--kt-kn",
            "0.8,0.2",
            "--partition",
            "0/2",
            "--out",
            "/tmp/x",
        ],
    ] {
        let out = bin()
            .env("RUST_BACKTRACE", "1")
            .args(&args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.starts_with("error: "), "{args:?}: {err}");
        assert!(!err.to_lowercase().contains("backtrace"), "{err}");
    }
}

/// Every `--option` line of every subcommand's help has a description after it.
#[test]
fn every_option_has_a_help_line() {
    let help = |args: &[&str]| {
        let out = bin().args(args).arg("--help").output().unwrap();
        assert!(out.status.success());
        String::from_utf8(out.stdout).unwrap()
    };
    let commands = [
        "stats",
        "predict",
        "synth",
        "generate",
        "probe",
        "bench",
        "merge",
        "stability",
        "report",
    ];
    for command in commands {
        let text = help(&[command]);
        let lines: Vec<&str> = text.lines().collect();
        for (i, line) in lines.iter().enumerate() {
            let t = line.trim_start();
            if !t.starts_with("--") || t.starts_with("--help") || t.starts_with("--version") {
                continue;
            }
            // clap puts a short help on the option's line, a long one on the next line.
            let own = t
                .split_once("  ")
                .is_some_and(|(_, rest)| !rest.trim().is_empty());
            let next = lines.get(i + 1).is_some_and(|l| {
                let n = l.trim_start();
                !n.is_empty() && !n.starts_with('-') && l.len() - n.len() > line.len() - t.len()
            });
            assert!(own || next, "{command}: `{t}` has no help line");
        }
    }
}
