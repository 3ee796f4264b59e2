//! Synthetic assemblies for fixtures and tests: perfect and perturbed lattices, and random jammed packings
//! of soft frictionless spheres (FIRE energy minimisation), optionally thinned to a lower coordination.
//!
//! These stand in for DEM packings where a test needs a network of known structure; the DEM drivers make
//! the paper's frictional packings.

use nalgebra::{Matrix3, Vector3};
use rand::rngs::StdRng;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rayon::prelude::*;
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

/// Verlet list of the FIRE force evaluation: every pair closer than `R_p + R_q + skin` when it was built,
/// rebuilt once some particle has moved more than half the skin since (so no pair that overlaps now can
/// be missing: each of its two particles moved at most skin/2).
///
/// The forces are gathered per particle, in parallel, each over its own neighbours in the order in which
/// the former single-threaded loop scattered them (the lower-numbered neighbours ascending, then the
/// higher-numbered ones in the order of a 27-bin stencil over the current positions): the rounding of
/// every sum, hence the trajectory, is independent of the thread count and equal to that loop's.
struct PairList {
    /// The particle held in each slot (positions, radii and forces are stored by slot).
    order: Vec<usize>,
    /// The slot of each particle.
    slot_of: Vec<usize>,
    radii: Vec<f64>,
    length: f64,
    rmax: f64,
    skin: f64,
    /// Bins per side of the ordering stencil (the former loop's grid: reach `2.05 R_max`, 1 if < 3).
    order_bins: usize,
    /// Neighbour slots of slot `i`, in ascending particle number: `neighbours[start[i]..start[i + 1]]`,
    /// those from `upper[i]` on numbered above `i`'s particle.
    start: Vec<usize>,
    upper: Vec<usize>,
    neighbours: Vec<u32>,
    /// Positions at the last build.
    anchor: Vec<Vector3<f64>>,
    /// One slot per higher-numbered neighbour: the overlaps of each particle's touching pairs, in order,
    /// for the sequential sum of the mean overlap.
    overlaps: Vec<f64>,
    touching: Vec<usize>,
    /// Builds so far (for the cost record).
    builds: usize,
}

impl PairList {
    fn new(radii: &[f64], length: f64, rmax: f64, order: Vec<usize>) -> Self {
        let reach = 2.0 * rmax * 1.025;
        let bins = (length / reach).floor() as usize;
        let mut slot_of = vec![0; order.len()];
        for (s, &i) in order.iter().enumerate() {
            slot_of[i] = s;
        }
        Self {
            order,
            slot_of,
            radii: radii.to_vec(),
            length,
            rmax,
            // A fifth of the largest radius: on the bidisperse packings of 2k–300k spheres the list is
            // rebuilt every 13–26 FIRE steps (measured: 156, 274 and 308 builds in 4,000 steps at 2k, 100k,
            // 300k).
            skin: 0.2 * rmax,
            order_bins: if bins < 3 { 1 } else { bins },
            start: Vec::new(),
            upper: Vec::new(),
            neighbours: Vec::new(),
            anchor: Vec::new(),
            overlaps: Vec::new(),
            touching: Vec::new(),
            builds: 0,
        }
    }

    fn build(&mut self, x: &[Vector3<f64>]) {
        let grid = CellGrid::new(x, self.length, 2.0 * self.rmax + self.skin);
        let (radii, order) = (&self.radii, &self.order);
        let skin = self.skin;
        let lists: Vec<Vec<u32>> = (0..x.len())
            .into_par_iter()
            .map(|p| {
                let mut near = Vec::new();
                grid.for_each_neighbour(x, p, |q, d| {
                    if d.norm() < radii[p] + radii[q] + skin {
                        near.push(q as u32);
                    }
                });
                near.sort_unstable_by_key(|&q| order[q as usize]);
                near
            })
            .collect();
        self.start.clear();
        self.upper.clear();
        self.neighbours.clear();
        self.start.push(0);
        for (p, near) in lists.iter().enumerate() {
            let above = near.partition_point(|&q| self.order[q as usize] < self.order[p]);
            self.upper.push(self.neighbours.len() + above);
            self.neighbours.extend_from_slice(near);
            self.start.push(self.neighbours.len());
        }
        self.anchor = x.to_vec();
        self.overlaps = vec![0.0; self.neighbours.len()];
        self.touching = vec![0; x.len()];
        self.builds += 1;
    }

    /// Writes the net overlap force of every particle into `f` and returns the mean overlap of the
    /// touching pairs; rebuilds the list first if it may be stale.
    fn forces(&mut self, x: &[Vector3<f64>], f: &mut [Vector3<f64>]) -> f64 {
        // Half the skin, less a relative 1e-9 so that a pair exactly at the list's edge is never lost
        // to the rounding of the displacement.
        let half_skin2 = (0.5 * (1.0 - 1e-9) * self.skin).powi(2);
        let stale = self.anchor.len() != x.len()
            || x.par_iter()
                .zip(&self.anchor)
                .any(|(xi, ai)| (xi - ai).norm_squared() > half_skin2);
        if stale {
            self.build(x);
        }
        let (length, b) = (self.length, self.order_bins);
        let home: Vec<[usize; 3]> = x
            .par_iter()
            .map(|xi| [xi.x, xi.y, xi.z].map(|c| CellGrid::coord(c, length, b)))
            .collect();
        // The overlap slots, cut into each particle's higher-numbered part.
        let mut slots: Vec<&mut [f64]> = Vec::with_capacity(x.len());
        let mut rest: &mut [f64] = &mut self.overlaps;
        let mut taken = 0;
        for p in 0..x.len() {
            let (_, tail) = rest.split_at_mut(self.upper[p] - taken);
            let (mine, tail) = tail.split_at_mut(self.start[p + 1] - self.upper[p]);
            slots.push(mine);
            rest = tail;
            taken = self.start[p + 1];
        }
        let (radii, start, upper, neighbours, order) = (
            &self.radii,
            &self.start,
            &self.upper,
            &self.neighbours,
            &self.order,
        );
        let stencil = |p: usize, q: usize| -> usize {
            if b == 1 {
                return 0;
            }
            let mut key = 0;
            for (there, here) in home[q].iter().zip(&home[p]) {
                let step = (there + b - here) % b;
                // −1 → 0, 0 → 1, +1 → 2, as the former loop visited the bins.
                let index = if step == 0 {
                    1
                } else if step == 1 {
                    2
                } else {
                    debug_assert_eq!(step, b - 1);
                    0
                };
                key = key * 3 + index;
            }
            key
        };
        f.par_iter_mut()
            .zip(slots.into_par_iter())
            .zip(self.touching.par_iter_mut())
            .enumerate()
            .for_each_init(Vec::new, |above, (p, ((fp, slot), touching))| {
                let image = |q: usize| {
                    let d = (x[q] - x[p]).map(|c| c - length * (c / length).round());
                    let dist = d.norm();
                    let overlap = radii[p] + radii[q] - dist;
                    (overlap > 0.0 && dist > 0.0).then(|| (d / dist * overlap, overlap))
                };
                let mut sum = Vector3::zeros();
                for &q in &neighbours[start[p]..upper[p]] {
                    if let Some((push, _)) = image(q as usize) {
                        sum -= push;
                    }
                }
                above.clear();
                for &q in &neighbours[upper[p]..start[p + 1]] {
                    let q = q as usize;
                    if let Some((push, overlap)) = image(q) {
                        above.push((stencil(p, q), order[q], push, overlap));
                    }
                }
                above.sort_unstable_by_key(|&(key, q, _, _)| (key, q));
                for (k, &(_, _, push, overlap)) in above.iter().enumerate() {
                    sum -= push;
                    slot[k] = overlap;
                }
                *touching = above.len();
                *fp = sum;
            });
        let mut total = 0.0;
        let mut count = 0;
        for &p in &self.slot_of {
            for &o in &self.overlaps[self.upper[p]..self.upper[p] + self.touching[p]] {
                total += o;
            }
            count += self.touching[p];
        }
        total / count.max(1) as f64
    }
}

/// The particles in the order of the bins (side ≥ `reach`) that hold them, ties by number: slot → particle.
fn spatial_order(x: &[Vector3<f64>], length: f64, reach: f64) -> Vec<usize> {
    let bins = ((length / reach).floor() as usize).max(1);
    let mut keyed: Vec<(usize, usize)> = x
        .iter()
        .enumerate()
        .map(|(i, xi)| (CellGrid::bin_of(xi, length, bins), i))
        .collect();
    keyed.sort_unstable();
    keyed.into_iter().map(|(_, i)| i).collect()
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
    /// How often the Verlet list was built (not part of the provenance: a cost figure).
    pub pair_list_builds: usize,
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
    let x: Vec<Vector3<f64>> = (0..n)
        .map(|_| {
            let (a, b) = (rng.random(), rng.random());
            // The 3D stream draws z third: 3D packings stay those of the same seed as before.
            let c = if planar { 0.0 } else { rng.random() };
            Vector3::new(a, b, c) * length
        })
        .collect();
    // The minimisation runs on the particles stored in the order of their starting bins, so that a
    // particle's neighbours lie near it in memory (at 100k particles in index order a particle-step cost
    // 2.9× that of 30k in this order); `order[s]` is the particle held in slot s. Every sum still runs in
    // particle order (PairList, and the reductions below), so the result is that of the index order.
    let order = spatial_order(&x, length, 2.0 * rmax);
    let mut slot_of = vec![0; n];
    for (s, &i) in order.iter().enumerate() {
        slot_of[i] = s;
    }
    let mut x: Vec<Vector3<f64>> = order.iter().map(|&i| x[i]).collect();
    let slot_radii: Vec<f64> = order.iter().map(|&i| radii[i]).collect();
    let mut v = vec![Vector3::zeros(); n];
    let mut pairs = PairList::new(&slot_radii, length, rmax, order.clone());
    // FIRE with its published defaults; the time step is in units where stiffness and mass are 1.
    let (dt_max, n_min, f_inc, f_dec, alpha0, f_alpha): (f64, usize, f64, f64, f64, f64) =
        (0.2, 5, 1.1, 0.5, 0.1, 0.99);
    let mut dt: f64 = 0.02;
    let mut alpha = alpha0;
    let mut since_negative = 0;
    let mut f = vec![Vector3::zeros(); n];
    let mut mean_force = pairs.forces(&x, &mut f);
    let mut steps = 0;
    let mut ratio = f64::INFINITY;
    while steps < params.max_steps {
        // One sequential pass for the four reductions, each summed in particle order as before the
        // parallel force evaluation (so the trajectory's rounding is unchanged).
        // The sums start from −0, as `Iterator::sum` does.
        let (mut fmax, mut power, mut v2, mut f2) = (0.0, -0.0, -0.0, -0.0);
        for &slot in &slot_of {
            let (fi, vi) = (&f[slot], &v[slot]);
            fmax = f64::max(fmax, fi.norm());
            power += fi.dot(vi);
            v2 += vi.norm_squared();
            f2 += fi.norm_squared();
        }
        ratio = fmax / mean_force.max(f64::MIN_POSITIVE);
        if ratio < params.force_tolerance {
            break;
        }
        steps += 1;
        let (vnorm, fnorm): (f64, f64) = (v2.sqrt(), f2.sqrt());
        if power > 0.0 {
            let mix = alpha * vnorm / fnorm.max(f64::MIN_POSITIVE);
            v.par_iter_mut()
                .zip(&f)
                .for_each(|(vi, fi)| *vi = *vi * (1.0 - alpha) + fi * mix);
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
        x.par_iter_mut()
            .zip(v.par_iter_mut())
            .zip(&f)
            .for_each(|((xi, vi), fi)| {
                *vi += fi * dt;
                *xi += *vi * dt;
            });
        mean_force = pairs.forces(&x, &mut f);
    }
    // Back to the particles' own order.
    let mut x = {
        let mut back = vec![Vector3::zeros(); n];
        for (s, &i) in order.iter().enumerate() {
            back[i] = x[s];
        }
        back
    };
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
            pair_list_builds: pairs.builds,
        },
    ))
}

/// A jammed packing (3D, or disks when `planar`), thinned to `thin_z` if given, with its provenance
/// details (`jammed_details`): what `synth --kind jammed|jammed-disks [--thin-z]` writes.
pub fn jammed_thinned(
    params: &JammedParams,
    planar: bool,
    thin_z: Option<f64>,
) -> Result<(Assembly, JammedReport, Value), SynthError> {
    let (mut a, report) = if planar {
        jammed_planar(params)?
    } else {
        jammed(params)?
    };
    let z_full = Network::from_assembly(&a).coordination();
    if let Some(z) = thin_z {
        check_thinning(z_full, z)?;
        a = thin(&a, z, params.seed);
    }
    let details = jammed_details(params, &report, z_full, thin_z);
    Ok((a, report, details))
}

/// Refuses a thinning target that is not a positive Z below the network's own `z_full`: thinning only
/// removes contacts, so such a target would give back the network unchanged under a thinned name.
pub fn check_thinning(z_full: f64, target_z: f64) -> Result<(), SynthError> {
    if target_z > 0.0 && target_z < z_full {
        Ok(())
    } else {
        Err(SynthError::BadParameter(format!(
            "the thinning target Z = {target_z} is not between 0 and the network's Z = {z_full:.4}: \
             thinning only removes contacts"
        )))
    }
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

/// The provenance details of an assembly thinned after it was made (`synth --kind thin`): the source's
/// own details (if it recorded any), its directory and coordination, and the thinning target and seed.
pub fn thinned_details(
    source: &Assembly,
    z_before_thinning: f64,
    target_z: f64,
    seed: u64,
    from: &std::path::Path,
) -> Value {
    let mut details = source
        .meta
        .get("provenance")
        .and_then(|p| p.get("details"))
        .and_then(Value::as_object)
        .cloned()
        .unwrap_or_default();
    details.insert("thinned_from".into(), json!(from.display().to_string()));
    details.insert("z_before_thinning".into(), json!(z_before_thinning));
    details.insert("thinned_to_z".into(), json!(target_z));
    details.insert("thinning_seed".into(), json!(seed));
    Value::Object(details)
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
    fn a_thinning_target_at_or_above_the_networks_z_is_refused() {
        assert!(check_thinning(6.44, 5.5).is_ok());
        for bad in [6.44, 9.0, 0.0, -1.0, f64::NAN] {
            let e = check_thinning(6.44, bad).unwrap_err().to_string();
            assert!(e.contains("6.4400"), "{e}");
        }
    }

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

    /// The single-threaded scatter over a fresh 27-bin grid that `PairList::forces` replaced, kept as the
    /// reference its rounding must equal.
    fn scattered_forces(
        x: &[Vector3<f64>],
        radii: &[f64],
        length: f64,
        rmax: f64,
    ) -> (Vec<Vector3<f64>>, f64) {
        let grid = CellGrid::new(x, length, 2.0 * rmax * 1.025);
        let mut f = vec![Vector3::zeros(); x.len()];
        let (mut total, mut count) = (0.0, 0);
        for p in 0..x.len() {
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
        (f, total / count.max(1) as f64)
    }

    #[test]
    fn pair_list_forces_equal_the_scatter_bit_for_bit() {
        // Dense random spheres (many overlaps), some outside the cell, moved by steps below and above half
        // the skin, so that both the kept and the rebuilt list are compared; 3 and 1 ordering bins.
        for (n, seed) in [(3000, 1), (40, 2)] {
            let radii = Sizes::PowerLaw {
                ratio: 2.0,
                exponent: 0.0,
            }
            .radii(n, seed);
            let rmax = radii.iter().copied().fold(0.0, f64::max);
            let solid: f64 = radii
                .iter()
                .map(|r| 4.0 / 3.0 * std::f64::consts::PI * r.powi(3))
                .sum();
            let length = (solid / 0.7).cbrt();
            let mut rng = StdRng::seed_from_u64(seed);
            let mut x: Vec<Vector3<f64>> = (0..n)
                .map(|_| Vector3::new(rng.random(), rng.random(), rng.random()) * length * 1.2)
                .collect();
            // Stored in a shuffled order of slots: the sums must still run in particle order.
            let mut order: Vec<usize> = (0..n).collect();
            order.shuffle(&mut rng);
            let slot_radii: Vec<f64> = order.iter().map(|&i| radii[i]).collect();
            let mut pairs = PairList::new(&slot_radii, length, rmax, order.clone());
            let mut f = vec![Vector3::zeros(); n];
            let mut builds = Vec::new();
            for step in 0..12 {
                let slots: Vec<Vector3<f64>> = order.iter().map(|&i| x[i]).collect();
                let mean = pairs.forces(&slots, &mut f);
                let (g, reference) = scattered_forces(&x, &radii, length, rmax);
                assert_eq!(mean.to_bits(), reference.to_bits(), "n {n}, step {step}");
                for (s, &i) in order.iter().enumerate() {
                    assert_eq!(
                        f[s].map(f64::to_bits),
                        g[i].map(f64::to_bits),
                        "n {n}, step {step}, particle {i}"
                    );
                }
                builds.push(pairs.builds);
                let amplitude = if step % 4 == 3 { 0.3 } else { 0.02 } * rmax;
                for xi in &mut x {
                    *xi += Vector3::new(rng.random(), rng.random(), rng.random())
                        .map(|u: f64| (2.0 * u - 1.0) * amplitude);
                }
            }
            // Small steps keep the list, the large ones force a rebuild.
            assert!(builds[0] == 1 && builds[1] == 1, "{builds:?}");
            assert!(builds[11] > 2, "{builds:?}");
        }
    }

    #[test]
    fn a_jammed_packing_does_not_depend_on_the_thread_count() {
        let params = JammedParams {
            particles: 1500,
            sizes: Sizes::Bidisperse,
            solid_fraction: 0.645,
            seed: 11,
            force_tolerance: 1e-3,
            max_steps: 600,
        };
        let run = |threads: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| jammed(&params).unwrap())
        };
        let (a, ra) = run(1);
        let (b, rb) = run(3);
        assert_eq!(ra.steps, rb.steps);
        assert_eq!(ra.max_force_ratio.to_bits(), rb.max_force_ratio.to_bits());
        assert_eq!(a.contacts, b.contacts);
        for (p, q) in a.particles.iter().zip(&b.particles) {
            assert_eq!(p.position.map(f64::to_bits), q.position.map(f64::to_bits));
        }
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
