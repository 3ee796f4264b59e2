//! The load-bearing contact network (rattlers removed) and the assembly's statistics (Section 5).

use nalgebra::{Matrix3, SymmetricEigen, Vector3};
use serde::Serialize;

use crate::io::assembly::Assembly;

/// Fewest contacts a particle needs to bear load in 3D; particles with fewer are rattlers.
pub const MIN_CONTACTS: usize = 3;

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
    /// Cell volume, voids and rattlers included: the V of Eqs. 4 and 15.
    pub volume: f64,
    incidence_start: Vec<usize>,
    incidence: Vec<usize>,
}

/// Marks the rattlers: particles left with fewer than 3 contacts after iterative removal.
pub fn rattlers(assembly: &Assembly) -> Vec<bool> {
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
    let mut stack: Vec<usize> = (0..n).filter(|&i| degree[i] < MIN_CONTACTS).collect();
    while let Some(i) = stack.pop() {
        if removed[i] {
            continue;
        }
        removed[i] = true;
        // Removing a rattler takes its contacts away from its neighbours, which may make them rattlers too.
        for &j in &neighbours[i] {
            if !removed[j] {
                degree[j] -= 1;
                if degree[j] < MIN_CONTACTS {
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
        )
    }

    fn new(
        members: Vec<usize>,
        ids: Vec<i64>,
        position: Vec<Vector3<f64>>,
        radius: Vec<f64>,
        contacts: Vec<NetContact>,
        cell: Matrix3<f64>,
    ) -> Self {
        let n = members.len();
        let (count, incidence) = incidence_lists(n, contacts.iter().map(|c| (c.p, c.q)));
        Self {
            members,
            ids,
            position,
            radius,
            contacts,
            volume: cell.determinant().abs(),
            cell,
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

    /// Solid fraction of the network particles (overlaps not subtracted).
    pub fn solid_fraction(&self) -> f64 {
        self.radius.iter().map(|r| sphere_volume(*r)).sum::<f64>() / self.volume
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
    pub particles: usize,
    pub contacts: usize,
    pub rattlers: usize,
    /// Contacts between non-rattlers.
    pub network_contacts: usize,
    /// `Z = 2 Nc / Np` over the non-rattlers.
    pub z: f64,
    /// `2 Nc / N` over all particles and contacts, rattlers included.
    pub z_all: f64,
    /// Redundancy index `RI = Z / 4` (3D, frictional isostatic Z = 4).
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
    /// Fabric tensor `Φ = ⟨n ⊗ n⟩` over the network contacts (row-major).
    pub fabric: [[f64; 3]; 3],
    /// Eigenvalues of Φ, ascending (1/3 each for an isotropic network).
    pub fabric_eigenvalues: [f64; 3],
    /// Second-order anisotropy `a = √(3/2 a:a)` with `a = (15/2) dev Φ` (0 when isotropic).
    pub fabric_anisotropy: f64,
}

/// The statistics of an assembly (Section 5): counts, Z, solid fractions, radius moments and fabric.
pub fn statistics(assembly: &Assembly) -> Statistics {
    let network = Network::from_assembly(assembly);
    let volume = assembly.volume();
    let all_solid: f64 = assembly
        .particles
        .iter()
        .map(|p| sphere_volume(p.radius))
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
    let dev = fabric - Matrix3::identity() * (fabric.trace() / 3.0);
    let a = dev * 7.5;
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
        particles: assembly.particles.len(),
        contacts: assembly.contacts.len(),
        rattlers: assembly.particles.len() - network.len(),
        network_contacts: network.contacts.len(),
        z,
        z_all: 2.0 * assembly.contacts.len() as f64 / assembly.particles.len() as f64,
        redundancy_index: z / 4.0,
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
        fabric_anisotropy: (1.5 * a.dot(&a)).sqrt(),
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
