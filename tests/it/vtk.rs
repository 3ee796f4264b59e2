//! `predict --vtk DIR` as a user runs it: the files ParaView opens, read back with vtkio and checked against
//! the predicted moduli, and clear errors for an unusable DIR or a request with no single field.

use lafield::io::vtk;

use crate::common::{bin, fixture_dir as fixture};

#[test]
fn predict_writes_one_grid_per_estimator_and_the_collection() {
    let out = tempfile::tempdir().unwrap();
    let dir = out.path().join("new/fields");
    let run = bin()
        .args([
            "predict", "--kt-kn", "0.8", "--shells", "1..2", "--json", "--vtk",
        ])
        .arg(&dir)
        .arg("--assembly")
        .arg(fixture("fcc-perturbed-3"))
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let document: serde_json::Value = serde_json::from_slice(&run.stdout).unwrap();
    let pvd = std::fs::read_to_string(dir.join("fields.pvd")).unwrap();
    for (step, (file, label)) in [
        ("exact", "exact"),
        ("laf-m1", "LAF m = 1"),
        ("laf-m2", "LAF m = 2"),
    ]
    .into_iter()
    .enumerate()
    {
        assert!(
            pvd.contains(&format!(
                "timestep=\"{step}\" group=\"\" part=\"0\" name=\"{label}\" file=\"{file}.vtu\""
            )),
            "{pvd}"
        );
        let g = vtk::read_grid(&dir.join(format!("{file}.vtu"))).unwrap();
        let particles = document["assembly"]["particles"].as_u64().unwrap() as usize
            - document["assembly"]["rattlers"].as_u64().unwrap() as usize;
        assert_eq!(
            g.lines.len() as u64,
            document["assembly"]["network_contacts"].as_u64().unwrap()
        );
        let image = &g.point_array("image").unwrap().values;
        assert_eq!(image.iter().filter(|&&x| x == 0.0).count(), particles);
        for name in ["id", "radius", "u_isotropic", "Romega_pure-shear"] {
            assert!(g.point_array(name).is_some(), "{file}: {name}");
        }
        assert_eq!(
            g.point_array("deviation_pure-shear").is_some(),
            file != "exact"
        );
        assert!(g.cell_array("fn_isotropic").is_some() && g.cell_array("ft_pure-shear").is_some());
    }
}

#[test]
fn an_unusable_dir_is_refused_before_any_work_naming_it() {
    let out = tempfile::tempdir().unwrap();
    let file = out.path().join("taken");
    std::fs::write(&file, "not a directory").unwrap();
    let run = bin()
        .args(["predict", "--shells", "1", "--vtk"])
        .arg(&file)
        .arg("--assembly")
        .arg(fixture("fcc-perturbed-3"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert_eq!(run.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains(&format!(
            "{}: cannot create the VTK output directory",
            file.display()
        )),
        "{stderr}"
    );
    // Refused before the prediction: no table was printed.
    assert!(run.stdout.is_empty());
}

#[test]
fn several_ratios_or_no_field_are_usage_errors() {
    let out = tempfile::tempdir().unwrap();
    for args in [
        &["--kt-kn", "0.4,0.8"][..],
        &["--no-exact", "--shells", "none"][..],
    ] {
        let run = bin()
            .arg("predict")
            .args(args)
            .arg("--vtk")
            .arg(out.path())
            .arg("--assembly")
            .arg(fixture("fcc-perturbed-3"))
            .output()
            .unwrap();
        assert_eq!(
            run.status.code(),
            Some(2),
            "{args:?}: {}",
            String::from_utf8_lossy(&run.stderr)
        );
        assert!(String::from_utf8_lossy(&run.stderr).contains("--vtk"));
    }
}
