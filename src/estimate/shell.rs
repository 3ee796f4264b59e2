//! Shells of particles around a centre on the unfolded periodic contact graph (Section 4).
//!
//! A node is a (particle, image shift) pair, so two images of one particle are two nodes: a shell never
//! depends on the cell size, and replicating the cell changes no shell at all.

use crate::model::network::Network;

/// A node of the unfolded graph: network particle and the integer image of the cell it sits in.
pub type Node = (usize, [i32; 3]);

/// The shell of order m around a centre: nodes at graph distance ≤ m, node 0 the centre.
#[derive(Clone, Debug, Default)]
pub struct Shell {
    pub nodes: Vec<Node>,
    /// Graph distance of each node from the centre; non-decreasing (breadth-first order).
    pub depth: Vec<usize>,
    /// Nodes `0..inner` have depth < m: their fluctuations are free. The rest are outer (prescribed zero).
    pub inner: usize,
    /// `(contact, node at the contact's p end, node at its q end)` for every contact touching an inner node.
    pub edges: Vec<(usize, usize, usize)>,
}

/// One end of a contact as seen from a particle: the particle at the other end, the contact, its image
/// shift, and whether this particle is the contact's p end.
#[derive(Clone, Copy, Debug)]
struct HalfEdge {
    other: u32,
    contact: u32,
    shift: [i32; 3],
    forward: bool,
}

/// The contact graph in a compact, contiguous form for shell building: each particle's half-edges side by
/// side (24 bytes each), so a breadth-first search reads a few cache lines per particle instead of one
/// `NetContact` per contact.
#[derive(Clone, Debug)]
pub struct ShellGraph {
    start: Vec<usize>,
    half_edges: Vec<HalfEdge>,
}

impl ShellGraph {
    /// The graph of a network's contacts, in the order of the network's incidence lists.
    pub fn new(network: &Network) -> Self {
        let n = network.len();
        let mut start = Vec::with_capacity(n + 1);
        start.push(0);
        let mut half_edges = Vec::with_capacity(2 * network.contacts.len());
        for i in 0..n {
            let mut previous = None;
            for &k in network.incident(i) {
                let c = &network.contacts[k];
                // A contact of a particle with its own image is listed twice at that particle, its p end
                // first: the unfolded graph joins (p, t) to (p, t + s) and to (p, t − s).
                let forward = c.p == i && previous != Some(k);
                previous = Some(k);
                half_edges.push(HalfEdge {
                    other: if forward { c.q } else { c.p } as u32,
                    contact: k as u32,
                    shift: c.shift,
                    forward,
                });
            }
            start.push(half_edges.len());
        }
        Self { start, half_edges }
    }

    /// Number of particles.
    pub fn len(&self) -> usize {
        self.start.len() - 1
    }

    /// True when the graph has no particle.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn half_edges(&self, a: usize) -> &[HalfEdge] {
        &self.half_edges[self.start[a]..self.start[a + 1]]
    }
}

/// Reusable scratch for building shells: an index from network particle to the shell nodes that are its
/// images, valid for the current shell only (by epoch), so a shell costs no hashing and no clearing of
/// per-particle memory. Its size is linear in the network (one entry per particle).
#[derive(Clone, Debug, Default)]
pub struct ShellBuilder {
    /// Shell whose nodes `first` currently indexes; entries of older shells are stale.
    epoch: Vec<u32>,
    /// First node of each particle in the current shell (valid where `epoch` matches).
    first: Vec<u32>,
    /// Next node that is an image of the same particle, or `u32::MAX` (usually the only image).
    next_image: Vec<u32>,
    current: u32,
}

fn add(a: [i32; 3], b: [i32; 3], sign: i32) -> [i32; 3] {
    [a[0] + sign * b[0], a[1] + sign * b[1], a[2] + sign * b[2]]
}

impl ShellBuilder {
    /// Scratch for shells of a network with `particles` particles.
    pub fn new(particles: usize) -> Self {
        Self {
            epoch: vec![0; particles],
            first: vec![0; particles],
            next_image: Vec::new(),
            current: 0,
        }
    }

    /// The node index of `(particle, image)` in the shell being built, if it is there.
    fn find(&self, nodes: &[Node], (p, image): Node) -> Option<usize> {
        if self.epoch[p] != self.current {
            return None;
        }
        let mut k = self.first[p];
        while k != u32::MAX {
            if nodes[k as usize].1 == image {
                return Some(k as usize);
            }
            k = self.next_image[k as usize];
        }
        None
    }

    /// Builds the shell of order `m ≥ 1` around network particle `centre` by breadth-first search, into
    /// `shell` (its vectors reused).
    pub fn build_into(&mut self, graph: &ShellGraph, centre: usize, m: usize, shell: &mut Shell) {
        self.current = self.current.wrapping_add(1);
        if self.current == 0 {
            // The epoch counter wrapped: every stale entry could look current, so clear them once.
            self.epoch.fill(0);
            self.current = 1;
        }
        let Shell {
            nodes,
            depth,
            inner,
            edges,
        } = shell;
        nodes.clear();
        depth.clear();
        edges.clear();
        self.next_image.clear();
        let push = |b: &mut Self, nodes: &mut Vec<Node>, node: Node| {
            let k = nodes.len() as u32;
            let p = node.0;
            let head = if b.epoch[p] == b.current {
                b.first[p]
            } else {
                u32::MAX
            };
            b.epoch[p] = b.current;
            b.first[p] = k;
            b.next_image.push(head);
            nodes.push(node);
        };
        push(self, nodes, (centre, [0, 0, 0]));
        depth.push(0);
        let mut head = 0;
        while head < nodes.len() {
            let i = head;
            let (a, image) = nodes[i];
            let d = depth[i];
            head += 1;
            if d == m {
                continue;
            }
            for h in graph.half_edges(a) {
                // Contact (p, q, s) joins (p, t) to (q, t + s) for every image t.
                let next = (
                    h.other as usize,
                    add(image, h.shift, if h.forward { 1 } else { -1 }),
                );
                let j = match self.find(nodes, next) {
                    Some(j) => j,
                    None => {
                        push(self, nodes, next);
                        depth.push(d + 1);
                        nodes.len() - 1
                    }
                };
                // Each contact instance once: an inner–inner one from its p end, an inner–outer one from
                // its inner end (outer nodes are never expanded).
                if h.forward {
                    edges.push((h.contact as usize, i, j));
                } else if depth[j] == m {
                    edges.push((h.contact as usize, j, i));
                }
            }
        }
        *inner = depth.iter().take_while(|&&d| d < m).count();
    }
}

impl Shell {
    /// Builds the shell of order `m ≥ 1` around network particle `centre` by breadth-first search.
    pub fn build(network: &Network, centre: usize, m: usize) -> Self {
        let mut shell = Self::default();
        ShellBuilder::new(network.len()).build_into(
            &ShellGraph::new(network),
            centre,
            m,
            &mut shell,
        );
        shell
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::assembly::{Assembly, Contact, ExtraColumns, Particle};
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

    #[test]
    fn a_contact_with_its_own_image_joins_both_neighbouring_images() {
        // One particle in a cubic cell touching its images along x, y, z: every contact is listed twice at
        // the particle, once from each end, so its first shell is the centre and its six images.
        let a = Assembly {
            particles: vec![Particle {
                id: 0,
                position: Vector3::zeros(),
                radius: 0.5,
            }],
            contacts: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
                .map(|shift| Contact { p: 0, q: 0, shift })
                .to_vec(),
            cell: Matrix3::identity(),
            meta: Default::default(),
            particle_extra: ExtraColumns::default(),
            contact_extra: ExtraColumns::default(),
        };
        let net = Network::from_assembly(&a);
        let s = Shell::build(&net, 0, 1);
        let mut images: Vec<[i32; 3]> = s.nodes.iter().map(|&(_, image)| image).collect();
        images.sort();
        assert_eq!(
            images,
            [
                [-1, 0, 0],
                [0, -1, 0],
                [0, 0, -1],
                [0, 0, 0],
                [0, 0, 1],
                [0, 1, 0],
                [1, 0, 0]
            ]
        );
        assert_eq!(s.edges.len(), 6);
    }
}
