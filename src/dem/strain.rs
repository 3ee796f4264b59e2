//! The probe strain an engine can take on a given reference state (`--strain auto`): the largest
//! amplitude that neither opens the smallest overlap nor closes the smallest gap between non-contacting
//! neighbours, times a safety factor, and the bounded retries when the contact set changes anyway.
//!
//! A strain path of amplitude e with a unit direction D (`|n·D n| ≤ 1` for every path `Paths` makes)
//! changes a pair's centre distance affinely by `e (n·D n) |l|`, at most `e |l|`. The smallest overlap
//! therefore opens at `e = min_c δ_c/|l_c|` and the smallest gap closes at `e = min g/|l|`. The particles'
//! fluctuations (non-affine, several times the affine motion in loose packings) and the engine's dynamic
//! ramp add to that, hence the safety factor and the retries.

use std::collections::{HashMap, HashSet};

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::io::assembly::Assembly;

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

/// The smallest `g/|l|` over unlisted pairs with gap `g < search · R̄`, by binning the fractional
/// coordinates (each bin at least as wide as the largest interaction distance).
fn min_gap(
    a: &Assembly,
    search: f64,
    listed: &HashSet<(usize, usize, [i32; 3])>,
) -> Option<(f64, [i64; 2])> {
    let n = a.particles.len();
    if n == 0 {
        return None;
    }
    let rbar = a.particles.iter().map(|p| p.radius).sum::<f64>() / n as f64;
    let rmax = a.particles.iter().map(|p| p.radius).fold(0.0, f64::max);
    let cutoff = 2.0 * rmax + search * rbar;
    let h = a.cell;
    let inv = h.try_inverse()?;
    // Width of the cell across each pair of faces: V / |a_j × a_k|.
    let vol = h.determinant().abs();
    let widths: [f64; 3] = std::array::from_fn(|i| {
        let (j, k) = ((i + 1) % 3, (i + 2) % 3);
        vol / h.column(j).cross(&h.column(k)).norm()
    });
    let bins: [usize; 3] = widths.map(|w| ((w / cutoff).floor() as usize).max(1));
    let frac: Vec<Vector3<f64>> = a
        .particles
        .iter()
        .map(|p| (inv * p.position).map(|x| x - x.floor()))
        .collect();
    let bin_of = |f: &Vector3<f64>| -> [usize; 3] {
        std::array::from_fn(|i| ((f[i] * bins[i] as f64) as usize).min(bins[i] - 1))
    };
    let mut grid: HashMap<[usize; 3], Vec<usize>> = HashMap::new();
    for (i, f) in frac.iter().enumerate() {
        grid.entry(bin_of(f)).or_default().push(i);
    }
    // With fewer than 3 bins along an axis, neighbouring bins repeat: every image shift is visited
    // below instead (duplicates removed by `seen`).
    let mut best: Option<(f64, [i64; 2])> = None;
    for (i, fi) in frac.iter().enumerate() {
        let b = bin_of(fi);
        let mut seen = HashSet::new();
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    let d = [dx, dy, dz];
                    let mut nb = [0usize; 3];
                    let mut wrap = [0i32; 3];
                    for k in 0..3 {
                        let raw = b[k] as i64 + d[k];
                        let m = bins[k] as i64;
                        nb[k] = raw.rem_euclid(m) as usize;
                        wrap[k] = raw.div_euclid(m) as i32;
                    }
                    let Some(members) = grid.get(&nb) else {
                        continue;
                    };
                    for &j in members {
                        // The image of j across `wrap` cells, and when bins < 3 its neighbours too.
                        let extra: Vec<[i32; 3]> = if bins.iter().all(|&m| m >= 3) {
                            vec![[0, 0, 0]]
                        } else {
                            (0..27)
                                .map(|t| [t % 3 - 1, (t / 3) % 3 - 1, t / 9 - 1])
                                .collect()
                        };
                        for e in extra {
                            let s = [wrap[0] + e[0], wrap[1] + e[1], wrap[2] + e[2]];
                            if j == i && s == [0, 0, 0] {
                                continue;
                            }
                            // Each unordered pair and image once.
                            let k = key(i, j, s);
                            if k.0 != i || !seen.insert((j, s)) || listed.contains(&k) {
                                continue;
                            }
                            let sv = Vector3::new(s[0] as f64, s[1] as f64, s[2] as f64);
                            let l = a.particles[j].position + h * sv - a.particles[i].position;
                            let r = l.norm();
                            let g = r - a.particles[i].radius - a.particles[j].radius;
                            if g >= search * rbar {
                                continue;
                            }
                            let ratio = g.max(0.0) / r;
                            if best.is_none_or(|(m, _)| ratio < m) {
                                best = Some((ratio, [a.particles[i].id, a.particles[j].id]));
                            }
                        }
                    }
                }
            }
        }
    }
    best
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
}
