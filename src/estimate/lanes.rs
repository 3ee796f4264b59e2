//! Block-Jacobi CG with the six probes as vector lanes. Every contact's and particle's arithmetic is the
//! same for the six probe columns, so the vectors are stored dof-major, probe-minor (`[dof][probe]`, the
//! transpose of the solver's `Matrix6` columns): each kernel line is then one scalar of `S`, `R` or `D⁺`
//! times a row of six probes, which the compiler turns into packed multiplies and adds. One step is three
//! passes over memory: the contact forces (with `pᵀKp = Σ_c d_cᵀ S d_c` summed on the way, so no
//! `K p` vector is stored), then per particle the gathered `K p` fused with the update of `r` and the
//! dots `rᵀz`, `rᵀr` (`z = D⁺ r`), then the direction pass `x += α p`, `p = z + β p`, which makes `z`
//! again from `r`: no `z` vector is stored, and `p` is read once for both updates. With the two-level
//! preconditioner (`estimate::coarse`) the particle pass also sums each chunk's share of the
//! restriction `Pᵀ r`, one small coarse solve follows, and the last pass adds its prolongation:
//! `p = z + P z_c + β p`; the few soft clusters of its smoother (`estimate::soft_clusters`) add their
//! correction to `z` on their own particles after each pass that needs it.
//!
//! Every sum is taken in fixed chunks and added in chunk order: the result does not depend on the
//! thread count or on scheduling.

use nalgebra::{Matrix6, Vector6};
use rayon::prelude::*;

use crate::estimate::coarse::RigidCoarse;
use crate::estimate::cpu::Avx2Fma;
use crate::estimate::exact::{
    CgMonitor, CgRun, ContactOperator, Stop, direction_ratio, limit_reached, step_length,
};

/// One particle's six dofs (rows) for the six probes (lanes).
pub(super) type Lanes = [[f64; 6]; 6];

/// A contact force `f = S d` (three rows) for the six probes.
type Force = [[f64; 6]; 3];

/// Contacts per chunk of the force pass.
const CONTACT_CHUNK: usize = 1024;

/// Particles per chunk of the particle passes.
const PARTICLE_CHUNK: usize = 512;

/// The transpose of a solver block into lanes.
pub(super) fn to_lanes(m: &Matrix6<f64>) -> Lanes {
    std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]))
}

/// Lanes back into a solver block.
pub(super) fn from_lanes(l: &Lanes) -> Matrix6<f64> {
    Matrix6::from_fn(|r, c| l[r][c])
}

/// A contact's matrices as the force pass reads them: `S`, `R_p`, `R_q` of `B_p = [−I R_p]`,
/// `B_q = [I R_q]`, general or compact.
trait Contact: Copy + Send + Sync {
    /// The rotation part of one end, as the particle pass reads it.
    type End: End;
    /// `f = S d`, `d = u_q − u_p + R_p w_p + R_q w_q`, for the six probes; returns `d`.
    fn force(&self, xp: &Lanes, xq: &Lanes, f: &mut Force) -> Force;
    /// The rotation part of the p end (`at_q` false) or the q end.
    fn end(&self, at_q: bool) -> Self::End;

    /// [`Contact::force`], returning `dᵀ f` per probe (the contact's share of `xᵀ K x`).
    #[inline(always)]
    fn force_dot(&self, xp: &Lanes, xq: &Lanes, f: &mut Force) -> [f64; 6] {
        let d = self.force(xp, xq, f);
        let mut dot = [0.0; 6];
        for r in 0..3 {
            for c in 0..6 {
                dot[c] += d[r][c] * f[r][c];
            }
        }
        dot
    }
}

/// The rotation part `R` of a contact end.
trait End: Copy + Send + Sync {
    /// `acc[3..6] += Rᵀ f`: the generalised moment of the contact force.
    fn moment(&self, f: &Force, acc: &mut Lanes);
}

/// `S`, `R_p`, `R_q` row-major, as `ContactOperator` keeps them.
impl Contact for [[f64; 9]; 3] {
    type End = [f64; 9];

    /// The sum inside `d` is taken in the order of the solver's column kernel.
    #[inline(always)]
    fn force(&self, xp: &Lanes, xq: &Lanes, f: &mut Force) -> Force {
        let [s, rp, rq] = self;
        let mut d = [[0.0; 6]; 3];
        for r in 0..3 {
            for c in 0..6 {
                d[r][c] = xq[r][c] - xp[r][c]
                    + rp[3 * r] * xp[3][c]
                    + rp[3 * r + 1] * xp[4][c]
                    + rp[3 * r + 2] * xp[5][c]
                    + rq[3 * r] * xq[3][c]
                    + rq[3 * r + 1] * xq[4][c]
                    + rq[3 * r + 2] * xq[5][c];
            }
        }
        for r in 0..3 {
            for c in 0..6 {
                f[r][c] = s[3 * r] * d[0][c] + s[3 * r + 1] * d[1][c] + s[3 * r + 2] * d[2][c];
            }
        }
        d
    }

    fn end(&self, at_q: bool) -> [f64; 9] {
        self[1 + usize::from(at_q)]
    }
}

impl End for [f64; 9] {
    #[inline(always)]
    fn moment(&self, f: &Force, acc: &mut Lanes) {
        let rot = self;
        for r in 0..3 {
            for c in 0..6 {
                acc[3 + r][c] += rot[r] * f[0][c] + rot[3 + r] * f[1][c] + rot[6 + r] * f[2][c];
            }
        }
    }
}

/// A contact whose `S` is symmetric and whose `R_p`, `R_q` are skew (`R w = v × w`: the paper's and
/// the mid-overlap conventions): `S`'s upper triangle and the axial vectors `v_p`, `v_q`, 96 bytes
/// where the general form takes 216, read every step. The kernels drop the terms of the general
/// form's zero entries and keep its order of sums, so both give the same bits (`x + 0 = x`).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Compact {
    /// `S_00, S_01, S_02, S_11, S_12, S_22`.
    s: [f64; 6],
    vp: [f64; 3],
    vq: [f64; 3],
}

impl Compact {
    /// The compact form, if `S` is exactly symmetric and `R_p`, `R_q` exactly skew.
    fn new(m: &[[f64; 9]; 3]) -> Option<Self> {
        let [s, rp, rq] = m;
        let symmetric = s[1] == s[3] && s[2] == s[6] && s[5] == s[7];
        let skew = |r: &[f64; 9]| {
            r[0] == 0.0
                && r[4] == 0.0
                && r[8] == 0.0
                && r[1] == -r[3]
                && r[2] == -r[6]
                && r[5] == -r[7]
        };
        (symmetric && skew(rp) && skew(rq)).then(|| Self {
            s: [s[0], s[1], s[2], s[4], s[5], s[8]],
            vp: [rp[7], rp[2], rp[3]],
            vq: [rq[7], rq[2], rq[3]],
        })
    }
}

impl Contact for Compact {
    type End = [f64; 3];

    #[inline(always)]
    fn force(&self, xp: &Lanes, xq: &Lanes, f: &mut Force) -> Force {
        let ([s00, s01, s02, s11, s12, s22], p, q) = (self.s, self.vp, self.vq);
        let mut d = [[0.0; 6]; 3];
        // Row r of [v×] w, in the general kernel's order of terms.
        for c in 0..6 {
            d[0][c] = xq[0][c] - xp[0][c] - p[2] * xp[4][c] + p[1] * xp[5][c] - q[2] * xq[4][c]
                + q[1] * xq[5][c];
            d[1][c] = xq[1][c] - xp[1][c] + p[2] * xp[3][c] - p[0] * xp[5][c] + q[2] * xq[3][c]
                - q[0] * xq[5][c];
            d[2][c] = xq[2][c] - xp[2][c] - p[1] * xp[3][c] + p[0] * xp[4][c] - q[1] * xq[3][c]
                + q[0] * xq[4][c];
        }
        for c in 0..6 {
            f[0][c] = s00 * d[0][c] + s01 * d[1][c] + s02 * d[2][c];
            f[1][c] = s01 * d[0][c] + s11 * d[1][c] + s12 * d[2][c];
            f[2][c] = s02 * d[0][c] + s12 * d[1][c] + s22 * d[2][c];
        }
        d
    }

    fn end(&self, at_q: bool) -> [f64; 3] {
        if at_q { self.vq } else { self.vp }
    }
}

impl End for [f64; 3] {
    /// `[v×]ᵀ f = f × v`, in the general kernel's order of terms.
    #[inline(always)]
    fn moment(&self, f: &Force, acc: &mut Lanes) {
        let v = self;
        for c in 0..6 {
            acc[3][c] += v[2] * f[1][c] - v[1] * f[2][c];
            acc[4][c] += -(v[2] * f[0][c]) + v[0] * f[2][c];
            acc[5][c] += v[1] * f[0][c] - v[0] * f[1][c];
        }
    }
}

/// Lane-wise sum of per-chunk partial sums, in chunk order.
fn sum(parts: impl IntoIterator<Item = [f64; 6]>) -> [f64; 6] {
    parts.into_iter().fold([0.0; 6], |mut s, v| {
        for c in 0..6 {
            s[c] += v[c];
        }
        s
    })
}

/// The force pass: every contact's force on `x`, and `xᵀ K x` per probe.
fn forces<M: Contact>(
    op: &ContactOperator,
    mats: &[M],
    x: &[Lanes],
    forces: &mut [Force],
    kernels: Kernels,
) -> [f64; 6] {
    let parts: Vec<[f64; 6]> = forces
        .par_chunks_mut(CONTACT_CHUNK)
        .zip(op.ends.par_chunks(CONTACT_CHUNK))
        .zip(mats.par_chunks(CONTACT_CHUNK))
        .map(|((f, ends), mats)| kernels.force_chunk(x, f, ends, mats))
        .collect();
    sum(parts)
}

/// One chunk of the force pass.
#[inline(always)]
fn force_chunk<M: Contact>(
    x: &[Lanes],
    f: &mut [Force],
    ends: &[(usize, usize)],
    mats: &[M],
) -> [f64; 6] {
    let mut dots = [0.0; 6];
    for ((f, &(p, q)), m) in f.iter_mut().zip(ends).zip(mats) {
        let d = m.force_dot(&x[p], &x[q], f);
        for c in 0..6 {
            dots[c] += d[c];
        }
    }
    dots
}

/// The rotation part `R` of each contact end, in the order of the incidence lists: the particle pass
/// reads them in turn, where the contacts' own (in contact order) would be a scattered read.
fn incidence_rotations<M: Contact>(op: &ContactOperator, mats: &[M]) -> Vec<M::End> {
    op.incidence
        .iter()
        .map(|&k| mats[k >> 1].end(k & 1 == 1))
        .collect()
}

/// `Σ_c B_iᵀ f_c` over particle `i`'s contacts, in the order of its incidence list.
#[inline(always)]
fn gather<R: End>(op: &ContactOperator, rotations: &[R], i: usize, forces: &[Force]) -> Lanes {
    let mut acc = [[0.0; 6]; 6];
    let range = op.incidence_start[i]..op.incidence_start[i + 1];
    for (&k, rot) in op.incidence[range.clone()].iter().zip(&rotations[range]) {
        let f = &forces[k >> 1];
        // B_p = [−I R_p], B_q = [I R_q].
        if k & 1 == 1 {
            for r in 0..3 {
                for c in 0..6 {
                    acc[r][c] += f[r][c];
                }
            }
        } else {
            for r in 0..3 {
                for c in 0..6 {
                    acc[r][c] -= f[r][c];
                }
            }
        }
        rot.moment(f, &mut acc);
    }
    acc
}

/// `y = K x` on lanes.
#[cfg(test)]
fn apply<M: Contact>(
    op: &ContactOperator,
    mats: &[M],
    x: &[Lanes],
    y: &mut [Lanes],
    work: &mut Vec<Force>,
) {
    work.resize(op.ends.len(), [[0.0; 6]; 3]);
    forces(op, mats, x, work, Kernels::plain());
    let (work, rotations) = (&work[..], incidence_rotations(op, mats));
    y.par_iter_mut()
        .enumerate()
        .for_each(|(i, yi)| *yi = gather(op, &rotations, i, work));
}

/// `z = M r` of two 6 × 6 blocks (row `d` of `z` is `Σ_k M_dk` times row `k` of `r`): `D⁺ r`, and block
/// CG's `w C` over the probes.
#[inline(always)]
fn block_times(m: &Lanes, r: &Lanes) -> Lanes {
    let mut z = [[0.0; 6]; 6];
    for d in 0..6 {
        for k in 0..6 {
            for c in 0..6 {
                z[d][c] += m[d][k] * r[k][c];
            }
        }
    }
    z
}

/// Lane-wise `Σ_d a_d ∘ b_d` of one particle.
#[inline(always)]
fn dots(a: &Lanes, b: &Lanes) -> [f64; 6] {
    let mut s = [0.0; 6];
    for d in 0..6 {
        for c in 0..6 {
            s[c] += a[d][c] * b[d][c];
        }
    }
    s
}

/// `rz += rᵀz`, `rr += rᵀr` lane-wise over one particle.
#[inline(always)]
fn add_dots(rz: &mut [f64; 6], rr: &mut [f64; 6], r: &Lanes, z: &Lanes) {
    let (a, b) = (dots(r, z), dots(r, r));
    for c in 0..6 {
        rz[c] += a[c];
        rr[c] += b[c];
    }
}

/// One chunk of the particle pass, its first particle `first`: `K p` gathered, `r −= K p α`, and the
/// chunk's `rᵀz`, `rᵀr` with `z = D⁺ r` (not stored: the direction pass makes it again from `r`, which
/// reads less memory than a stored `z` written here).
#[inline(always)]
fn update_chunk<R: End>(
    op: &ContactOperator,
    rotations: &[R],
    first: usize,
    forces: &[Force],
    r: &mut [Lanes],
    m: &[Lanes],
    alpha: &[f64; 6],
) -> ([f64; 6], [f64; 6]) {
    let (mut rz, mut rr) = ([0.0; 6], [0.0; 6]);
    for (j, (ri, mi)) in r.iter_mut().zip(m).enumerate() {
        let kp = gather(op, rotations, first + j, forces);
        for d in 0..6 {
            for c in 0..6 {
                ri[d][c] -= kp[d][c] * alpha[c];
            }
        }
        add_dots(&mut rz, &mut rr, ri, &block_times(mi, ri));
    }
    (rz, rr)
}

/// One chunk of the direction pass, its first particle `first`: `x += p α` with the step's `p`, then
/// `p = z + P z_c + β p` with `z = D⁺ r` (`P z_c` with a coarse correction).
#[inline(always)]
fn direction_chunk(
    first: usize,
    x: &mut [Lanes],
    p: &mut [Lanes],
    r: &[Lanes],
    m: &[Lanes],
    step: &Step,
    coarse: Option<(&RigidCoarse, &[Lanes])>,
) {
    let (alpha, beta) = (&step.alpha, &step.beta);
    for (j, ((xi, pi), (ri, mi))) in x
        .iter_mut()
        .zip(p.iter_mut())
        .zip(r.iter().zip(m))
        .enumerate()
    {
        for d in 0..6 {
            for c in 0..6 {
                xi[d][c] += pi[d][c] * alpha[c];
            }
        }
        let zi = block_times(mi, ri);
        match coarse {
            None => {
                for d in 0..6 {
                    for c in 0..6 {
                        pi[d][c] = zi[d][c] + pi[d][c] * beta[c];
                    }
                }
            }
            Some((coarse, zc)) => {
                let pz = coarse.at(first + j, zc);
                for d in 0..6 {
                    for c in 0..6 {
                        pi[d][c] = (zi[d][c] + pz[d][c]) + pi[d][c] * beta[c];
                    }
                }
            }
        }
    }
}

/// A CG step's coefficients per probe.
struct Step {
    alpha: [f64; 6],
    beta: [f64; 6],
}

/// The kernels of a run: compiled for AVX2 where runtime detection found it (the default target has
/// SSE2 only, two lanes to a register), else the plain ones; both give the same bits.
#[derive(Clone, Copy, Debug)]
pub(super) struct Kernels {
    avx2: Option<Avx2Fma>,
}

impl Kernels {
    /// The fastest kernels this processor runs.
    pub(super) fn detect() -> Self {
        Self {
            avx2: Avx2Fma::detect(),
        }
    }

    /// The plain kernels.
    #[cfg(test)]
    fn plain() -> Self {
        Self { avx2: None }
    }
}

/// For each kernel `plain`: its `twin` compiled for AVX2 + FMA (the same operations in the same order:
/// the same bits), and the method of [`Kernels`] that runs the twin where runtime detection found both
/// features, else `plain`.
macro_rules! dispatched {
    ($($plain:ident, $twin:ident $(<$g:ident: $bound:ident>)? ($($arg:ident: $ty:ty),* $(,)?) -> $ret:ty;)*) => {
        $(
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx2,fma")]
            #[allow(clippy::too_many_arguments, clippy::unused_unit)]
            fn $twin $(<$g: $bound>)? ($($arg: $ty),*) -> $ret {
                $plain($($arg),*)
            }
        )*
        impl Kernels {
            $(
                #[allow(clippy::too_many_arguments, clippy::unused_unit)]
                fn $plain $(<$g: $bound>)? (self, $($arg: $ty),*) -> $ret {
                    #[cfg(target_arch = "x86_64")]
                    if self.avx2.is_some() {
                        // SAFETY: the twin needs AVX2 and FMA; the token exists only where runtime
                        // detection found both.
                        return unsafe { $twin($($arg),*) };
                    }
                    $plain($($arg),*)
                }
            )*
        }
    };
}

dispatched! {
    force_chunk, force_chunk_avx2<M: Contact>(
        x: &[Lanes], f: &mut [Force], ends: &[(usize, usize)], mats: &[M],
    ) -> [f64; 6];
    update_chunk, update_chunk_avx2<R: End>(
        op: &ContactOperator, rotations: &[R], first: usize, forces: &[Force], r: &mut [Lanes],
        m: &[Lanes], alpha: &[f64; 6],
    ) -> ([f64; 6], [f64; 6]);
    direction_chunk, direction_chunk_avx2(
        first: usize, x: &mut [Lanes], p: &mut [Lanes], r: &[Lanes], m: &[Lanes], step: &Step,
        coarse: Option<(&RigidCoarse, &[Lanes])>,
    ) -> ();
    force_gram_chunk, force_gram_chunk_avx2<M: Contact>(
        x: &[Lanes], f: &mut [Force], ends: &[(usize, usize)], mats: &[M],
    ) -> Small;
    block_update_chunk, block_update_chunk_avx2<R: End>(
        op: &ContactOperator, rotations: &[R], first: usize, forces: &[Force], x: &mut [Lanes],
        r: &mut [Lanes], z: &mut [Lanes], w: &[Lanes], m: &[Lanes], c: &Small,
    ) -> BlockSums;
}

/// The particle pass of one step over every chunk, with the coarse restriction `Pᵀ r` of each chunk
/// taken while it is in cache.
#[allow(clippy::too_many_arguments)]
fn update<R: End>(
    op: &ContactOperator,
    rotations: &[R],
    forces: &[Force],
    r: &mut [Lanes],
    m: &[Lanes],
    alpha: &[f64; 6],
    kernels: Kernels,
    coarse: Option<&RigidCoarse>,
) -> ([f64; 6], [f64; 6], Option<Vec<Lanes>>) {
    type Part = (([f64; 6], [f64; 6]), Option<Vec<(usize, Lanes)>>);
    let parts: Vec<Part> = r
        .par_chunks_mut(PARTICLE_CHUNK)
        .zip(m.par_chunks(PARTICLE_CHUNK))
        .enumerate()
        .map(|(chunk, (r, m))| {
            let first = chunk * PARTICLE_CHUNK;
            let dots = kernels.update_chunk(op, rotations, first, forces, r, m, alpha);
            (dots, coarse.map(|c| c.chunk_sums(first, r)))
        })
        .collect();
    let (dots, sums): (Vec<_>, Vec<_>) = parts.into_iter().unzip();
    let (rz, rr): (Vec<_>, Vec<_>) = dots.into_iter().unzip();
    let rc = coarse.map(|c| c.merge(sums.into_iter().flatten()));
    (sum(rz), sum(rr), rc)
}

/// `rᵀz` and `rᵀr` per probe, `z = M r` with the blocks `m` of `M` (`None`: `z = r`).
fn particle_dots(r: &[Lanes], m: Option<&[Lanes]>) -> ([f64; 6], [f64; 6]) {
    let parts: Vec<([f64; 6], [f64; 6])> = r
        .par_chunks(PARTICLE_CHUNK)
        .enumerate()
        .map(|(chunk, r)| {
            let (mut rz, mut rr) = ([0.0; 6], [0.0; 6]);
            for (j, ri) in r.iter().enumerate() {
                let zi = m.map_or(*ri, |m| block_times(&m[chunk * PARTICLE_CHUNK + j], ri));
                add_dots(&mut rz, &mut rr, ri, &zi);
            }
            (rz, rr)
        })
        .collect();
    let (rz, rr): (Vec<_>, Vec<_>) = parts.into_iter().unzip();
    (sum(rz), sum(rr))
}

/// Block-Jacobi preconditioned CG from zero on the contact operator for the six probes at once, the same
/// iteration as `SymmetricSystem::cg` (same stop rule, same coefficients up to the order of sums):
/// `b` is the masked right-hand side, `jacobi` the blocks of `D⁺`, both in solver order; with `coarse`,
/// the additive two-level preconditioner `D⁺ + P Π A_c⁻¹ Π Pᵀ` (the same iteration as the general CG's
/// `TwoLevel`, up to the order of sums and the aggregates).
#[allow(clippy::too_many_arguments)]
pub(super) fn block_jacobi_cg(
    op: &ContactOperator,
    b: &[Matrix6<f64>],
    jacobi: &[Matrix6<f64>],
    active: [bool; 6],
    reference: Vector6<f64>,
    limit: usize,
    tolerance: f64,
    too_slow: Option<&mut CgMonitor>,
    coarse: Option<&RigidCoarse>,
) -> CgRun {
    match compact(op) {
        Some(mats) => block_jacobi_cg_on(
            op, &mats, b, jacobi, active, reference, limit, tolerance, too_slow, coarse,
        ),
        None => block_jacobi_cg_on(
            op, &op.mats, b, jacobi, active, reference, limit, tolerance, too_slow, coarse,
        ),
    }
}

/// `rᵀz += rᵀ P z_c`, the coarse correction's share of `rᵀ M r`.
fn add_coarse(rz: &mut [f64; 6], dots: &[f64; 6]) {
    for c in 0..6 {
        rz[c] += dots[c];
    }
}

/// The soft clusters' share of `z = M r` ([`SoftClusters::correct`]), its `rᵀ z` added to `rz`.
fn soft_correction(coarse: Option<&RigidCoarse>, r: &[Lanes], rz: &mut [f64; 6]) -> Vec<Lanes> {
    match coarse {
        Some(coarse) if coarse.soft.len() > 0 => {
            let (w, dots) = coarse.soft.correct(r);
            add_coarse(rz, &dots);
            w
        }
        _ => Vec::new(),
    }
}

/// `p += w` on the soft clusters' particles.
fn add_soft(coarse: Option<&RigidCoarse>, w: &[Lanes], p: &mut [Lanes]) {
    if let Some(coarse) = coarse {
        coarse.soft.add(w, p);
    }
}

/// The direction pass: `x += p α`, then `p = D⁺ r + β p`, plus `P z_c` with a coarse correction.
fn next_direction(
    x: &mut [Lanes],
    p: &mut [Lanes],
    r: &[Lanes],
    m: &[Lanes],
    step: &Step,
    coarse: Option<(&RigidCoarse, &[Lanes])>,
    kernels: Kernels,
) {
    x.par_chunks_mut(PARTICLE_CHUNK)
        .zip(p.par_chunks_mut(PARTICLE_CHUNK))
        .zip(
            r.par_chunks(PARTICLE_CHUNK)
                .zip(m.par_chunks(PARTICLE_CHUNK)),
        )
        .enumerate()
        .for_each(|(chunk, ((x, p), (r, m)))| {
            kernels.direction_chunk(chunk * PARTICLE_CHUNK, x, p, r, m, step, coarse);
        });
}

/// Every contact in [`Compact`] form, if each has one.
fn compact(op: &ContactOperator) -> Option<Vec<Compact>> {
    op.mats.iter().map(Compact::new).collect()
}

/// [`block_jacobi_cg`] on the contacts' matrices `mats`.
#[allow(clippy::too_many_arguments)]
fn block_jacobi_cg_on<M: Contact>(
    op: &ContactOperator,
    mats: &[M],
    b: &[Matrix6<f64>],
    jacobi: &[Matrix6<f64>],
    active: [bool; 6],
    reference: Vector6<f64>,
    limit: usize,
    tolerance: f64,
    mut too_slow: Option<&mut CgMonitor>,
    coarse: Option<&RigidCoarse>,
) -> CgRun {
    let n = b.len();
    let kernels = Kernels::detect();
    let rotations = incidence_rotations(op, mats);
    let m: Vec<Lanes> = jacobi.par_iter().map(to_lanes).collect();
    let mut r: Vec<Lanes> = b.par_iter().map(to_lanes).collect();
    let mut x = vec![[[0.0; 6]; 6]; n];
    let mut p = vec![[[0.0; 6]; 6]; n];
    let mut work = vec![[[0.0; 6]; 3]; op.ends.len()];
    let (mut rz, mut rr) = particle_dots(&r, Some(&m));
    let first = Step {
        alpha: [0.0; 6],
        beta: [0.0; 6],
    };
    let zc = coarse.map(|coarse| {
        let (zc, dots) = coarse.solve(&r);
        add_coarse(&mut rz, &dots);
        zc
    });
    let soft = soft_correction(coarse, &r, &mut rz);
    next_direction(
        &mut x,
        &mut p,
        &r,
        &m,
        &first,
        coarse.zip(zc.as_deref()),
        kernels,
    );
    add_soft(coarse, &soft, &mut p);
    let mut iterations = 0;
    let watched = active.iter().position(|&a| a);
    let (mut alphas, mut betas) = (Vec::new(), Vec::new());
    let converged =
        |rr: &[f64; 6]| (0..6).all(|a| !active[a] || rr[a].sqrt() <= tolerance * reference[a]);
    let stop = loop {
        if converged(&rr) {
            break Stop::Converged;
        }
        if let Some(stop) = limit_reached(iterations, limit, &mut too_slow, &alphas, &betas) {
            break stop;
        }
        iterations += 1;
        let pkp = forces(op, mats, &p, &mut work, kernels);
        let alpha = step_length(&rz, &pkp);
        let (mut rz_new, rr_new, rc) =
            update(op, &rotations, &work, &mut r, &m, &alpha, kernels, coarse);
        let zc = coarse.zip(rc).map(|(coarse, rc)| {
            let (zc, dots) = coarse.solve_restricted(rc);
            add_coarse(&mut rz_new, &dots);
            zc
        });
        let soft = soft_correction(coarse, &r, &mut rz_new);
        let beta = direction_ratio(&rz_new, &rz);
        if let Some(w) = watched.filter(|&w| alpha[w] > 0.0) {
            alphas.push(alpha[w]);
            betas.push(beta[w]);
        }
        let step = Step { alpha, beta };
        next_direction(
            &mut x,
            &mut p,
            &r,
            &m,
            &step,
            coarse.zip(zc.as_deref()),
            kernels,
        );
        add_soft(coarse, &soft, &mut p);
        rz = rz_new;
        rr = rr_new;
    };
    CgRun {
        x: x.iter().map(from_lanes).collect(),
        iterations,
        alphas,
        betas,
        stop,
    }
}

/// A 6 × 6 matrix over the probes (row, column = probe), as block CG's coefficients are.
type Small = [[f64; 6]; 6];

/// `acc += aᵀ b` over one particle's six dofs.
#[inline(always)]
fn gram(acc: &mut Small, a: &Lanes, b: &Lanes) {
    for d in 0..6 {
        for i in 0..6 {
            for j in 0..6 {
                acc[i][j] += a[d][i] * b[d][j];
            }
        }
    }
}

/// Entry-wise sum of per-chunk 6 × 6 partial sums, in chunk order.
fn sum_small(parts: impl IntoIterator<Item = Small>) -> Small {
    parts.into_iter().fold([[0.0; 6]; 6], |mut s, v| {
        for i in 0..6 {
            for j in 0..6 {
                s[i][j] += v[i][j];
            }
        }
        s
    })
}

/// One chunk of block CG's force pass: the forces on `w` and the chunk's `wᵀ K w = Σ_c dᵀ S d`.
#[inline(always)]
fn force_gram_chunk<M: Contact>(
    x: &[Lanes],
    f: &mut [Force],
    ends: &[(usize, usize)],
    mats: &[M],
) -> Small {
    let mut g = [[0.0; 6]; 6];
    for ((f, &(p, q)), m) in f.iter_mut().zip(ends).zip(mats) {
        let d = m.force(&x[p], &x[q], f);
        for r in 0..3 {
            for i in 0..6 {
                for j in 0..6 {
                    g[i][j] += d[r][i] * f[r][j];
                }
            }
        }
    }
    g
}

/// What block CG's particle pass sums: `zᵀr`, `rᵀr`'s diagonal and `(K w)ᵀ z`.
type BlockSums = (Small, [f64; 6], Small);

/// One chunk of block CG's particle pass: `K w` gathered, `x += w C`, `r −= (K w) C`, `z = D⁺ r`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn block_update_chunk<R: End>(
    op: &ContactOperator,
    rotations: &[R],
    first: usize,
    forces: &[Force],
    x: &mut [Lanes],
    r: &mut [Lanes],
    z: &mut [Lanes],
    w: &[Lanes],
    m: &[Lanes],
    c: &Small,
) -> BlockSums {
    let (mut zr, mut rr, mut kwz) = ([[0.0; 6]; 6], [0.0; 6], [[0.0; 6]; 6]);
    for (j, (((xi, ri), zi), (wi, mi))) in x
        .iter_mut()
        .zip(r.iter_mut())
        .zip(z.iter_mut())
        .zip(w.iter().zip(m))
        .enumerate()
    {
        let kw = gather(op, rotations, first + j, forces);
        let (dx, dr) = (block_times(wi, c), block_times(&kw, c));
        for d in 0..6 {
            for c in 0..6 {
                xi[d][c] += dx[d][c];
                ri[d][c] -= dr[d][c];
            }
        }
        *zi = block_times(mi, ri);
        gram(&mut zr, zi, ri);
        gram(&mut kwz, &kw, zi);
        let b = dots(ri, ri);
        for c in 0..6 {
            rr[c] += b[c];
        }
    }
    (zr, rr, kwz)
}

/// Directions of the search block whose share of `wᵀ K w`, once each column is scaled to 1, falls below
/// this are dropped (deflated): they are numerically combinations of the others (a converged or
/// unloaded probe, or two probes whose searches met), and keeping them would amplify rounding by the
/// inverse square root of it (1e4 at 1e-8, leaving ~1e-12 of a 1e-16 rounding error).
const DEFLATION: f64 = 1e-8;

/// The pseudo-inverse of `G = wᵀ K w` with the deflated directions dropped: `S V_k Λ_k⁻¹ V_kᵀ S`, where
/// `S G S = V Λ Vᵀ` with `S` the diagonal that scales each column to 1 (columns of zero norm, unloaded
/// probes, get `S = 0`).
fn deflated_inverse(g: &Small) -> Small {
    let scale: [f64; 6] = std::array::from_fn(|a| {
        if g[a][a] > 0.0 {
            1.0 / g[a][a].sqrt()
        } else {
            0.0
        }
    });
    let scaled = Matrix6::from_fn(|i, j| scale[i] * g[i][j] * scale[j]);
    // Symmetrised: the sums of G differ from symmetric by rounding.
    let eig = nalgebra::SymmetricEigen::new((scaled + scaled.transpose()) * 0.5);
    let lmax = eig.eigenvalues.max();
    let mut inv = Matrix6::zeros();
    for k in 0..6 {
        let l = eig.eigenvalues[k];
        if l > DEFLATION * lmax {
            let v = eig.eigenvectors.column(k);
            inv += v * v.transpose() / l;
        }
    }
    std::array::from_fn(|i| std::array::from_fn(|j| scale[i] * inv[(i, j)] * scale[j]))
}

/// `a b` for 6 × 6 matrices.
fn small_product(a: &Small, b: &Small) -> Small {
    std::array::from_fn(|i| std::array::from_fn(|j| (0..6).map(|k| a[i][k] * b[k][j]).sum()))
}

/// Block-Jacobi preconditioned block CG (O'Leary 1980) from zero for the six probes: one Krylov space
/// shared by the six right-hand sides, the search block's dependent directions deflated at every step
/// (as breakdown-free block CG, Ji & Li 2017) through a truncated pseudo-inverse of its Gram matrix
/// `G = Wᵀ K W` ([`deflated_inverse`]), so that unloaded or converged probes cause no breakdown.
/// `X += W G⁺ (Zᵀ R)`, `R −= K W G⁺ (Zᵀ R)`, `Z = D⁺ R`, `W = Z − W G⁺ (K W)ᵀ Z`. The stop rule is CG's:
/// every loaded probe's recurrence residual at `tolerance`. No Lanczos coefficients are kept.
#[allow(clippy::too_many_arguments)]
pub(super) fn block_cg(
    op: &ContactOperator,
    b: &[Matrix6<f64>],
    jacobi: &[Matrix6<f64>],
    active: [bool; 6],
    reference: Vector6<f64>,
    limit: usize,
    tolerance: f64,
) -> CgRun {
    match compact(op) {
        Some(mats) => block_cg_on(op, &mats, b, jacobi, active, reference, limit, tolerance),
        None => block_cg_on(op, &op.mats, b, jacobi, active, reference, limit, tolerance),
    }
}

/// [`block_cg`] on the contacts' matrices `mats`.
#[allow(clippy::too_many_arguments)]
fn block_cg_on<M: Contact>(
    op: &ContactOperator,
    mats: &[M],
    b: &[Matrix6<f64>],
    jacobi: &[Matrix6<f64>],
    active: [bool; 6],
    reference: Vector6<f64>,
    limit: usize,
    tolerance: f64,
) -> CgRun {
    let n = b.len();
    let kernels = Kernels::detect();
    let rotations = incidence_rotations(op, mats);
    let m: Vec<Lanes> = jacobi.par_iter().map(to_lanes).collect();
    let mut r: Vec<Lanes> = b.par_iter().map(to_lanes).collect();
    let mut x = vec![[[0.0; 6]; 6]; n];
    let mut z: Vec<Lanes> = r
        .par_iter()
        .zip(m.par_iter())
        .map(|(r, m)| block_times(m, r))
        .collect();
    let mut w = z.clone();
    let mut work = vec![[[0.0; 6]; 3]; op.ends.len()];
    let mut zr = sum_small(
        r.par_chunks(PARTICLE_CHUNK)
            .zip(z.par_chunks(PARTICLE_CHUNK))
            .map(|(r, z)| {
                let mut s = [[0.0; 6]; 6];
                for (ri, zi) in r.iter().zip(z) {
                    gram(&mut s, zi, ri);
                }
                s
            })
            .collect::<Vec<_>>(),
    );
    let mut rr = particle_dots(&r, None).1;
    let mut iterations = 0;
    let converged =
        |rr: &[f64; 6]| (0..6).all(|a| !active[a] || rr[a].sqrt() <= tolerance * reference[a]);
    let stop = loop {
        if converged(&rr) {
            break Stop::Converged;
        }
        if iterations >= limit {
            break Stop::Limit;
        }
        iterations += 1;
        let g = sum_small(
            work.par_chunks_mut(CONTACT_CHUNK)
                .zip(op.ends.par_chunks(CONTACT_CHUNK))
                .zip(mats.par_chunks(CONTACT_CHUNK))
                .map(|((f, ends), mats)| kernels.force_gram_chunk(&w, f, ends, mats))
                .collect::<Vec<_>>(),
        );
        let g_inv = deflated_inverse(&g);
        let c = small_product(&g_inv, &zr);
        let forces = &work[..];
        let parts: Vec<BlockSums> = x
            .par_chunks_mut(PARTICLE_CHUNK)
            .zip(r.par_chunks_mut(PARTICLE_CHUNK))
            .zip(z.par_chunks_mut(PARTICLE_CHUNK))
            .zip(
                w.par_chunks(PARTICLE_CHUNK)
                    .zip(m.par_chunks(PARTICLE_CHUNK)),
            )
            .enumerate()
            .map(|(chunk, (((x, r), z), (w, m)))| {
                let first = chunk * PARTICLE_CHUNK;
                kernels.block_update_chunk(op, &rotations, first, forces, x, r, z, w, m, &c)
            })
            .collect();
        let mut kwz_parts = Vec::with_capacity(parts.len());
        let mut zr_parts = Vec::with_capacity(parts.len());
        let mut rr_parts = Vec::with_capacity(parts.len());
        for (a, b, k) in parts {
            zr_parts.push(a);
            rr_parts.push(b);
            kwz_parts.push(k);
        }
        zr = sum_small(zr_parts);
        rr = sum(rr_parts);
        let kwz = sum_small(kwz_parts);
        let step = small_product(&g_inv, &kwz);
        let dmat: Small = std::array::from_fn(|i| std::array::from_fn(|j| -step[i][j]));
        w.par_chunks_mut(PARTICLE_CHUNK)
            .zip(z.par_chunks(PARTICLE_CHUNK))
            .for_each(|(w, z)| {
                for (wi, zi) in w.iter_mut().zip(z) {
                    let y = block_times(wi, &dmat);
                    for d in 0..6 {
                        for c in 0..6 {
                            wi[d][c] = zi[d][c] + y[d][c];
                        }
                    }
                }
            });
    };
    CgRun {
        x: x.iter().map(from_lanes).collect(),
        iterations,
        alphas: Vec::new(),
        betas: Vec::new(),
        stop,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The lane kernels compute what the solver's column kernels do, on a YADE fixture with a
    /// pseudo-random field: `K x` on lanes equals the `Matrix6` product bit for bit (the same operations
    /// in the same order per entry), in the general and the compact form and with the AVX2 kernels
    /// where the processor has them; `xᵀKx` summed over contacts (`dᵀ S d`) equals the sum over
    /// particles (`x · K x`) to rounding.
    #[test]
    fn the_lane_product_equals_the_column_product() {
        use crate::io::assembly::Assembly;
        use crate::model::contact::{self, ContactLaw};
        use crate::model::network::Network;
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/yade-p7e-3-500");
        let net = Network::from_assembly(&Assembly::read(&dir).expect("fixture"));
        let elements = contact::elements(&net, &ContactLaw::with_ratio(0.8));
        let n = net.len();
        let rank: Vec<usize> = (0..n).collect();
        let op = ContactOperator::new(n, &elements, &rank).expect("contact form");
        let compact = compact(&op).expect("the paper's convention is compact");
        // A linear congruential sequence in [−1, 1).
        let mut state = 12345u64;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 52) as f64 - 1.0
        };
        let x: Vec<Matrix6<f64>> = (0..n).map(|_| Matrix6::from_fn(|_, _| next())).collect();
        let mut y = vec![Matrix6::zeros(); n];
        let xkx = op.apply(&x, &mut y, &mut Vec::new());
        let xl: Vec<Lanes> = x.iter().map(to_lanes).collect();
        let (mut general, mut small) = (vec![[[0.0; 6]; 6]; n], vec![[[0.0; 6]; 6]; n]);
        apply(&op, &op.mats, &xl, &mut general, &mut Vec::new());
        apply(&op, &compact, &xl, &mut small, &mut Vec::new());
        for ((a, g), c) in y.iter().zip(&general).zip(&small) {
            assert_eq!(*a, from_lanes(g));
            assert_eq!(*a, from_lanes(c));
        }
        let mut work = vec![[[0.0; 6]; 3]; op.ends.len()];
        let by_contacts = forces(&op, &op.mats, &xl, &mut work, Kernels::plain());
        for c in 0..6 {
            // xᵀKx > 0 here (a random field has no share in the null space to speak of); the two sums
            // of ~3,000 terms differ by rounding, ≲ 1e-13 relative.
            assert!(xkx[c] > 0.0);
            assert!(
                (by_contacts[c] - xkx[c]).abs() <= 1e-12 * xkx[c],
                "{c}: {} against {}",
                by_contacts[c],
                xkx[c]
            );
        }
        let mut work2 = vec![[[0.0; 6]; 3]; op.ends.len()];
        assert_eq!(
            forces(&op, &compact, &xl, &mut work2, Kernels::plain()),
            by_contacts
        );
        assert_eq!(work2, work);
        #[cfg(target_arch = "x86_64")]
        if let Some(token) = Avx2Fma::detect() {
            let avx2 = Kernels { avx2: Some(token) };
            let mut work3 = vec![[[0.0; 6]; 3]; op.ends.len()];
            assert_eq!(forces(&op, &compact, &xl, &mut work3, avx2), by_contacts);
            assert_eq!(work3, work);
        }
    }

    /// A contact whose rotation parts are not skew has no compact form (the solve then keeps the
    /// general one).
    #[test]
    fn only_skew_rotations_are_compact() {
        let eye = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        let skew = [0.0, -3.0, 2.0, 3.0, 0.0, -1.0, -2.0, 1.0, 0.0];
        let c = Compact::new(&[eye, skew, skew]).expect("compact");
        assert_eq!((c.vp, c.vq), ([1.0, 2.0, 3.0], [1.0, 2.0, 3.0]));
        assert!(Compact::new(&[eye, eye, skew]).is_none());
        let mut lopsided = eye;
        lopsided[1] = 0.5;
        assert!(Compact::new(&[lopsided, skew, skew]).is_none());
    }
}
