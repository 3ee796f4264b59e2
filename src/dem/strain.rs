//! The probe strain an engine can take on a given reference state (`--strain auto`): the largest
//! amplitude that neither opens the smallest overlap nor closes the smallest gap between non-contacting
//! neighbours, times a safety factor, and the bounded retries when the contact set changes anyway.
//!
//! A strain path of amplitude e with a unit direction D (`|n·D n| ≤ 1` for every path `Paths` makes)
//! changes a pair's centre distance affinely by `e (n·D n) |l|`, at most `e |l|`. The smallest overlap
//! therefore opens at `e = min_c δ_c/|l_c|` and the smallest gap closes at `e = min g/|l|`. The particles'
//! fluctuations (non-affine, several times the affine motion in loose packings) and the engine's dynamic
//! ramp add to that, hence the safety factor and the retries.

use std::collections::HashSet;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::io::assembly::{Assembly, branch_vector};
use crate::io::import::geometric;

/// How `--strain auto` chooses the amplitude (part of the probe's cache key).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct AutoStrain {
    /// The chosen strain is `safety · min(δ/|l|, g/|l|)` (0.1: the fluctuations and the dynamic ramp
    /// stay an order of magnitude below the margin; the loose packing needed no more).
    pub safety: f64,
    /// Never above this (the previous fixed default 1e-6, whose central differences are linear to
    /// ~1e-9 relative on the fixtures): a larger strain buys nothing but nonlinearity.
    pub cap: f64,
    /// Retries, each with a ten times smaller strain, after a contact-set change.
    pub retries: u32,
}

impl Default for AutoStrain {
    fn default() -> Self {
        Self {
            safety: 0.1,
            cap: 1e-6,
            retries: 3,
        }
    }
}

/// The amplitude a probe is asked for: `auto` (chosen on the engine's reference by [`AutoStrain`]) or a
/// fixed strain (`--strain auto|E`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum StrainSpec {
    /// The engine chooses (the default).
    Auto,
    /// This amplitude, whatever the margins (a contact-set change is then refused, not retried).
    Fixed(f64),
}

impl std::str::FromStr for StrainSpec {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if s == "auto" {
            return Ok(Self::Auto);
        }
        s.parse()
            .map(Self::Fixed)
            .map_err(|_| format!("`{s}`: expected a number or `auto`"))
    }
}

/// Below this the positions' rounding (1e-16 of the cell) swamps the probe's displacements: refuse.
pub const MIN_STRAIN: f64 = 1e-12;

/// The smallest relative overlap and gap of a reference state.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Margins {
    /// `min_c δ_c/|l_c|` over the listed contacts, and that contact's particle ids.
    pub overlap: Option<(f64, [i64; 2])>,
    /// `min g/|l|` over pairs of particles not in contact whose gap is below `search` · R̄, and their ids.
    pub gap: Option<(f64, [i64; 2])>,
    /// The gap search radius in units of R̄: a gap beyond it bounds nothing below `search/2`.
    pub search: f64,
}

/// The choice made for one probe, written to its JSON.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct StrainChoice {
    pub rule: AutoStrain,
    pub margins: Margins,
    /// Which margins bind this engine's probe (e.g. YADE has no collider: gaps never close a contact).
    pub applies: Vec<String>,
    /// The first strain tried.
    pub chosen: f64,
    /// The strain of the result (smaller than `chosen` after retries).
    pub used: f64,
    /// Why each retry was made.
    pub retried: Vec<String>,
}

/// Which margins an engine's probe must respect.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Binding {
    /// Contacts detected from the geometry (LIGGGHTS): an opened overlap or a closed gap changes the set.
    OverlapAndGap,
    /// A fixed list of contacts that carries tension (YADE prestressed): an opened overlap puts a contact
    /// in tension, which a real contact could not carry; no collider, so gaps do not matter.
    Overlap,
    /// A frozen, force-free, unbreakable network (YADE frozen): nothing can change, the cap applies.
    Nothing,
}

/// The margins of an assembly's reference state (its own positions, radii and listed contacts).
pub fn margins(a: &Assembly) -> Margins {
    let mut overlap: Option<(f64, [i64; 2])> = None;
    let mut listed = HashSet::new();
    for c in &a.contacts {
        let (p, q) = (&a.particles[c.p], &a.particles[c.q]);
        let l = a.branch(c);
        let r = l.norm();
        let ratio = (p.radius + q.radius - r) / r;
        if overlap.is_none_or(|(m, _)| ratio < m) {
            overlap = Some((ratio, [p.id, q.id]));
        }
        listed.insert(key(c.p, c.q, c.shift));
    }
    let search = 0.5;
    let gap = min_gap(a, search, &listed);
    Margins {
        overlap,
        gap,
        search,
    }
}

fn key(p: usize, q: usize, s: [i32; 3]) -> (usize, usize, [i32; 3]) {
    if p <= q {
        (p, q, s)
    } else {
        (q, p, s.map(|x| -x))
    }
}

/// The smallest `g/|l|` over unlisted pairs with gap `g < search · R̄`, from the contact search of the
/// importers (`io::import::geometric`, a cell list on the fractional coordinates) widened by that gap.
/// Ties go to the first pair in index order, so the pair named does not depend on the search order.
fn min_gap(
    a: &Assembly,
    search: f64,
    listed: &HashSet<(usize, usize, [i32; 3])>,
) -> Option<(f64, [i64; 2])> {
    let n = a.particles.len();
    // A singular cell has no neighbours to speak of (the reader refuses one; a hand-made one is skipped).
    if n == 0 || a.cell.try_inverse().is_none() {
        return None;
    }
    let rbar = a.particles.iter().map(|p| p.radius).sum::<f64>() / n as f64;
    let width = search * rbar;
    let position: Vec<Vector3<f64>> = a.particles.iter().map(|p| p.position).collect();
    let radius: Vec<f64> = a.particles.iter().map(|p| p.radius).collect();
    let pairs =
        geometric::overlapping_pairs_within(&position, &radius, &a.cell, width, |_, _, _, _| 0.0);
    let between = pairs
        .into_iter()
        .filter(|c| c.gap < width && !listed.contains(&key(c.p, c.q, c.shift)))
        .map(|c| (c.p, c.q, c.shift));
    // The search leaves out a particle and its own image (no contact of the model); a gap to it still
    // closes under strain, in a cell less than 2R + search·R̄ wide.
    let own_images = (0..n).flat_map(|i| {
        let (position, radius) = (&position, &radius);
        (0..27)
            .map(|t| [t % 3 - 1, (t / 3) % 3 - 1, t / 9 - 1])
            .filter(|s| *s != [0, 0, 0])
            .filter(move |&s| {
                branch_vector(&position[i], &position[i], &a.cell, s).norm() - 2.0 * radius[i]
                    < width
            })
            .map(move |s| (i, i, s))
    });
    between
        .chain(own_images)
        .map(|(p, q, s)| {
            let r = branch_vector(&position[p], &position[q], &a.cell, s).norm();
            let g = r - radius[p] - radius[q];
            (g.max(0.0) / r, (p, q))
        })
        .min_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)))
        .map(|(ratio, (p, q))| (ratio, [a.particles[p].id, a.particles[q].id]))
}

/// The first strain to try under `rule` for an engine whose probe is bound by `binding`.
pub fn choose(rule: &AutoStrain, m: &Margins, binding: Binding) -> Result<StrainChoice, String> {
    let mut applies = Vec::new();
    let mut bound = f64::INFINITY;
    if binding != Binding::Nothing
        && let Some((o, ids)) = m.overlap
    {
        if o <= 0.0 {
            return Err(format!(
                "contact {}-{} of the reference state does not overlap (δ/|l| = {o:e}): no strain keeps it closed",
                ids[0], ids[1]
            ));
        }
        bound = bound.min(o);
        applies.push(format!(
            "smallest overlap δ/|l| = {o:e} (contact {}-{})",
            ids[0], ids[1]
        ));
    }
    if binding == Binding::OverlapAndGap {
        match m.gap {
            Some((g, ids)) => {
                bound = bound.min(g);
                applies.push(format!(
                    "smallest gap g/|l| = {g:e} (particles {} and {}, not in contact)",
                    ids[0], ids[1]
                ));
            }
            None => applies.push(format!(
                "no gap below {} R̄ between non-contacting neighbours",
                m.search
            )),
        }
    }
    let chosen = (rule.safety * bound).min(rule.cap);
    // NaN (no margin at all) is refused too.
    if chosen.is_nan() || chosen < MIN_STRAIN {
        return Err(format!(
            "the largest safe strain is {chosen:e} ({}), below {MIN_STRAIN:e}, where rounding of the positions swamps the probe",
            applies.join("; ")
        ));
    }
    Ok(StrainChoice {
        rule: *rule,
        margins: m.clone(),
        applies,
        chosen,
        used: chosen,
        retried: Vec::new(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::assembly::{Contact, ExtraColumns, Particle};
    use nalgebra::Matrix3;

    /// Three unit spheres in a row in a 10-wide cubic cell: 0–1 overlap by 0.02, 1–2 apart by a gap of
    /// 0.03; 2 and 0 are 4 − 2 = 2 apart through the boundary (gap 2, beyond the search radius).
    fn row() -> Assembly {
        let p = |id, x: f64| Particle {
            id,
            position: Vector3::new(x, 5.0, 5.0),
            radius: 1.0,
        };
        Assembly {
            particles: vec![p(10, 1.0), p(11, 2.98), p(12, 5.01)],
            contacts: vec![Contact {
                p: 0,
                q: 1,
                shift: [0, 0, 0],
            }],
            cell: Matrix3::identity() * 10.0,
            meta: Default::default(),
            particle_extra: ExtraColumns::default(),
            contact_extra: ExtraColumns::default(),
        }
    }

    #[test]
    fn margins_of_a_row_are_its_overlap_and_gap() {
        let m = margins(&row());
        let (o, ids) = m.overlap.unwrap();
        assert!((o - 0.02 / 1.98).abs() < 1e-14, "{o}");
        assert_eq!(ids, [10, 11]);
        let (g, ids) = m.gap.unwrap();
        // 1–2: |l| = 2.03, g = 0.03.
        assert!((g - 0.03 / 2.03).abs() < 1e-12, "{g}");
        assert_eq!(ids, [11, 12]);
    }

    /// The gap across the periodic boundary is found too (2 and 0 through the +x face).
    #[test]
    fn gap_across_the_boundary() {
        let mut a = row();
        a.particles[2].position.x = 8.995; // 0 at 1.0 + 10: |l| = 2.005, g = 0.005
        let m = margins(&a);
        let (g, ids) = m.gap.unwrap();
        assert!((g - 0.005 / 2.005).abs() < 1e-12, "{g}");
        assert_eq!(ids, [10, 12]);
    }

    #[test]
    fn choice_respects_the_binding_margins_and_the_cap() {
        let m = margins(&row());
        let rule = AutoStrain {
            cap: 1.0,
            ..Default::default()
        };
        let both = choose(&rule, &m, Binding::OverlapAndGap).unwrap();
        assert!((both.chosen - 0.1 * 0.02 / 1.98).abs() < 1e-15);
        let yade_pre = choose(&rule, &m, Binding::Overlap).unwrap();
        assert!((yade_pre.chosen - 0.1 * 0.02 / 1.98).abs() < 1e-15);
        let frozen = choose(&AutoStrain::default(), &m, Binding::Nothing).unwrap();
        assert_eq!(frozen.chosen, 1e-6);
        // A tiny gap binds when gaps matter.
        let mut a = row();
        a.particles[2].position.x = 4.98 + 1e-6;
        let m = margins(&a);
        let c = choose(&rule, &m, Binding::OverlapAndGap).unwrap();
        // The gap 1e-6 is a difference of coordinates ~5: rounding leaves ~1e-10 of it.
        let want = 0.1 * 1e-6 / (2.0 + 1e-6);
        assert!((c.chosen - want).abs() < 1e-8 * want, "{}", c.chosen);
        assert!(choose(&rule, &m, Binding::Overlap).unwrap().chosen > 1e-4);
    }

    #[test]
    fn a_touching_unlisted_pair_is_refused() {
        let mut a = row();
        a.particles[2].position.x = 4.97; // overlaps 1 but is not listed
        let m = margins(&a);
        assert_eq!(m.gap.unwrap().0, 0.0);
        assert!(choose(&AutoStrain::default(), &m, Binding::OverlapAndGap).is_err());
    }

    /// Every unlisted pair and image within `search · R̄`, the smallest first in index order: the
    /// all-pairs definition `min_gap` must reproduce with its cell list.
    fn all_pairs_min_gap(a: &Assembly, search: f64) -> Option<(f64, [i64; 2])> {
        let listed: HashSet<_> = a.contacts.iter().map(|c| key(c.p, c.q, c.shift)).collect();
        let n = a.particles.len();
        let rbar = a.particles.iter().map(|p| p.radius).sum::<f64>() / n as f64;
        let inv = a.cell.try_inverse().unwrap();
        let mut best: Option<(f64, [i64; 2])> = None;
        for i in 0..n {
            for j in i..n {
                let (pi, pj) = (&a.particles[i], &a.particles[j]);
                // The nearest image and its 26 neighbours (the cells here are > 2 cutoffs wide).
                let f = inv * (pj.position - pi.position);
                let base = [0, 1, 2].map(|k| -f[k].round() as i32);
                for t in 0..27 {
                    let d = [t % 3 - 1, (t / 3) % 3 - 1, t / 9 - 1];
                    let s = [base[0] + d[0], base[1] + d[1], base[2] + d[2]];
                    if (i == j && s == [0, 0, 0]) || listed.contains(&key(i, j, s)) {
                        continue;
                    }
                    let r = branch_vector(&pi.position, &pj.position, &a.cell, s).norm();
                    let g = r - pi.radius - pj.radius;
                    if g < search * rbar && best.is_none_or(|(m, _)| g.max(0.0) / r < m) {
                        best = Some((g.max(0.0) / r, [pi.id, pj.id]));
                    }
                }
            }
        }
        best
    }

    /// The cell-list search gives the all-pairs margins on every bundled fixture (the pair's ids
    /// exactly; the ratio to rounding, since the two sum the branch vector in different orders).
    #[test]
    fn margins_on_the_fixtures_are_the_all_pairs_ones() {
        let mut checked = 0;
        for name in [
            "yade-p7e-3-500",
            "jammed-z4.5-500",
            "jammed-z6-500",
            "sc-3",
            "fcc-perturbed-3",
        ] {
            let a = crate::test_support::fixture_assembly(name);
            let m = margins(&a);
            let want = all_pairs_min_gap(&a, m.search);
            match (m.gap, want) {
                (Some((g, ids)), Some((w, wids))) => {
                    assert_eq!(ids, wids, "{name}");
                    assert!((g - w).abs() <= 1e-12 * w.max(1e-300), "{name}: {g} vs {w}");
                    checked += 1;
                }
                (got, want) => {
                    assert_eq!(got.is_none(), want.is_none(), "{name}: {got:?} vs {want:?}")
                }
            }
        }
        assert!(
            checked >= 3,
            "only {checked} fixtures have a gap to compare"
        );
    }

    /// A particle and its own image in a narrow cell: the gap between them counts.
    #[test]
    fn a_gap_to_its_own_image_counts() {
        let a = Assembly {
            particles: vec![Particle {
                id: 4,
                position: Vector3::new(1.0, 1.0, 1.0),
                radius: 1.0,
            }],
            contacts: Vec::new(),
            cell: Matrix3::from_diagonal(&Vector3::new(2.2, 10.0, 10.0)),
            meta: Default::default(),
            particle_extra: ExtraColumns::default(),
            contact_extra: ExtraColumns::default(),
        };
        let (g, ids) = margins(&a).gap.unwrap();
        assert!((g - 0.2 / 2.2).abs() < 1e-14, "{g}");
        assert_eq!(ids, [4, 4]);
    }
}
