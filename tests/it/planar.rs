//! Two dimensions (docs/METHOD.md, *Two dimensions*): disks in a periodic 2D cell.
//!
//! **Closed forms.** On a lattice of equal disks (radius R, every |l| = 2R) each disk is a centre of
//! symmetry: the uniform-strain forces on it cancel in pairs (contacts at ±n), and their moments
//! `Σ n × f ∝ kt Σ_c [ε₁₂ cos 2θ_c − ½(ε₁₁ − ε₂₂) sin 2θ_c]` vanish for the square (θ = 0°, 90°) and the
//! hexagonal (θ = 0°, 60°, 120°) lattice. So U' = 0 is the exact field, and every shell's field too:
//! uniform = exact = LAF. With `M_ab = (1/A) Σ_c (E_a l)ᵀ S (E_b l)` over one disk's contacts:
//!
//! - square, A = 4R², contacts along e1 and e2: in-plane `M = diag(kn, kn, kt)` (E1, E2, E6), so
//!   `K = ı̂₂ᵀMı̂₂/4 = kn/2`, `G = ŝᵀMŝ/4 = kn/2`, `G_iso = (tr M − ı̂₂ᵀMı̂₂/2)/4 = (kn + kt)/4`.
//! - hexagonal, A = 2√3 R², three contact lines 60° apart, so `Σ n⊗n⊗n⊗n` is isotropic: under
//!   ε = e1e1 + e2e2 only normal forces, `tr σ = (1/A) Σ kn |l|² = 3 · 4R² kn / A = 2√3 kn`, so
//!   `K = tr σ/4 = (√3/2) kn`; under ε = e1e1 − e2e2, `(n·ε n) = cos 2θ`, `|ε n| = 1`, so
//!   `ε:σ = (4R²/A) Σ (kn cos² 2θ + kt sin² 2θ) = (2/√3)(3/2)(kn + kt)` and `G = ε:σ/4 = (√3/4)(kn + kt)`.
//! - the 2D analytical uniform form `K = φZ kn/2π`, `G = φZ (kn + kt)/4π` gives the same hexagonal values
//!   (Z = 6, φ = π/(2√3)) and, for the square (Z = 4, φ = π/4), K = kn/2 and G = G_iso = (kn + kt)/4.
//!
//! Disordered networks: energy bounds for every shell order and invariance under replication, in-plane
//! rotation, translation and change of units; bad 2D input refused with its file and the reason.

use std::path::Path;

use crate::common::{assert_same_moduli, close};
use lafield::estimate::method::{Basis, Method};
use lafield::estimate::predict::{PredictOptions, Prediction, predict};
use lafield::io::assembly::{Assembly, AssemblyError, Contact, Dimension, Particle};
use lafield::model::mandel;
use lafield::model::network::{self, Network};
use lafield::model::synth::{PlanarLattice, planar_lattice};
use lafield::model::transform;
use nalgebra::{Matrix3, Matrix6, SymmetricEigen, Vector3};

fn run(a: &Assembly, kt_kn: f64, shells: &[usize]) -> Prediction {
    let mut options = PredictOptions::new(kt_kn, shells.to_vec());
    options.exact_options.tolerance = 1e-12;
    predict(&Network::from_assembly(a), &options).expect("prediction")
}

fn stiffness(p: &Prediction, method: Method, m: Option<usize>, basis: Basis) -> Matrix6<f64> {
    let s = p.get(method, m, basis).unwrap().stiffness.unwrap();
    Matrix6::from_fn(|i, j| s[i][j])
}

/// The in-plane 3×3 block (Mandel E1, E2, E6) of a stiffness, symmetrised.
fn in_plane(m: &Matrix6<f64>) -> Matrix3<f64> {
    let ix = mandel::IN_PLANE;
    let b = Matrix3::from_fn(|i, j| m[(ix[i], ix[j])]);
    (b + b.transpose()) * 0.5
}

#[test]
fn lattices_have_their_closed_form_moduli() {
    let s3 = 3f64.sqrt();
    for kt in [0.75, 0.0] {
        let cases = [
            (PlanarLattice::Square, 0.5, 0.5, 0.25 * (1.0 + kt)),
            (
                PlanarLattice::Hexagonal,
                0.5 * s3,
                0.25 * s3 * (1.0 + kt),
                0.25 * s3 * (1.0 + kt),
            ),
        ];
        for (kind, k, g, g_iso) in cases {
            let a = planar_lattice(kind, 4, 0.7).unwrap();
            let p = run(&a, kt, &[1, 2, 3]);
            assert_eq!(p.dimension, Dimension::Two);
            for e in &p.estimates {
                let what = format!("{kind:?} kt={kt} {} m={:?} {}", e.method, e.m, e.basis);
                // 1e-12: sums of a few exact products over ≤ 100 contacts; no fluctuation is solved for.
                let g_want = if e.method == Method::UniformAnalytical {
                    g_iso
                } else {
                    g
                };
                for (got, want, name) in [
                    (e.k, k, "K"),
                    (e.g, g_want, "G"),
                    (e.k_iso, k, "K_iso"),
                    (e.g_iso, g_iso, "G_iso"),
                ] {
                    assert!(close(got, want, 1e-12), "{what} {name}: {got} vs {want}");
                }
            }
            // Nothing leaks out of the plane: the out-of-plane rows and columns are exactly zero.
            let m = stiffness(&p, Method::Exact, None, Basis::Stress);
            for a in [2, 3, 4] {
                assert!(m.row(a).iter().chain(m.column(a).iter()).all(|&x| x == 0.0));
            }
        }
    }
}

/// A disordered 2D network: a hexagonal lattice of spacing 2 with positions perturbed by up to ±0.02,
/// radii 1.05 ± 0.02 (so every lattice bond overlaps: |l| ≤ 2.057 < R_p + R_q), and each bond kept with
/// probability `keep`; rattlers are left to the network.
fn disordered(cells: usize, keep: f64, seed: u64) -> Assembly {
    let mut state = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    let mut uniform = move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut a = planar_lattice(PlanarLattice::Hexagonal, cells, 1.0).unwrap();
    for p in &mut a.particles {
        p.position.x += 0.04 * (uniform() - 0.5);
        p.position.y += 0.04 * (uniform() - 0.5);
        p.radius = 1.05 + 0.04 * (uniform() - 0.5);
    }
    a.contacts.retain(|_| uniform() < keep);
    a
}

#[test]
fn energy_bounds_hold_for_every_shell_order() {
    // Minimum potential energy: for each m the energy-based LAF stiffness minus the exact one is positive
    // semi-definite on the in-plane strains, and so is uniform minus exact.
    for (keep, kt) in [(0.8, 0.75), (0.7, 0.4), (0.85, 0.0)] {
        let a = disordered(10, keep, 7);
        let net = Network::from_assembly(&a);
        let p = run(&a, kt, &[1, 2, 3, 4, 5, 6]);
        let exact = in_plane(&stiffness(&p, Method::Exact, None, Basis::Stress));
        let exact_energy = in_plane(&stiffness(&p, Method::Exact, None, Basis::Energy));
        let uniform = in_plane(&stiffness(&p, Method::Uniform, None, Basis::Energy));
        let scale = uniform.norm();
        let z = net.coordination();
        // Stress = energy for the exact field: 1e-9 covers the 1e-12 residual times the condition of K.
        assert!((exact - exact_energy).norm() <= 1e-9 * scale, "Z={z}");
        // A genuine fluctuation: the exact moduli are well below Voigt on a disordered network.
        let e = p.get(Method::Exact, None, Basis::Stress).unwrap();
        let u = p.get(Method::Uniform, None, Basis::Stress).unwrap();
        assert!(
            e.g < 0.95 * u.g,
            "Z={z}: G exact {} vs uniform {}",
            e.g,
            u.g
        );
        let min_eig = |d: Matrix3<f64>| SymmetricEigen::new(d).eigenvalues.min() / scale;
        // −1e-10: rounding of matrices of norm ~1 is ~1e-15; the exact one carries the solve's 1e-12.
        assert!(
            min_eig(uniform - exact) >= -1e-10,
            "Z={z}: uniform below exact"
        );
        for m in 1..=6 {
            let laf = in_plane(&stiffness(&p, Method::Laf, Some(m), Basis::Energy));
            assert!(
                min_eig(laf - exact) >= -1e-10,
                "Z={z} kt={kt} m={m}: energy LAF below exact ({:e})",
                min_eig(laf - exact)
            );
        }
        // LAF converges towards the exact moduli: m = 6 is closer than m = 1.
        let dev = |m: usize| {
            let r = p.get(Method::Laf, Some(m), Basis::Energy).unwrap();
            r.dev_g.unwrap().abs()
        };
        assert!(dev(6) < dev(1), "Z={z}: m=6 {} vs m=1 {}", dev(6), dev(1));
    }
}

#[test]
fn moduli_are_invariant_under_replication_translation_rotation_and_units() {
    let a = disordered(6, 0.8, 11);
    let kt = 0.75;
    let shells = [1, 2];
    let base = run(&a, kt, &shells);
    // 1e-9: the same sums in another order and the exact solve's 1e-12 residual.
    let tol = 1e-9;
    for n in [[2, 1, 1], [2, 2, 1]] {
        let r = transform::replicate(&a, n);
        assert_eq!(r.dimension(), Dimension::Two);
        assert_same_moduli(
            &base,
            &run(&r, kt, &shells),
            tol,
            &format!("replicate {n:?}"),
        );
    }
    let t = transform::translate(&a, Vector3::new(0.37, -1.3, 0.0));
    assert_same_moduli(&base, &run(&t, kt, &shells), tol, "translation");
    // Units: every length × 3.7 (2D moduli are forces per length, like kn), and kn = 5.
    let s = transform::scale(&a, 3.7);
    assert_same_moduli(&base, &run(&s, kt, &shells), tol, "lengths × 3.7");
    let mut options = PredictOptions::new(kt, shells.to_vec());
    options.exact_options.tolerance = 1e-12;
    options.kn = 5.0;
    let stiff = predict(&Network::from_assembly(&a), &options).unwrap();
    assert_same_moduli(&base, &stiff, tol, "kn = 5");

    // In-plane rotation: K and the isotropic projection are invariant, the in-plane tensor rotates.
    let angle: f64 = 0.7;
    let q = Matrix3::new(
        angle.cos(),
        -angle.sin(),
        0.0,
        angle.sin(),
        angle.cos(),
        0.0,
        0.0,
        0.0,
        1.0,
    );
    let rotated = run(&transform::rotate(&a, &q), kt, &shells);
    let qm = mandel::rotation(&q);
    for (x, y) in base.estimates.iter().zip(&rotated.estimates) {
        let what = format!("rotation: {} m={:?} {}", x.method, x.m, x.basis);
        assert!(close(x.k, y.k, tol), "{what} K");
        assert!(close(x.k_iso, y.k_iso, tol), "{what} K_iso");
        assert!(close(x.g_iso, y.g_iso, tol), "{what} G_iso");
        if let (Some(sx), Some(sy)) = (x.stiffness, y.stiffness) {
            let mx = Matrix6::from_fn(|i, j| sx[i][j]);
            let my = Matrix6::from_fn(|i, j| sy[i][j]);
            let want = qm * mx * qm.transpose();
            assert!((want - my).norm() <= tol * mx.norm(), "{what} tensor");
        }
    }
}

#[test]
fn two_contact_disks_stay_and_rattlers_go_iteratively() {
    // A triangle of disks (2 contacts each) stays in 2D (it would go in 3D: < 3 contacts); a tail
    // 0–3–4 goes: 4 has one contact, then 3 is left with one.
    let positions = [
        (0.0, 0.0),
        (2.0, 0.0),
        (1.0, 3f64.sqrt()),
        (-2.0, 0.0),
        (-4.0, 0.0),
    ];
    let particles = positions
        .iter()
        .enumerate()
        .map(|(i, &(x, y))| Particle {
            id: i as i64,
            position: Vector3::new(x, y, 0.0),
            radius: 1.0,
        })
        .collect();
    let contacts = [(0, 1), (1, 2), (2, 0), (0, 3), (3, 4)]
        .map(|(p, q)| Contact {
            p,
            q,
            shift: [0; 3],
        })
        .to_vec();
    let mut a = Assembly {
        particles,
        contacts,
        cell: lafield::io::assembly::planar_cell(&nalgebra::Matrix2::new(50.0, 0.0, 0.0, 50.0)),
        meta: Default::default(),
        particle_extra: Default::default(),
        contact_extra: Default::default(),
    };
    assert!(network::rattlers(&a).iter().all(|&r| r), "3D: all rattlers");
    a.set_planar();
    assert_eq!(network::rattlers(&a), vec![false, false, false, true, true]);
}

#[test]
fn stats_of_the_hexagonal_lattice() {
    let a = planar_lattice(PlanarLattice::Hexagonal, 5, 1.0).unwrap();
    let s = network::statistics(&a);
    assert_eq!((s.particles, s.rattlers, s.network_contacts), (25, 0, 75));
    assert!(close(s.z, 6.0, 1e-15));
    // RI = Z/3 (frictional isostatic disks: Z = 3).
    assert!(close(s.redundancy_index, 2.0, 1e-15));
    // Area fraction π R² / (2√3 R²).
    let phi = std::f64::consts::PI / (2.0 * 3f64.sqrt());
    assert!(close(s.solid_fraction_network, phi, 1e-14));
    // Isotropic in the plane: eigenvalues 0 (out of plane), 1/2, 1/2, no anisotropy.
    for (got, want) in s.fabric_eigenvalues.iter().zip([0.0, 0.5, 0.5]) {
        assert!((got - want).abs() < 1e-14, "{:?}", s.fabric_eigenvalues);
    }
    assert!(s.fabric_anisotropy < 1e-13, "{}", s.fabric_anisotropy);
    let json = serde_json::to_value(&s).unwrap();
    assert_eq!(json["dimension"], 2);
    // The square lattice's fabric, Φ = ½ I₂ as well (eigenvalues), is isotropic to second order too.
    let sq = network::statistics(&planar_lattice(PlanarLattice::Square, 3, 1.0).unwrap());
    assert!(close(sq.redundancy_index, 4.0 / 3.0, 1e-15));
}

fn write(dir: &Path, name: &str, text: &str) {
    std::fs::write(dir.join(name), text).unwrap();
}

/// A minimal valid 2D assembly: the square lattice of 2 × 2 disks of radius 0.5.
fn square_files(dir: &Path) {
    write(
        dir,
        "meta.json",
        "{\"dimension\": 2, \"cell\": [[2.0, 0.0], [0.0, 2.0]]}\n",
    );
    write(
        dir,
        "particles.csv",
        "id,x,y,radius\n0,0,0,0.5\n1,1,0,0.5\n2,0,1,0.5\n3,1,1,0.5\n",
    );
    write(
        dir,
        "contacts.csv",
        "p,q,sx,sy\n0,1,0,0\n1,0,1,0\n2,3,0,0\n3,2,1,0\n0,2,0,0\n2,0,0,1\n1,3,0,0\n3,1,0,1\n",
    );
}

#[test]
fn a_2d_assembly_reads_and_writes_back_exactly() {
    let dir = tempfile::tempdir().unwrap();
    square_files(dir.path());
    let a = Assembly::read(dir.path()).unwrap();
    assert_eq!(a.dimension(), Dimension::Two);
    assert_eq!(a.volume(), 4.0);
    assert!(a.particles.iter().all(|p| p.position.z == 0.0));
    assert!(a.contacts.iter().all(|c| c.shift[2] == 0));
    let p = run(&a, 0.75, &[1]);
    assert!(close(p.estimates[2].k, 0.5, 1e-12), "{:?}", p.estimates[2]);

    let out = tempfile::tempdir().unwrap();
    a.write(out.path()).unwrap();
    let text = |f: &str| std::fs::read_to_string(out.path().join(f)).unwrap();
    assert!(text("particles.csv").starts_with("id,x,y,radius\n0,0.0,0.0,0.5\n"));
    assert!(text("contacts.csv").starts_with("p,q,sx,sy\n0,1,0,0\n"));
    let meta: serde_json::Value = serde_json::from_str(&text("meta.json")).unwrap();
    assert_eq!(meta["cell"], serde_json::json!([[2.0, 0.0], [0.0, 2.0]]));
    assert_eq!(meta["dimension"], 2);
    let back = Assembly::read(out.path()).unwrap();
    assert_eq!(back, a);

    let lattice = planar_lattice(PlanarLattice::Hexagonal, 3, 1.0).unwrap();
    lattice.write(out.path()).unwrap();
    let back = Assembly::read(out.path()).unwrap();
    assert_eq!(
        (&back.particles, &back.contacts, back.cell, &back.meta),
        (
            &lattice.particles,
            &lattice.contacts,
            lattice.cell,
            &lattice.meta
        )
    );
}

/// The reader's message on a broken copy of the square files.
fn refusal(edit: impl FnOnce(&Path)) -> String {
    let dir = tempfile::tempdir().unwrap();
    square_files(dir.path());
    edit(dir.path());
    match Assembly::read(dir.path()) {
        Ok(_) => panic!("accepted"),
        Err(e) => {
            let text = e.to_string();
            assert!(
                !matches!(e, AssemblyError::Read { .. }),
                "not a format error: {text}"
            );
            text
        }
    }
}

#[test]
fn bad_2d_input_is_refused_clearly() {
    let z = refusal(|d| {
        write(
            d,
            "particles.csv",
            "id,x,y,z,radius\n0,0,0,0,0.5\n1,1,0,0,0.5\n2,0,1,0,0.5\n3,1,1,0,0.5\n",
        )
    });
    assert!(
        z.contains("particles.csv:1") && z.contains("column `z`") && z.contains("2D"),
        "{z}"
    );
    let sz = refusal(|d| write(d, "contacts.csv", "p,q,sx,sy,sz\n0,1,0,0,0\n"));
    assert!(
        sz.contains("contacts.csv:1") && sz.contains("column `sz`") && sz.contains("2D"),
        "{sz}"
    );
    let cell = refusal(|d| {
        write(
            d,
            "meta.json",
            "{\"dimension\": 2, \"cell\": [[2, 0, 0], [0, 2, 0], [0, 0, 2]]}",
        )
    });
    assert!(
        cell.contains("meta.json") && cell.contains("2 rows") && cell.contains("2×2"),
        "{cell}"
    );
    let dim = refusal(|d| {
        write(
            d,
            "meta.json",
            "{\"dimension\": 4, \"cell\": [[2, 0], [0, 2]]}",
        )
    });
    assert!(dim.contains("`dimension` is 4"), "{dim}");
    // A 2×2 cell without the dimension: 3D, and the message says how to declare 2D.
    let undeclared = refusal(|d| write(d, "meta.json", "{\"cell\": [[2, 0], [0, 2]]}"));
    assert!(undeclared.contains("\"dimension\": 2"), "{undeclared}");
    // Every 3D check still applies: a gap is refused with its line.
    let gap = refusal(|d| write(d, "contacts.csv", "p,q,sx,sy\n0,1,0,0\n0,3,0,0\n"));
    assert!(
        gap.contains("contacts.csv:3") && gap.contains("do not touch"),
        "{gap}"
    );
    let duplicate = refusal(|d| write(d, "contacts.csv", "p,q,sx,sy\n0,1,0,0\n1,0,0,0\n"));
    assert!(duplicate.contains("duplicate contact"), "{duplicate}");
}

/// `bench` runs in 2D with the 2D moduli (the hexagonal closed forms of the header, every estimator);
/// the prestressed solve and the DEM probes other than YADE's frozen one refuse a 2D assembly by name
/// instead of answering with the 3D formulas.
#[test]
fn bench_runs_in_2d_and_three_d_only_parts_refuse_a_planar_assembly() {
    let a = planar_lattice(PlanarLattice::Hexagonal, 4, 1.0).unwrap();
    let net = Network::from_assembly(&a);
    let rows = lafield::studies::bench::run(
        &net,
        0.75,
        &[1, 2],
        &[lafield::estimate::exact::ExactOptions::default()],
        &lafield::progress::Silent,
    )
    .expect("bench in 2D");
    assert_eq!(rows.len(), 4, "uniform, exact, LAF m = 1, 2");
    let (k, g) = (3f64.sqrt() / 2.0, 3f64.sqrt() / 4.0 * 1.75);
    for r in &rows {
        // the lattice's fields are exactly uniform: CG stops at its tolerance, the rest is rounding
        assert!(close(r.k, k, 1e-9) && close(r.g, g, 1e-9), "{r:?}");
    }
    let mut options = PredictOptions::new(0.75, vec![]);
    let forces = vec![nalgebra::Vector3::zeros(); net.contacts.len()];
    options.prestress = Some((forces, lafield::estimate::prestress::LeverArm::Radius));
    let err = predict(&net, &options).unwrap_err().to_string();
    assert!(err.contains("--prestress") && err.contains("2D"), "{err}");
    use lafield::dem::{self, EngineKind, ProbeRequest};
    let frozen = ProbeRequest::defaults(EngineKind::Yade, 0.75, 1e-6);
    assert!(dem::planar_supported(EngineKind::Yade, &frozen, Dimension::Two).is_ok());
    let liggghts = ProbeRequest::defaults(EngineKind::Liggghts, 0.75, 1e-6);
    let err = dem::planar_supported(EngineKind::Liggghts, &liggghts, Dimension::Two)
        .unwrap_err()
        .to_string();
    assert!(err.contains("2D") && err.contains("liggghts"), "{err}");
    let mut prestressed = frozen.clone();
    prestressed.options.mode = Some(dem::ProbeMode::Prestress);
    let err = dem::planar_supported(EngineKind::Yade, &prestressed, Dimension::Two)
        .unwrap_err()
        .to_string();
    assert!(err.contains("2D") && err.contains("prestress"), "{err}");
    for (engine, request) in [
        (EngineKind::Liggghts, &liggghts),
        (EngineKind::Yade, &prestressed),
    ] {
        assert!(dem::planar_supported(engine, request, Dimension::Three).is_ok());
    }
}
