//! YADE's prestressed probe against the prestressed solve with YADE's own kinematics (feature
//! `external-dem`): the stored shear force turned with the normal and the particles' spin (ScGeom::rotate)
//! and, with avoidGranularRatcheting, α-scaled translations; evaluated on the state YADE probed.
#![cfg(feature = "external-dem")]

use std::path::PathBuf;

use lafield::dem::{self, Engine, EngineKind, ProbeMode, ProbeRequest, yade::Yade};
use lafield::estimate::prestress::Kinematics;

fn fixture_copy(name: &str) -> lafield::io::workdir::WorkDir {
    let src = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures")
        .join(name);
    dem::private_copy(&src).unwrap()
}

/// kt/kn 0.8 and 0.2, with and without AGR, on yade-p7e-3-500: every DEM modulus within 1e-5 of the
/// model's on YADE's relaxed reference network (measured ~1e-9: the probe relaxes to 1e-8 and takes
/// central differences, so 1e-5 leaves a wide margin while the LIGGGHTS-spring model, off by up to
/// 8e-3 with AGR and 1.5e-4 without, fails it).
#[test]
fn prestressed_yade_probe_matches_yades_own_kinematics() {
    let engine = Yade::default();
    let copy = fixture_copy("yade-p7e-3-500");
    for kt_kn in [0.8, 0.2] {
        for agr in [true, false] {
            let mut request = ProbeRequest::defaults(EngineKind::Yade, kt_kn, 1e-6);
            request.options.avoid_granular_ratcheting = Some(agr);
            request.options.mode = Some(ProbeMode::Prestress);
            let (result, _) = dem::probe(&engine, copy.path(), &request).unwrap();
            assert!(result.reference.is_some(), "the relaxed reference is saved");
            let exact =
                dem::compare_with_exact(copy.path(), &result, engine.convention(&request)).unwrap();
            let own = exact
                .iter()
                .find(|c| c.engine_network && c.spring == Kinematics::Yade { agr })
                .expect("the YADE-kinematics solution on YADE's reference");
            for (dem, model, what) in [(result.k, own.k, "K"), (result.g, own.g, "G")] {
                let rel = (dem / model - 1.0).abs();
                assert!(
                    rel < 1e-5,
                    "kt/kn {kt_kn}, AGR {agr}: {what} {dem} vs {model} ({rel:e})"
                );
            }
            // The model is not trivially close: the LIGGGHTS spring on the same state is farther off.
            let projected = exact
                .iter()
                .find(|c| c.engine_network && c.prestressed && c.spring == Kinematics::Projected)
                .unwrap();
            assert!(
                (result.g / projected.g - 1.0).abs() > (result.g / own.g - 1.0).abs(),
                "kt/kn {kt_kn}, AGR {agr}"
            );
        }
    }
}
