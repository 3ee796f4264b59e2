//! The load-bearing contact network (rattlers removed) and the assembly's statistics (Section 5).

use nalgebra::{Matrix3, SymmetricEigen, Vector3};
use serde::Serialize;

use crate::io::assembly::{Assembly, Dimension};

/// Fewest contacts a particle needs to bear load in 3D; particles with fewer are rattlers.
pub const MIN_CONTACTS: usize = 3;

/// Fewest contacts a particle keeps in the network: 3 for spheres, 2 for disks (Kruyt et al. 2010; a
/// frictional disk with two contacts has 4 constraints on its 3 dofs).
pub fn min_contacts(dimension: Dimension) -> usize {
    match dimension {
        Dimension::Two => 2,
        Dimension::Three => MIN_CONTACTS,
    }
}

/// Coordination of a frictional isostatic network, the divisor of the redundancy index: 4 in 3D (6 dofs,
/// 3 force components per contact), 3 in 2D (3 dofs, 2 components).
pub fn isostatic_frictional(dimension: Dimension) -> f64 {
    match dimension {
        Dimension::Two => 3.0,
        Dimension::Three => 4.0,
    }
}

/// A contact of the network, between network particles `p` and `q` (indices into `Network`).
#[derive(Clone, Debug)]
pub struct NetContact {
    pub p: usize,
    pub q: usize,
    pub shift: [i32; 3],
    /// Branch vector `l = X_q + H·s − X_p` (Eq. 2).
    pub branch: Vector3<f64>,
}

/// The non-rattler particles and the contacts between them: the unknowns of every estimator.
#[derive(Clone, Debug)]
pub struct Network {
    /// Index in `Assembly::particles` of each network particle.
    pub members: Vec<usize>,
    pub ids: Vec<i64>,
    pub position: Vec<Vector3<f64>>,
    pub radius: Vec<f64>,
    pub contacts: Vec<NetContact>,
    pub cell: Matrix3<f64>,
    /// Cell volume, voids and rattlers included: the V of Eqs. 4 and 15 (in 2D the cell's area A).
    pub volume: f64,
    /// 2D networks are planar (z = 0, sz = 0) and their contacts carry in-plane forces only.
    pub dimension: Dimension,
    incidence_start: Vec<usize>,
    incidence: Vec<usize>,
}

/// Marks the rattlers: particles left with fewer than `min_contacts` (3, or 2 in 2D) after iterative
/// removal.
pub fn rattlers(assembly: &Assembly) -> Vec<bool> {
    let min = min_contacts(assembly.dimension());
    let n = assembly.particles.len();
    let mut degree = vec![0usize; n];
    let mut neighbours: Vec<Vec<usize>> = vec![Vec::new(); n];
    for c in &assembly.contacts {
        degree[c.p] += 1;
        degree[c.q] += 1;
        neighbours[c.p].push(c.q);
        neighbours[c.q].push(c.p);
    }
    let mut removed = vec![false; n];
    let mut stack: Vec<usize> = (0..n).filter(|&i| degree[i] < min).collect();
    while let Some(i) = stack.pop() {
        if removed[i] {
            continue;
        }
        removed[i] = true;
        // Removing a rattler takes its contacts away from its neighbours, which may make them rattlers too.
        for &j in &neighbours[i] {
            if !removed[j] {
                degree[j] -= 1;
                if degree[j] < min {
                    stack.push(j);
                }
            }
        }
    }
    removed
}

impl Network {
    /// The non-rattler network of an assembly.
    pub fn from_assembly(assembly: &Assembly) -> Self {
        let is_rattler = rattlers(assembly);
        let mut local = vec![usize::MAX; assembly.particles.len()];
        let members: Vec<usize> = (0..assembly.particles.len())
            .filter(|&i| !is_rattler[i])
            .collect();
        for (k, &i) in members.iter().enumerate() {
            local[i] = k;
        }
        let contacts = assembly
            .contacts
            .iter()
            .filter(|c| !is_rattler[c.p] && !is_rattler[c.q])
            .map(|c| NetContact {
                p: local[c.p],
                q: local[c.q],
                shift: c.shift,
                branch: assembly.branch(c),
            })
            .collect();
        let ps = &assembly.particles;
        Self::new(
            members.clone(),
            members.iter().map(|&i| ps[i].id).collect(),
            members.iter().map(|&i| ps[i].position).collect(),
            members.iter().map(|&i| ps[i].radius).collect(),
            contacts,
            assembly.cell,
            assembly.dimension(),
        )
    }

    fn new(
        members: Vec<usize>,
        ids: Vec<i64>,
        position: Vec<Vector3<f64>>,
        radius: Vec<f64>,
        contacts: Vec<NetContact>,
        cell: Matrix3<f64>,
        dimension: Dimension,
    ) -> Self {
        let n = members.len();
        let (count, incidence) = incidence_lists(n, contacts.iter().map(|c| (c.p, c.q)));
        Self {
            members,
            ids,
            position,
            radius,
            contacts,
            volume: crate::io::assembly::cell_measure(&cell, dimension),
            cell,
            dimension,
            incidence_start: count,
            incidence,
        }
    }

    /// Number of network particles.
    pub fn len(&self) -> usize {
        self.radius.len()
    }

    /// True when every particle was a rattler.
    pub fn is_empty(&self) -> bool {
        self.radius.is_empty()
    }

    /// Indices of the contacts touching particle `i`.
    pub fn incident(&self, i: usize) -> &[usize] {
        &self.incidence[self.incidence_start[i]..self.incidence_start[i + 1]]
    }

    /// Mean radius R̄ of the network particles: the length unit of the dimensionless moduli.
    pub fn mean_radius(&self) -> f64 {
        self.radius.iter().sum::<f64>() / self.len() as f64
    }

    /// Coordination number `Z = 2 Nc / Np` of the network.
    pub fn coordination(&self) -> f64 {
        2.0 * self.contacts.len() as f64 / self.len() as f64
    }

    /// Solid fraction of the network particles (overlaps not subtracted); area fraction in 2D.
    pub fn solid_fraction(&self) -> f64 {
        let size = |r: f64| particle_size(self.dimension, r);
        self.radius.iter().map(|r| size(*r)).sum::<f64>() / self.volume
    }

    /// The factor that makes a modulus dimensionless: `R̄/kn` in 3D; `1/kn` in 2D, where moduli and kn
    /// are both forces per length.
    pub fn dimensionless(&self, kn: f64) -> f64 {
        match self.dimension {
            Dimension::Two => 1.0 / kn,
            Dimension::Three => self.mean_radius() / kn,
        }
    }
}

/// A sphere's volume, or a disk's area.
fn particle_size(dimension: Dimension, r: f64) -> f64 {
    match dimension {
        Dimension::Two => std::f64::consts::PI * r * r,
        Dimension::Three => sphere_volume(r),
    }
}

/// Compressed incidence lists of `n` vertices and the edges `(p, q)`: `start[i]..start[i + 1]` indexes
/// the edges touching vertex i in `edges`.
pub fn incidence_lists(
    n: usize,
    ends: impl Iterator<Item = (usize, usize)> + Clone,
) -> (Vec<usize>, Vec<usize>) {
    let mut start = vec![0usize; n + 1];
    for (p, q) in ends.clone() {
        start[p + 1] += 1;
        start[q + 1] += 1;
    }
    for i in 0..n {
        start[i + 1] += start[i];
    }
    let mut fill = start.clone();
    let mut edges = vec![0usize; start[n]];
    for (k, (p, q)) in ends.enumerate() {
        for end in [p, q] {
            edges[fill[end]] = k;
            fill[end] += 1;
        }
    }
    (start, edges)
}

fn sphere_volume(r: f64) -> f64 {
    4.0 / 3.0 * std::f64::consts::PI * r * r * r
}

/// What `lafield-validate stats` reports of an assembly.
#[derive(Clone, Debug, Serialize)]
pub struct Statistics {
    /// Given only for 2D (3D outputs predate it).
    #[serde(skip_serializing_if = "Dimension::is_three")]
    pub dimension: Dimension,
    pub particles: usize,
    pub contacts: usize,
    pub rattlers: usize,
    /// Contacts between non-rattlers.
    pub network_contacts: usize,
    /// `Z = 2 Nc / Np` over the non-rattlers.
    pub z: f64,
    /// `2 Nc / N` over all particles and contacts, rattlers included.
    pub z_all: f64,
    /// Redundancy index `RI = Z / 4` (3D, frictional isostatic Z = 4), `Z / 3` in 2D.
    pub redundancy_index: f64,
    /// Solid fraction with every particle's volume.
    pub solid_fraction_all: f64,
    /// Solid fraction without the rattlers' volume.
    pub solid_fraction_network: f64,
    /// Radius moments ⟨R⟩, ⟨R²⟩, ⟨R³⟩ of the non-rattlers.
    pub mean_radius: f64,
    pub mean_radius2: f64,
    pub mean_radius3: f64,
    /// Radius ratio max/min over the non-rattlers.
    pub radius_ratio: f64,
    /// Mean overlap `(R_p + R_q − |l|) / R̄` over the network contacts.
    pub mean_overlap: f64,
    /// Fabric tensor `Φ = ⟨n ⊗ n⟩` over the network contacts (row-major; in 2D its third row and column
    /// are zero).
    pub fabric: [[f64; 3]; 3],
    /// Eigenvalues of Φ, ascending (1/3 each for an isotropic network; 0, 1/2, 1/2 in 2D).
    pub fabric_eigenvalues: [f64; 3],
    /// Second-order anisotropy `a = √(3/2 a:a)` with `a = (15/2) dev Φ` (0 when isotropic); in 2D the
    /// amplitude of `E(θ) = (1 + a cos 2(θ − θ₀))/2π`, `a = √(8 d:d)`, `d = Φ − ½ tr Φ I₂`.
    pub fabric_anisotropy: f64,
}

/// The statistics of an assembly (Section 5): counts, Z, solid fractions, radius moments and fabric.
pub fn statistics(assembly: &Assembly) -> Statistics {
    let network = Network::from_assembly(assembly);
    let dimension = network.dimension;
    let volume = assembly.volume();
    let all_solid: f64 = assembly
        .particles
        .iter()
        .map(|p| particle_size(dimension, p.radius))
        .sum();
    let np = network.len().max(1) as f64;
    let moment = |k: i32| network.radius.iter().map(|r| r.powi(k)).sum::<f64>() / np;
    let rmin = network.radius.iter().copied().fold(f64::INFINITY, f64::min);
    let rmax = network.radius.iter().copied().fold(0.0, f64::max);
    let mut fabric = Matrix3::zeros();
    let mut overlap = 0.0;
    for c in &network.contacts {
        let n = c.branch.normalize();
        fabric += n * n.transpose();
        overlap += network.radius[c.p] + network.radius[c.q] - c.branch.norm();
    }
    let nc = network.contacts.len().max(1) as f64;
    fabric /= nc;
    overlap /= nc * moment(1).max(f64::MIN_POSITIVE);
    let anisotropy = match dimension {
        Dimension::Three => {
            let a = (fabric - Matrix3::identity() * (fabric.trace() / 3.0)) * 7.5;
            (1.5 * a.dot(&a)).sqrt()
        }
        Dimension::Two => {
            let plane = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, 0.0));
            let d = fabric - plane * (fabric.trace() / 2.0);
            (8.0 * d.dot(&d)).sqrt()
        }
    };
    let mut eig: Vec<f64> = SymmetricEigen::new(fabric)
        .eigenvalues
        .iter()
        .copied()
        .collect();
    eig.sort_by(f64::total_cmp);
    let z = if network.is_empty() {
        0.0
    } else {
        network.coordination()
    };
    Statistics {
        dimension,
        particles: assembly.particles.len(),
        contacts: assembly.contacts.len(),
        rattlers: assembly.particles.len() - network.len(),
        network_contacts: network.contacts.len(),
        z,
        z_all: 2.0 * assembly.contacts.len() as f64 / assembly.particles.len() as f64,
        redundancy_index: z / isostatic_frictional(dimension),
        solid_fraction_all: all_solid / volume,
        solid_fraction_network: if network.is_empty() {
            0.0
        } else {
            network.solid_fraction()
        },
        mean_radius: moment(1),
        mean_radius2: moment(2),
        mean_radius3: moment(3),
        radius_ratio: rmax / rmin,
        mean_overlap: overlap,
        fabric: [0, 1, 2].map(|i| [0, 1, 2].map(|j| fabric[(i, j)])),
        fabric_eigenvalues: [eig[0], eig[1], eig[2]],
        fabric_anisotropy: anisotropy,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::assembly::{Contact, ExtraColumns, Particle};

    fn chain_assembly(n: usize, extra: &[(usize, usize)]) -> Assembly {
        let particles = (0..n)
            .map(|i| Particle {
                id: 10 * i as i64,
                position: Vector3::new(2.0 * i as f64, 0.0, 0.0),
                radius: 1.0,
            })
            .collect();
        let contacts = extra
            .iter()
            .map(|&(p, q)| Contact {
                p,
                q,
                shift: [0, 0, 0],
            })
            .collect();
        Assembly {
            particles,
            contacts,
            cell: Matrix3::identity() * 100.0,
            meta: Default::default(),
            particle_extra: ExtraColumns::default(),
            contact_extra: ExtraColumns::default(),
        }
    }

    #[test]
    fn rattler_removal_is_iterative() {
        // A tetrahedron (every vertex has 3 contacts) with a tail 0-4-5: 5 has 1 contact, so it goes; then 4
        // has 1 left and goes; the tetrahedron stays. Particle 0 keeps its 3 tetrahedron contacts.
        let edges = [
            (0, 1),
            (0, 2),
            (0, 3),
            (1, 2),
            (1, 3),
            (2, 3),
            (0, 4),
            (4, 5),
            (4, 1),
        ];
        let a = chain_assembly(6, &edges);
        let r = rattlers(&a);
        assert_eq!(r, vec![false, false, false, false, true, true]);
        let net = Network::from_assembly(&a);
        assert_eq!(net.len(), 4);
        assert_eq!(net.contacts.len(), 6);
        assert_eq!(net.ids, vec![0, 10, 20, 30]);
        assert!((net.coordination() - 3.0).abs() < 1e-15);
    }

    #[test]
    fn incidence_lists_every_contact_at_both_ends() {
        let edges = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)];
        let net = Network::from_assembly(&chain_assembly(4, &edges));
        for i in 0..4 {
            assert_eq!(net.incident(i).len(), 3);
            for &k in net.incident(i) {
                let c = &net.contacts[k];
                assert!(c.p == i || c.q == i);
            }
        }
    }
}
