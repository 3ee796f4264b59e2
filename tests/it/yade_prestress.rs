//! YADE's prestressed probe against the prestressed solve with YADE's own kinematics (feature
//! `external-dem`): the stored shear force turned with the normal and the particles' spin (ScGeom::rotate)
//! and, with avoidGranularRatcheting, α-scaled translations; evaluated on the state YADE probed.
#![cfg(feature = "external-dem")]

use std::path::PathBuf;

use lafield::dem::{self, Engine, EngineKind, ProbeMode, ProbeRequest, yade::Yade};
use lafield::estimate::prestress::Kinematics;
use lafield::model::synth::{self, Lattice};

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

/// The small-lattice case before the packings (issue 16, item 1): 32 spheres of a 2×2×2 fcc cell,
/// perturbed by 0.01 R and inflated by 3 % (δ/|l| ≈ 0.03 at all 192 contacts, forces kn δ, kn = 1), so
/// the prestress terms are ~3e-2 of the stiffness and the relaxed state is not the lattice. YADE's
/// prestressed probe on it, kt/kn 0.8 and 0.2, with and without AGR, must match the model on YADE's
/// relaxed reference to 1e-5 (the tolerance of the packings above; a missed prestress term would show
/// at ~1e-2, which the second assertion checks the test can see).
#[test]
fn prestressed_yade_probe_of_a_small_lattice_matches_yades_own_kinematics() {
    let engine = Yade::default();
    let root = tempfile::tempdir().unwrap();
    let dir = root.path().join("fcc-2-prestressed");
    let lattice = synth::lattice(Lattice::FaceCentredCubic, 2, 1.0).unwrap();
    synth::perturb(&lattice, 0.01, 1.03, 5).write(&dir).unwrap();
    for kt_kn in [0.8, 0.2] {
        for agr in [true, false] {
            let mut request = ProbeRequest::defaults(EngineKind::Yade, kt_kn, 1e-6);
            request.options.avoid_granular_ratcheting = Some(agr);
            request.options.mode = Some(ProbeMode::Prestress);
            let (result, _) = dem::probe(&engine, &dir, &request).unwrap();
            assert_eq!(
                result.contacts, 192,
                "the lattice's contacts are all probed"
            );
            let exact =
                dem::compare_with_exact(&dir, &result, engine.convention(&request)).unwrap();
            let own = exact
                .iter()
                .find(|c| c.engine_network && c.spring == Kinematics::Yade { agr })
                .expect("the YADE-kinematics solution on YADE's reference");
            let frozen = exact
                .iter()
                .find(|c| c.engine_network && !c.prestressed)
                .expect("the frozen solution on YADE's reference");
            for (dem, model, unstressed, what) in [
                (result.k, own.k, frozen.k, "K"),
                (result.g, own.g, frozen.g, "G"),
            ] {
                let rel = (dem / model - 1.0).abs();
                eprintln!(
                    "fcc-2 kt/kn {kt_kn} AGR {agr}: {what} DEM {dem} model {model} ({rel:e}), frozen {unstressed}"
                );
                assert!(
                    rel < 1e-5,
                    "kt/kn {kt_kn}, AGR {agr}: {what} {dem} vs {model} ({rel:e})"
                );
            }
            // The prestress is large enough to matter: its terms move G by far more than 1e-5.
            assert!(
                (result.g / frozen.g - 1.0).abs() > 1e-3,
                "kt/kn {kt_kn}, AGR {agr}: G {} vs frozen {}",
                result.g,
                frozen.g
            );
        }
    }
}
