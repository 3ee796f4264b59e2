//! The particle graph through METIS: a nested-dissection order for the direct solve's factor, and a
//! partition into parts of about equal size for the two-level preconditioner's aggregates. Both take
//! the graph as its edge list (either direction, repeats and self-loops allowed).

/// Serialises the calls into METIS: it reseeds one process-wide random generator at every call, so two
/// calls at once (rayon jobs, concurrent tests, Python threads) would share its stream and give orders
/// and partitions that differ run to run.
static METIS_LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// The graph in METIS's 32-bit compressed rows (`xadj`, `adjncy`): symmetric, no self-loops, no
/// repeats; `None` when it is too large for 32-bit indices.
fn compressed_rows(n: usize, pairs: &[(usize, usize)]) -> Option<(Vec<i32>, Vec<i32>)> {
    let mut edges: Vec<(usize, usize)> = pairs
        .iter()
        .filter(|(p, q)| p != q)
        .flat_map(|&(p, q)| [(p, q), (q, p)])
        .collect();
    edges.sort_unstable();
    edges.dedup();
    i32::try_from(edges.len()).ok()?;
    i32::try_from(n).ok()?;
    let mut xadj = vec![0i32; n + 1];
    for &(p, _) in &edges {
        xadj[p + 1] += 1;
    }
    for i in 0..n {
        xadj[i + 1] += xadj[i];
    }
    let adjncy = edges.iter().map(|&(_, q)| q as i32).collect();
    Some((xadj, adjncy))
}

/// The particles in nested-dissection order (`order[k]` is eliminated k-th) by METIS `NodeND`; `None`
/// when METIS fails or the graph is too large for its 32-bit indices (then faer's AMD orders the
/// factor).
pub fn nested_dissection(n: usize, pairs: &[(usize, usize)]) -> Option<Vec<usize>> {
    let (mut xadj, mut adjncy) = compressed_rows(n, pairs)?;
    if n < 2 || adjncy.is_empty() {
        return Some((0..n).collect());
    }
    let mut nvtxs = n as i32;
    let mut options = [0i32; metis_sys::METIS_NOPTIONS as usize];
    let (mut perm, mut iperm) = (vec![0i32; n], vec![0i32; n]);
    let _only_one = METIS_LOCK
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner());
    // SAFETY: xadj/adjncy are a valid CSR graph of nvtxs vertices (symmetric, no self-loops), options
    // holds METIS_NOPTIONS entries and perm/iperm nvtxs each; METIS only reads the graph and writes
    // the two permutations.
    let status = unsafe {
        metis_sys::METIS_SetDefaultOptions(options.as_mut_ptr());
        metis_sys::METIS_NodeND(
            &mut nvtxs,
            xadj.as_mut_ptr(),
            adjncy.as_mut_ptr(),
            std::ptr::null_mut(),
            options.as_mut_ptr(),
            perm.as_mut_ptr(),
            iperm.as_mut_ptr(),
        )
    };
    if status != metis_sys::rstatus_et_METIS_OK {
        return None;
    }
    // `perm[k]` is the vertex put k-th (METIS's manual has it the other way round; measured: the other
    // reading more than quadruples the fill of the 1,859-particle fixture); a checked permutation, or
    // nothing.
    let order: Vec<usize> = perm.iter().map(|&v| v as usize).collect();
    is_permutation(&order).then_some(order)
}

/// The part (`0..parts`) of each vertex in a k-way partition of about equal sizes and few cut edges, by
/// METIS `PartGraphKway`; `None` when METIS fails or the graph is too large for 32-bit indices. A part
/// may come out empty or disconnected: callers that need connected parts split them.
pub fn partition(n: usize, pairs: &[(usize, usize)], parts: usize) -> Option<Vec<usize>> {
    if parts <= 1 || n <= parts {
        return Some(if parts <= 1 {
            vec![0; n]
        } else {
            (0..n).collect()
        });
    }
    let (mut xadj, mut adjncy) = compressed_rows(n, pairs)?;
    let mut nvtxs = n as i32;
    let mut ncon = 1i32;
    let mut nparts = i32::try_from(parts).ok()?;
    let mut edgecut = 0i32;
    let mut options = [0i32; metis_sys::METIS_NOPTIONS as usize];
    let mut part = vec![0i32; n];
    let _only_one = METIS_LOCK
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner());
    // SAFETY: as in `nested_dissection`; the weights, target fractions and imbalance are left to
    // METIS's defaults (null), `part` holds nvtxs entries and `edgecut` one.
    let status = unsafe {
        metis_sys::METIS_SetDefaultOptions(options.as_mut_ptr());
        metis_sys::METIS_PartGraphKway(
            &mut nvtxs,
            &mut ncon,
            xadj.as_mut_ptr(),
            adjncy.as_mut_ptr(),
            std::ptr::null_mut(),
            std::ptr::null_mut(),
            std::ptr::null_mut(),
            &mut nparts,
            std::ptr::null_mut(),
            std::ptr::null_mut(),
            options.as_mut_ptr(),
            &mut edgecut,
            part.as_mut_ptr(),
        )
    };
    if status != metis_sys::rstatus_et_METIS_OK || part.iter().any(|&a| a < 0 || a >= nparts) {
        return None;
    }
    Some(part.iter().map(|&a| a as usize).collect())
}

/// Whether `order` holds each of `0..order.len()` once.
pub fn is_permutation(order: &[usize]) -> bool {
    let mut seen = vec![false; order.len()];
    order
        .iter()
        .all(|&v| v < seen.len() && !std::mem::replace(&mut seen[v], true))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn is_permutation_finds_repeats_and_gaps() {
        assert!(is_permutation(&[2, 0, 1]));
        assert!(is_permutation(&[]));
        assert!(!is_permutation(&[0, 0, 2]));
        assert!(!is_permutation(&[0, 3, 1]));
        // Isolated vertices (no edges) keep their place; a graph with a repeated edge and a self-loop
        // is ordered whole.
        assert_eq!(nested_dissection(3, &[]), Some(vec![0, 1, 2]));
        let order = nested_dissection(4, &[(0, 1), (1, 2), (2, 0), (1, 1)]).expect("ordered");
        assert!(is_permutation(&order) && order.len() == 4, "{order:?}");
    }

    /// Two 4-cycles joined by one edge split into the two cycles: the partition with the fewest cut
    /// edges among equal halves.
    #[test]
    fn partition_cuts_the_fewest_edges() {
        let mut pairs = vec![
            (0, 1),
            (1, 2),
            (2, 3),
            (3, 0),
            (4, 5),
            (5, 6),
            (6, 7),
            (7, 4),
        ];
        pairs.push((3, 4));
        pairs.push((4, 3));
        let part = partition(8, &pairs, 2).expect("partitioned");
        assert!(part[..4].iter().all(|&a| a == part[0]), "{part:?}");
        assert!(part[4..].iter().all(|&a| a == part[4]), "{part:?}");
        assert_ne!(part[0], part[4]);
        assert_eq!(partition(3, &pairs[..1], 1), Some(vec![0, 0, 0]));
        assert_eq!(partition(2, &pairs[..1], 5), Some(vec![0, 1]));
    }
}
