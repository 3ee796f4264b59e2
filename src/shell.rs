//! Shells of particles around a centre on the unfolded periodic contact graph (Section 4).
//!
//! A node is a (particle, image shift) pair, so two images of one particle are two nodes: a shell never
//! depends on the cell size, and replicating the cell changes no shell at all.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

use crate::network::Network;

/// A node of the unfolded graph: network particle and the integer image of the cell it sits in.
pub type Node = (usize, [i32; 3]);

/// The shell of order m around a centre: nodes at graph distance ≤ m, node 0 the centre.
#[derive(Clone, Debug)]
pub struct Shell {
    pub nodes: Vec<Node>,
    /// Graph distance of each node from the centre; non-decreasing (breadth-first order).
    pub depth: Vec<usize>,
    /// Nodes `0..inner` have depth < m: their fluctuations are free. The rest are outer (prescribed zero).
    pub inner: usize,
    /// `(contact, node at the contact's p end, node at its q end)` for every contact touching an inner node.
    pub edges: Vec<(usize, usize, usize)>,
}

/// A multiply–xor hasher for small integer keys: shells hash a node per contact visited, and SipHash's
/// flood resistance buys nothing here. Node order comes from the breadth-first search, not the hash.
#[derive(Default)]
struct NodeHasher(u64);

impl Hasher for NodeHasher {
    fn finish(&self) -> u64 {
        self.0
    }

    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.write_u64(u64::from(b));
        }
    }

    fn write_u64(&mut self, v: u64) {
        self.0 = (self.0.rotate_left(5) ^ v).wrapping_mul(0x51_7c_c1_b7_27_22_0a_95);
    }

    fn write_usize(&mut self, v: usize) {
        self.write_u64(v as u64);
    }

    fn write_i32(&mut self, v: i32) {
        self.write_u64(v as u32 as u64);
    }
}

type NodeMap = HashMap<Node, usize, BuildHasherDefault<NodeHasher>>;

fn add(a: [i32; 3], b: [i32; 3], sign: i32) -> [i32; 3] {
    [a[0] + sign * b[0], a[1] + sign * b[1], a[2] + sign * b[2]]
}

impl Shell {
    /// Builds the shell of order `m ≥ 1` around network particle `centre` by breadth-first search.
    pub fn build(network: &Network, centre: usize, m: usize) -> Self {
        let mut index = NodeMap::default();
        let mut nodes = vec![(centre, [0, 0, 0])];
        let mut depth = vec![0];
        index.insert(nodes[0], 0);
        let mut head = 0;
        while head < nodes.len() {
            let (a, image) = nodes[head];
            let d = depth[head];
            head += 1;
            if d == m {
                continue;
            }
            for &c in network.incident(a) {
                let contact = &network.contacts[c];
                // Contact (p, q, s) joins (p, t) to (q, t + s) for every image t.
                let next = if contact.p == a {
                    (contact.q, add(image, contact.shift, 1))
                } else {
                    (contact.p, add(image, contact.shift, -1))
                };
                index.entry(next).or_insert_with(|| {
                    nodes.push(next);
                    depth.push(d + 1);
                    nodes.len() - 1
                });
            }
        }
        let inner = depth.iter().take_while(|&&d| d < m).count();
        let mut edges = Vec::new();
        for (i, &(a, image)) in nodes.iter().enumerate() {
            for &c in network.incident(a) {
                let contact = &network.contacts[c];
                // Enumerate each contact instance from its p end only, so it is counted once.
                if contact.p != a {
                    continue;
                }
                if let Some(&j) = index.get(&(contact.q, add(image, contact.shift, 1)))
                    && (i < inner || j < inner)
                {
                    edges.push((c, i, j));
                }
            }
        }
        Self {
            nodes,
            depth,
            inner,
            edges,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::assembly::{Assembly, Contact, ExtraColumns, Particle};
    use nalgebra::{Matrix3, Vector3};

    /// A periodic ring of `n` particles along x, each touching both neighbours and its second neighbours
    /// (so everyone has 4 contacts and no one is a rattler); the last contacts wrap through the cell.
    fn ring(n: usize) -> Network {
        let particles = (0..n)
            .map(|i| Particle {
                id: i as i64,
                position: Vector3::new(i as f64, 0.0, 0.0),
                radius: 1.0,
            })
            .collect();
        let mut contacts = Vec::new();
        for i in 0..n {
            for step in [1, 2] {
                let j = (i + step) % n;
                let sx = if i + step >= n { 1 } else { 0 };
                contacts.push(Contact {
                    p: i,
                    q: j,
                    shift: [sx, 0, 0],
                });
            }
        }
        let a = Assembly {
            particles,
            contacts,
            cell: Matrix3::from_diagonal(&Vector3::new(n as f64, 10.0, 10.0)),
            meta: Default::default(),
            particle_extra: ExtraColumns::default(),
            contact_extra: ExtraColumns::default(),
        };
        Network::from_assembly(&a)
    }

    #[test]
    fn shell_counts_on_an_unfolded_ring() {
        // On the unfolded line with ±1, ±2 steps, distance ≤ m covers offsets −2m..=2m.
        let net = ring(5);
        for m in 1..=4 {
            let s = Shell::build(&net, 0, m);
            assert_eq!(s.nodes.len(), 4 * m + 1, "m = {m}");
            assert_eq!(s.inner, 4 * (m - 1) + 1);
            // A 5-ring wraps at m ≥ 3: several images of one particle are distinct nodes.
            let images = s.nodes.iter().filter(|(p, _)| *p == 0).count();
            assert_eq!(images, 1 + 2 * ((2 * m) / 5));
        }
    }

    #[test]
    fn shell_does_not_depend_on_cell_size() {
        let (small, large) = (ring(5), ring(40));
        for m in 1..=4 {
            let a = Shell::build(&small, 0, m);
            let b = Shell::build(&large, 0, m);
            assert_eq!(a.nodes.len(), b.nodes.len());
            assert_eq!(a.inner, b.inner);
            assert_eq!(a.edges.len(), b.edges.len());
        }
    }

    #[test]
    fn edges_touch_an_inner_node_and_are_unique() {
        let net = ring(7);
        let s = Shell::build(&net, 3, 3);
        let mut seen = std::collections::HashSet::new();
        for &(c, i, j) in &s.edges {
            assert!(i < s.inner || j < s.inner);
            assert!(seen.insert((c, s.nodes[i].1)));
            assert_eq!(net.contacts[c].p, s.nodes[i].0);
            assert_eq!(net.contacts[c].q, s.nodes[j].0);
        }
        // Every inner node has all 4 of its contacts in the shell.
        for i in 0..s.inner {
            let degree = s
                .edges
                .iter()
                .filter(|&&(_, a, b)| a == i || b == i)
                .count();
            assert_eq!(degree, 4);
        }
    }
}
