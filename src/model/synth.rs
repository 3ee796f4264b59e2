//! Synthetic assemblies for fixtures and tests: perfect and perturbed lattices, and random jammed packings
//! of soft frictionless spheres (FIRE energy minimisation), optionally thinned to a lower coordination.
//!
//! These stand in for DEM packings where a test needs a network of known structure; the DEM drivers make
//! the paper's frictional packings.

use nalgebra::{Matrix3, Vector3};
use rand::rngs::StdRng;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use serde_json::{Map, Value, json};

use crate::io::assembly::{Assembly, Contact, Dimension, ExtraColumns, Particle};
use crate::model::network::Network;

/// Which lattice.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Lattice {
    /// Simple cubic: spacing 2R, 6 contacts per particle.
    SimpleCubic,
    /// Face-centred cubic: cubic cell side 2√2 R, 12 contacts per particle.
    FaceCentredCubic,
}

/// A lattice of `cells³` cubic cells with touching spheres of radius `radius`, contacts found by distance.
pub fn lattice(kind: Lattice, cells: usize, radius: f64) -> Result<Assembly, SynthError> {
    let (side, basis): (f64, Vec<[f64; 3]>) = match kind {
        Lattice::SimpleCubic => (2.0 * radius, vec![[0.0, 0.0, 0.0]]),
        Lattice::FaceCentredCubic => (
            2.0 * std::f64::consts::SQRT_2 * radius,
            vec![
                [0.0, 0.0, 0.0],
                [0.5, 0.5, 0.0],
                [0.5, 0.0, 0.5],
                [0.0, 0.5, 0.5],
            ],
        ),
    };
    let mut positions = Vec::new();
    for i in 0..cells {
        for j in 0..cells {
            for k in 0..cells {
                for b in &basis {
                    positions.push(
                        Vector3::new(i as f64 + b[0], j as f64 + b[1], k as f64 + b[2]) * side,
                    );
                }
            }
        }
    }
    let length = side * cells as f64;
    let radii = vec![radius; positions.len()];
    assembly_from_positions(positions, radii, length, 1e-10)
}

/// Which 2D lattice of equal disks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlanarLattice {
    /// Square: spacing 2R, 4 contacts per disk.
    Square,
    /// Hexagonal (triangular): 6 contacts per disk.
    Hexagonal,
}

/// A 2D lattice of `cells × cells` unit cells of touching disks of radius `radius` (one disk per unit
/// cell; square `a₁ = 2R e₁, a₂ = 2R e₂`, hexagonal `a₂ = 2R (e₁/2 + √3/2 e₂)`), periodic cell
/// `[cells a₁, cells a₂]`, contacts to the lattice neighbours. At least 2 cells a side, so that no
/// disk touches its own image.
pub fn planar_lattice(
    kind: PlanarLattice,
    cells: usize,
    radius: f64,
) -> Result<Assembly, SynthError> {
    if cells < 2 {
        return Err(SynthError::BadParameter(format!(
            "a planar lattice needs at least 2 cells a side (got {cells}): with one, a disk would touch its own image"
        )));
    }
    let d = 2.0 * radius;
    let (a1, a2, steps): (Vector3<f64>, Vector3<f64>, &[(i32, i32)]) = match kind {
        PlanarLattice::Square => (
            Vector3::new(d, 0.0, 0.0),
            Vector3::new(0.0, d, 0.0),
            &[(1, 0), (0, 1)],
        ),
        PlanarLattice::Hexagonal => (
            Vector3::new(d, 0.0, 0.0),
            Vector3::new(0.5 * d, 0.5 * 3f64.sqrt() * d, 0.0),
            &[(1, 0), (0, 1), (-1, 1)],
        ),
    };
    let n = cells as i32;
    let index = |i: i32, j: i32| (i.rem_euclid(n) * n + j.rem_euclid(n)) as usize;
    let mut particles = Vec::new();
    let mut contacts = Vec::new();
    for i in 0..n {
        for j in 0..n {
            particles.push(Particle {
                id: index(i, j) as i64,
                position: a1 * f64::from(i) + a2 * f64::from(j),
                radius,
            });
            for &(di, dj) in steps {
                let (ti, tj) = (i + di, j + dj);
                contacts.push(Contact {
                    p: index(i, j),
                    q: index(ti, tj),
                    shift: [ti.div_euclid(n), tj.div_euclid(n), 0],
                });
            }
        }
    }
    let h = nalgebra::Matrix2::new(
        a1.x * cells as f64,
        a2.x * cells as f64,
        a1.y * cells as f64,
        a2.y * cells as f64,
    );
    let mut assembly = Assembly {
        particles,
        contacts,
        cell: crate::io::assembly::planar_cell(&h),
        meta: Map::new(),
        particle_extra: ExtraColumns::default(),
        contact_extra: ExtraColumns::default(),
    };
    assembly.set_planar();
    Ok(assembly)
}

/// Perturbs every position by a uniform offset in `[−amplitude, amplitude]³` and scales every radius by
/// `inflate`; the contact list is kept (the caller checks that it still touches).
pub fn perturb(assembly: &Assembly, amplitude: f64, inflate: f64, seed: u64) -> Assembly {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut out = assembly.clone();
    for p in &mut out.particles {
        for x in p.position.iter_mut() {
            *x += rng.random_range(-amplitude..=amplitude);
        }
        p.radius *= inflate;
    }
    out
}

/// Spheres in a periodic cube of side `length` with contacts wherever `|l| ≤ (R_p + R_q)(1 + tolerance)`.
///
/// Only the minimum image of each pair is tested, so the cube must be wider than twice the reach.
pub fn assembly_from_positions(
    positions: Vec<Vector3<f64>>,
    radii: Vec<f64>,
    length: f64,
    tolerance: f64,
) -> Result<Assembly, SynthError> {
    let rmax = radii.iter().copied().fold(0.0, f64::max);
    let reach = 2.0 * rmax * (1.0 + tolerance);
    if length <= 2.0 * reach {
        return Err(SynthError::CellTooSmall { length, reach });
    }
    let grid = CellGrid::new(&positions, length, reach);
    let mut contacts = Vec::new();
    for p in 0..positions.len() {
        grid.for_each_neighbour(&positions, p, |q, d| {
            // d = minimum image of X_q − X_p; keep each pair once, from its lower index.
            if q > p && d.norm() <= (radii[p] + radii[q]) * (1.0 + tolerance) {
                let raw = positions[q] - positions[p];
                let shift = (d - raw) / length;
                contacts.push(Contact {
                    p,
                    q,
                    shift: [0, 1, 2].map(|k| shift[k].round() as i32),
                });
            }
        });
    }
    Ok(Assembly {
        particles: positions
            .into_iter()
            .zip(radii)
            .enumerate()
            .map(|(i, (position, radius))| Particle {
                id: i as i64,
                position,
                radius,
            })
            .collect(),
        contacts,
        cell: Matrix3::identity() * length,
        meta: Map::new(),
        particle_extra: ExtraColumns::default(),
        contact_extra: ExtraColumns::default(),
    })
}

/// A uniform grid of bins over a periodic cube, for neighbour search within `reach`.
struct CellGrid {
    length: f64,
    bins: usize,
    members: Vec<Vec<usize>>,
}

impl CellGrid {
    fn new(positions: &[Vector3<f64>], length: f64, reach: f64) -> Self {
        // At least 3 bins per side, or the 27-bin stencil would visit a bin twice.
        let bins = ((length / reach).floor() as usize).max(1);
        let bins = if bins < 3 { 1 } else { bins };
        let mut members = vec![Vec::new(); bins * bins * bins];
        for (i, x) in positions.iter().enumerate() {
            members[Self::bin_of(x, length, bins)].push(i);
        }
        Self {
            length,
            bins,
            members,
        }
    }

    fn coord(x: f64, length: f64, bins: usize) -> usize {
        let u = x.rem_euclid(length) / length;
        ((u * bins as f64) as usize).min(bins - 1)
    }

    fn bin_of(x: &Vector3<f64>, length: f64, bins: usize) -> usize {
        let (i, j, k) = (
            Self::coord(x.x, length, bins),
            Self::coord(x.y, length, bins),
            Self::coord(x.z, length, bins),
        );
        (i * bins + j) * bins + k
    }

    /// Calls `f(q, d)` for every other particle q in the neighbouring bins, with d the minimum image of
    /// `X_q − X_p`.
    fn for_each_neighbour(
        &self,
        positions: &[Vector3<f64>],
        p: usize,
        mut f: impl FnMut(usize, Vector3<f64>),
    ) {
        let b = self.bins as i64;
        let x = positions[p];
        let home = [x.x, x.y, x.z].map(|c| Self::coord(c, self.length, self.bins) as i64);
        let range: &[i64] = if self.bins == 1 { &[0] } else { &[-1, 0, 1] };
        for &di in range {
            for &dj in range {
                for &dk in range {
                    let (i, j, k) = (
                        (home[0] + di).rem_euclid(b),
                        (home[1] + dj).rem_euclid(b),
                        (home[2] + dk).rem_euclid(b),
                    );
                    for &q in &self.members[((i * b + j) * b + k) as usize] {
                        if q == p {
                            continue;
                        }
                        let d =
                            (positions[q] - x).map(|c| c - self.length * (c / self.length).round());
                        f(q, d);
                    }
                }
            }
        }
    }
}

/// Radius distribution of a jammed packing.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Sizes {
    /// The paper's: radii 1.025 and 0.975, equal numbers (alternating).
    Bidisperse,
    /// Radii between `r_min` and `ratio · r_min` with a number density in `ln R` proportional to
    /// `R^−exponent` (0: log-uniform, each factor of size equally populated by number; 3: each factor of
    /// size holds the same solid volume), scaled so that the number mean is exactly 1. The drawn extremes
    /// are pinned to `r_min` and `ratio · r_min`, so the ratio is exact.
    PowerLaw { ratio: f64, exponent: f64 },
}

impl Sizes {
    /// The radii of `n` particles (deterministic in `seed`).
    pub fn radii(self, n: usize, seed: u64) -> Vec<f64> {
        match self {
            Sizes::Bidisperse => (0..n)
                .map(|i| if i % 2 == 0 { 1.025 } else { 0.975 })
                .collect(),
            Sizes::PowerLaw { ratio, exponent } => {
                // A separate stream from the positions', so that the sizes do not depend on n's use there.
                let mut rng = StdRng::seed_from_u64(seed ^ 0x5eed_5123);
                let span = ratio.ln();
                let mut u: Vec<f64> = (0..n).map(|_| rng.random::<f64>()).collect();
                // Pin the extremes to the stated ratio (n ≥ 2 is checked by the caller).
                u[0] = 0.0;
                u[n - 1] = 1.0;
                // Inverse CDF of the density ∝ e^(−a t) on t = ln(R/r_min) ∈ [0, span].
                let a = exponent;
                let t = |x: f64| {
                    if a.abs() < 1e-12 {
                        x * span
                    } else {
                        -(1.0 - x * (1.0 - (-a * span).exp())).ln() / a
                    }
                };
                let raw: Vec<f64> = u.iter().map(|&x| t(x).exp()).collect();
                let mean = raw.iter().sum::<f64>() / n as f64;
                raw.into_iter().map(|r| r / mean).collect()
            }
        }
    }
}

/// Parameters of a random jammed packing.
#[derive(Clone, Copy, Debug)]
pub struct JammedParams {
    pub particles: usize,
    /// Radius distribution.
    pub sizes: Sizes,
    /// Target solid fraction (above jamming, ≈ 0.64, for a load-bearing network).
    pub solid_fraction: f64,
    pub seed: u64,
    /// Stop when the largest net force is below this fraction of the mean contact force.
    pub force_tolerance: f64,
    pub max_steps: usize,
}

/// What the minimisation reached.
#[derive(Clone, Copy, Debug)]
pub struct JammedReport {
    pub steps: usize,
    pub max_force_ratio: f64,
}

/// A random packing of soft spheres (`params.sizes`: the paper's bidisperse radii, or log-uniform
/// polydisperse ones) in a periodic cube, relaxed to a minimum of the harmonic overlap energy by FIRE
/// (Bitzek et al. 2006). Every sphere has unit mass and unit contact stiffness: only the minimum matters.
pub fn jammed(params: &JammedParams) -> Result<(Assembly, JammedReport), SynthError> {
    jammed_in(params, Dimension::Three)
}

/// `jammed` for disks in a periodic square (`params.solid_fraction` is then the area fraction; jamming
/// of frictionless disks is near 0.84): the same minimisation with every position at z = 0, where the
/// forces stay in the plane. A 2D assembly (`"dimension": 2`).
pub fn jammed_planar(params: &JammedParams) -> Result<(Assembly, JammedReport), SynthError> {
    jammed_in(params, Dimension::Two)
}

fn jammed_in(
    params: &JammedParams,
    dimension: Dimension,
) -> Result<(Assembly, JammedReport), SynthError> {
    let planar = dimension == Dimension::Two;
    let n = params.particles;
    if n < 2 || !(params.solid_fraction > 0.0 && params.solid_fraction < 1.0) {
        return Err(SynthError::BadParameter(format!(
            "a jammed packing needs at least 2 particles and a solid fraction in (0, 1), got {n} and {}",
            params.solid_fraction
        )));
    }
    if let Sizes::PowerLaw { ratio, exponent } = params.sizes
        && !(ratio.is_finite() && (1.0..=100.0).contains(&ratio) && exponent.abs() <= 10.0)
    {
        return Err(SynthError::BadParameter(format!(
            "radius ratio {ratio} must be in [1, 100] and the size exponent {exponent} in [-10, 10]"
        )));
    }
    let radii = params.sizes.radii(n, params.seed);
    let rmax = radii.iter().copied().fold(0.0, f64::max);
    let pi = std::f64::consts::PI;
    let length = if planar {
        let solid: f64 = radii.iter().map(|r| pi * r * r).sum();
        (solid / params.solid_fraction).sqrt()
    } else {
        let solid: f64 = radii.iter().map(|r| 4.0 / 3.0 * pi * r * r * r).sum();
        (solid / params.solid_fraction).cbrt()
    };
    // The minimum-image contact search needs a cell wider than twice the widest contact: refuse before
    // the minimisation rather than after it.
    if length <= 4.0 * rmax {
        return Err(SynthError::CellTooSmall {
            length,
            reach: 2.0 * rmax,
        });
    }
    let mut rng = StdRng::seed_from_u64(params.seed);
    let mut x: Vec<Vector3<f64>> = (0..n)
        .map(|_| {
            let (a, b) = (rng.random(), rng.random());
            // The 3D stream draws z third: 3D packings stay those of the same seed as before.
            let c = if planar { 0.0 } else { rng.random() };
            Vector3::new(a, b, c) * length
        })
        .collect();
    let mut v = vec![Vector3::zeros(); n];
    let forces = |x: &[Vector3<f64>]| -> (Vec<Vector3<f64>>, f64, usize) {
        // Reach of the widest pair, with a margin so that the bins never miss a touching pair.
        let grid = CellGrid::new(x, length, 2.0 * rmax * 1.025);
        let mut f = vec![Vector3::zeros(); n];
        let mut total = 0.0;
        let mut count = 0;
        for p in 0..n {
            grid.for_each_neighbour(x, p, |q, d| {
                let dist = d.norm();
                let overlap = radii[p] + radii[q] - dist;
                if q > p && overlap > 0.0 && dist > 0.0 {
                    let push = d / dist * overlap;
                    f[p] -= push;
                    f[q] += push;
                    total += overlap;
                    count += 1;
                }
            });
        }
        (f, total / count.max(1) as f64, count)
    };
    // FIRE with its published defaults; the time step is in units where stiffness and mass are 1.
    let (dt_max, n_min, f_inc, f_dec, alpha0, f_alpha): (f64, usize, f64, f64, f64, f64) =
        (0.2, 5, 1.1, 0.5, 0.1, 0.99);
    let mut dt: f64 = 0.02;
    let mut alpha = alpha0;
    let mut since_negative = 0;
    let (mut f, mut mean_force, _) = forces(&x);
    let mut steps = 0;
    let mut ratio = f64::INFINITY;
    while steps < params.max_steps {
        let fmax = f.iter().map(|fi| fi.norm()).fold(0.0, f64::max);
        ratio = fmax / mean_force.max(f64::MIN_POSITIVE);
        if ratio < params.force_tolerance {
            break;
        }
        steps += 1;
        let power: f64 = f.iter().zip(&v).map(|(fi, vi)| fi.dot(vi)).sum();
        let vnorm = v.iter().map(|vi| vi.norm_squared()).sum::<f64>().sqrt();
        let fnorm = f.iter().map(|fi| fi.norm_squared()).sum::<f64>().sqrt();
        if power > 0.0 {
            for (vi, fi) in v.iter_mut().zip(&f) {
                *vi = *vi * (1.0 - alpha) + fi * (alpha * vnorm / fnorm.max(f64::MIN_POSITIVE));
            }
            since_negative += 1;
            if since_negative > n_min {
                dt = (dt * f_inc).min(dt_max);
                alpha *= f_alpha;
            }
        } else {
            since_negative = 0;
            dt *= f_dec;
            alpha = alpha0;
            v.iter_mut().for_each(|vi| *vi = Vector3::zeros());
        }
        // Semi-implicit Euler, as in the FIRE paper's MD integrator.
        for ((xi, vi), fi) in x.iter_mut().zip(v.iter_mut()).zip(&f) {
            *vi += fi * dt;
            *xi += *vi * dt;
        }
        (f, mean_force, _) = forces(&x);
    }
    // Wrap into the cell so the files hold coordinates in [0, L).
    for xi in &mut x {
        *xi = xi.map(|c| c.rem_euclid(length));
    }
    let mut assembly = assembly_from_positions(x, radii, length, 0.0)?;
    if planar {
        // z = 0 and every shift's z is 0 (the minimum image of 0 is 0): only the cell needs embedding.
        let side = nalgebra::Matrix2::identity() * length;
        assembly.cell = crate::io::assembly::planar_cell(&side);
        assembly.set_planar();
    }
    Ok((
        assembly,
        JammedReport {
            steps,
            max_force_ratio: ratio,
        },
    ))
}

/// Removes contacts in a random order until the non-rattler network's Z falls to `target_z`; returns the
/// thinned assembly (positions unchanged: removed pairs still overlap, so it is a network, not a packing).
pub fn thin(assembly: &Assembly, target_z: f64, seed: u64) -> Assembly {
    let mut order: Vec<usize> = (0..assembly.contacts.len()).collect();
    order.shuffle(&mut StdRng::seed_from_u64(seed));
    let z_after = |removed: usize| {
        let mut keep = vec![true; assembly.contacts.len()];
        for &c in &order[..removed] {
            keep[c] = false;
        }
        let mut a = assembly.clone();
        a.contacts = assembly
            .contacts
            .iter()
            .zip(&keep)
            .filter(|(_, k)| **k)
            .map(|(c, _)| c.clone())
            .collect();
        let net = Network::from_assembly(&a);
        (
            if net.is_empty() {
                0.0
            } else {
                net.coordination()
            },
            a,
        )
    };
    // Z falls roughly linearly with the number removed: bisect on it.
    let (mut lo, mut hi) = (0, assembly.contacts.len());
    while hi - lo > 1 {
        let mid = (lo + hi) / 2;
        if z_after(mid).0 >= target_z {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    z_after(lo).1
}

/// The provenance details of a lattice fixture (`lattice_details` and `jammed_details` are what
/// `set_provenance` records under `details`).
pub fn lattice_details(
    kind: Lattice,
    cells: usize,
    perturb: f64,
    inflate: f64,
    seed: u64,
) -> Value {
    json!({"lattice": format!("{kind:?}"), "cells": cells, "radius": 1.0,
           "perturb": perturb, "inflate": inflate, "seed": seed})
}

/// The provenance details of a jammed packing: its parameters, the FIRE outcome, the coordination
/// before thinning and the thinning target.
pub fn jammed_details(
    params: &JammedParams,
    report: &JammedReport,
    z_before_thinning: f64,
    thinned_to_z: Option<f64>,
) -> Value {
    let method = match params.sizes {
        Sizes::Bidisperse => {
            "FIRE minimisation of harmonic soft spheres, radii 1.025/0.975".to_string()
        }
        Sizes::PowerLaw { ratio, exponent } => format!(
            "FIRE minimisation of harmonic soft spheres, radii from r to {ratio} r, number density in ln R ∝ R^-{exponent}, number mean 1"
        ),
    };
    json!({"method": method,
           "particles": params.particles, "solid_fraction": params.solid_fraction, "seed": params.seed,
           "steps": report.steps, "max_force_over_mean_overlap": report.max_force_ratio,
           "z_before_thinning": z_before_thinning, "thinned_to_z": thinned_to_z})
}

/// Records how a fixture was made in its `meta.json`.
pub fn set_provenance(assembly: &mut Assembly, command: &str, details: Value) {
    assembly.meta.insert(
        "provenance".into(),
        json!({
            "generator": format!("lafield {}", env!("CARGO_PKG_VERSION")),
            "command": command,
            "details": details,
        }),
    );
}

/// Why a synthetic assembly could not be made.
#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    #[error(
        "a periodic cube of side {length} is too small for contacts of reach {reach}: it must exceed twice the reach (use more lattice cells)"
    )]
    CellTooSmall { length: f64, reach: f64 },
    #[error("{0}")]
    BadParameter(String),
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lattices_have_their_coordination() {
        let sc = lattice(Lattice::SimpleCubic, 3, 1.0).unwrap();
        assert_eq!(sc.particles.len(), 27);
        assert_eq!(sc.contacts.len(), 27 * 3);
        let fcc = lattice(Lattice::FaceCentredCubic, 2, 1.0).unwrap();
        assert_eq!(fcc.particles.len(), 32);
        assert_eq!(fcc.contacts.len(), 32 * 6);
        for c in &fcc.contacts {
            assert!((fcc.branch(c).norm() - 2.0).abs() < 1e-12);
        }
    }

    #[test]
    fn planar_lattices_touch_with_their_coordination() {
        for (kind, z) in [
            (PlanarLattice::Square, 4.0),
            (PlanarLattice::Hexagonal, 6.0),
        ] {
            let a = planar_lattice(kind, 3, 0.5).unwrap();
            assert_eq!(a.dimension(), crate::io::assembly::Dimension::Two);
            let net = Network::from_assembly(&a);
            assert_eq!(net.len(), 9);
            assert!((net.coordination() - z).abs() < 1e-15);
            for c in &a.contacts {
                let l = a.branch(c);
                assert!(
                    (l.norm() - 1.0).abs() < 1e-14 && l.z == 0.0,
                    "{kind:?}: {l:?}"
                );
            }
        }
        assert!(planar_lattice(PlanarLattice::Square, 1, 1.0).is_err());
    }

    #[test]
    fn jammed_packing_is_load_bearing() {
        let (a, report) = jammed(&JammedParams {
            particles: 128,
            sizes: Sizes::Bidisperse,
            solid_fraction: 0.66,
            seed: 3,
            force_tolerance: 1e-6,
            max_steps: 200_000,
        })
        .unwrap();
        assert!(report.max_force_ratio < 1e-6, "{report:?}");
        let net = Network::from_assembly(&a);
        assert!(net.len() > 100);
        // Frictionless jammed spheres are at least isostatic (Z ≥ 6) once rattlers are out.
        assert!(net.coordination() >= 6.0, "Z = {}", net.coordination());
    }

    #[test]
    fn jammed_disks_are_planar_and_load_bearing() {
        let (a, report) = jammed_planar(&JammedParams {
            particles: 200,
            sizes: Sizes::PowerLaw {
                ratio: 1.4,
                exponent: 0.0,
            },
            solid_fraction: 0.87,
            seed: 5,
            force_tolerance: 1e-6,
            max_steps: 200_000,
        })
        .unwrap();
        assert!(report.max_force_ratio < 1e-6, "{report:?}");
        assert_eq!(a.dimension(), Dimension::Two);
        assert!(a.particles.iter().all(|p| p.position.z == 0.0));
        assert!(a.contacts.iter().all(|c| c.shift[2] == 0));
        let net = Network::from_assembly(&a);
        assert!(net.len() > 150);
        // Frictionless jammed disks are at least isostatic (Z ≥ 4 in 2D) once rattlers are out.
        assert!(net.coordination() >= 4.0, "Z = {}", net.coordination());
        let phi = net.solid_fraction() * net.volume
            + (0..a.particles.len())
                .filter(|i| !net.members.contains(i))
                .map(|i| std::f64::consts::PI * a.particles[i].radius.powi(2))
                .sum::<f64>();
        assert!((phi / a.volume() - 0.87).abs() < 1e-12);
    }

    #[test]
    fn log_uniform_radii_have_the_stated_ratio_and_mean() {
        let r = Sizes::PowerLaw {
            ratio: 10.0,
            exponent: 0.0,
        }
        .radii(1000, 4);
        let (lo, hi) = r
            .iter()
            .fold((f64::MAX, 0.0_f64), |(a, b), &x| (a.min(x), b.max(x)));
        assert!((hi / lo - 10.0).abs() < 1e-12);
        assert!((r.iter().sum::<f64>() / 1000.0 - 1.0).abs() < 1e-12);
        // Half the radii lie below the geometric midpoint √10 · r_min (ln R uniform), within sampling noise.
        let below = r.iter().filter(|&&x| x < lo * 10f64.sqrt()).count();
        assert!((400..600).contains(&below), "{below}");
    }
}
