//! The 6 x 6 block update `c -= sum_t a_t b_tᵀ` with two layouts of the rows 4..6 accumulators (issue 15,
//! item 4): `old_k` as in src/estimate/shell_factor.rs (`block_fma_avx2`: one register holds rows 4..6 of
//! columns 2p and 2p + 1, its factor a blend of two broadcasts), `new_k` without the blends (rows 4 and 5
//! of both columns interleaved, the factor one 128-bit broadcast of b's column, a's pair permuted once per
//! k). Both do each entry's fused multiply-adds in the same order (checked bit for bit before timing).
//! A standalone measurement, not part of the crate:
//!     rustc -C opt-level=3 reports/bench/kernel_layout.rs -o /tmp/kernel_layout && /tmp/kernel_layout
//! It times `old` and `new` alternately, twice each, for sums of 1, 2, 4 and 16 terms over 64 target blocks.
use std::arch::x86_64::*;
type M = [[f64; 6]; 6];

#[target_feature(enable = "avx2,fma")]
unsafe fn old_k(c: &mut M, terms: &[(usize, usize)], src: &[M]) {
    let load4 = |v: &[f64; 6]| _mm256_loadu_pd(v.as_ptr());
    let load2 = |v: &[f64; 6]| _mm_loadu_pd(v.as_ptr().add(4));
    let mut low: [__m256d; 6] = [_mm256_setzero_pd(); 6];
    for (acc, column) in low.iter_mut().zip(c.iter()) { *acc = load4(column); }
    let mut high: [__m256d; 3] = std::array::from_fn(|p| _mm256_set_m128d(load2(&c[2 * p + 1]), load2(&c[2 * p])));
    for &(ia, ib) in terms {
        let (a, b) = (&src[ia], &src[ib]);
        for (k, a_k) in a.iter().enumerate() {
            let a_low = load4(a_k);
            let a_high = _mm256_set_m128d(load2(a_k), load2(a_k));
            for p in 0..3 {
                let (j0, j1) = (2 * p, 2 * p + 1);
                let b0 = _mm256_broadcast_sd(&b[k][j0]);
                let b1 = _mm256_broadcast_sd(&b[k][j1]);
                low[j0] = _mm256_fnmadd_pd(a_low, b0, low[j0]);
                low[j1] = _mm256_fnmadd_pd(a_low, b1, low[j1]);
                high[p] = _mm256_fnmadd_pd(a_high, _mm256_blend_pd::<0b1100>(b0, b1), high[p]);
            }
        }
    }
    for (column, acc) in c.iter_mut().zip(&low) { _mm256_storeu_pd(column.as_mut_ptr(), *acc); }
    for (p, acc) in high.iter().enumerate() {
        _mm_storeu_pd(c[2 * p].as_mut_ptr().add(4), _mm256_castpd256_pd128(*acc));
        _mm_storeu_pd(c[2 * p + 1].as_mut_ptr().add(4), _mm256_extractf128_pd::<1>(*acc));
    }
}

#[target_feature(enable = "avx2,fma")]
unsafe fn new_k(c: &mut M, terms: &[(usize, usize)], src: &[M]) {
    let load4 = |v: &[f64; 6]| _mm256_loadu_pd(v.as_ptr());
    let load2 = |v: &[f64; 6]| _mm_loadu_pd(v.as_ptr().add(4));
    let mut low: [__m256d; 6] = [_mm256_setzero_pd(); 6];
    for (acc, column) in low.iter_mut().zip(c.iter()) { *acc = load4(column); }
    // [c4j0, c4j1, c5j0, c5j1]
    let mut high: [__m256d; 3] = std::array::from_fn(|p| _mm256_permute4x64_pd::<0b11_01_10_00>(_mm256_set_m128d(load2(&c[2 * p + 1]), load2(&c[2 * p]))));
    for &(ia, ib) in terms {
        let (a, b) = (&src[ia], &src[ib]);
        for (k, a_k) in a.iter().enumerate() {
            let a_low = load4(a_k);
            let a_high = _mm256_permute_pd::<0b1100>(_mm256_broadcast_pd(&*(a_k.as_ptr().add(4) as *const __m128d)));
            for p in 0..3 {
                let (j0, j1) = (2 * p, 2 * p + 1);
                let b0 = _mm256_broadcast_sd(&b[k][j0]);
                let b1 = _mm256_broadcast_sd(&b[k][j1]);
                let bb = _mm256_broadcast_pd(&*(b[k].as_ptr().add(j0) as *const __m128d));
                low[j0] = _mm256_fnmadd_pd(a_low, b0, low[j0]);
                low[j1] = _mm256_fnmadd_pd(a_low, b1, low[j1]);
                high[p] = _mm256_fnmadd_pd(a_high, bb, high[p]);
            }
        }
    }
    for (column, acc) in c.iter_mut().zip(&low) { _mm256_storeu_pd(column.as_mut_ptr(), *acc); }
    for (p, acc) in high.iter().enumerate() {
        let acc = _mm256_permute4x64_pd::<0b11_01_10_00>(*acc);
        _mm_storeu_pd(c[2 * p].as_mut_ptr().add(4), _mm256_castpd256_pd128(acc));
        _mm_storeu_pd(c[2 * p + 1].as_mut_ptr().add(4), _mm256_extractf128_pd::<1>(acc));
    }
}

fn main() {
    let nsrc = 64usize;
    let mut seed = 12345u64;
    let mut rnd = || { seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407); ((seed >> 11) as f64) / (1u64 << 53) as f64 - 0.5 };
    let src: Vec<M> = (0..nsrc).map(|_| std::array::from_fn(|_| std::array::from_fn(|_| rnd()))).collect();
    let ntarget = 64usize;
    for width in [1usize, 2, 4, 16] {
        let terms: Vec<(usize, usize)> = (0..width).map(|s| (s % nsrc, (s * 7 + 3) % nsrc)).collect();
        let mut c1: Vec<M> = (0..ntarget).map(|_| std::array::from_fn(|_| std::array::from_fn(|_| rnd()))).collect();
        let mut c2 = c1.clone();
        unsafe { for t in 0..ntarget { old_k(&mut c1[t], &terms, &src); new_k(&mut c2[t], &terms, &src); } }
        assert!(c1.iter().flatten().flatten().zip(c2.iter().flatten().flatten()).all(|(a, b)| a.to_bits() == b.to_bits()), "bits");
        let reps = 4_000_000 / (width * ntarget) ;
        for (name, f) in [("old", old_k as unsafe fn(&mut M, &[(usize,usize)], &[M])), ("new", new_k), ("old", old_k), ("new", new_k)] {
            let t0 = std::time::Instant::now();
            for _ in 0..reps { for t in 0..ntarget { unsafe { f(&mut c1[t], &terms, &src) } } }
            let dt = t0.elapsed().as_secs_f64();
            let flops = (reps * ntarget * width * 432) as f64;
            println!("width {width:2} {name}: {:.2} GFLOP/s", flops / dt / 1e9);
        }
        std::hint::black_box(&c1);
    }
}
