//! Dense linear algebra of one shell (condition checks, pseudo-inverse of singular shells) with faer's
//! parallelism passed as a value, never read from faer's process-wide setting: shells already run in
//! parallel, so inside one shell every call is given `Par::Seq` by its caller.

use faer::diag::Diag;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::{cholesky::llt::factor as llt, evd, matmul, triangular_solve};
use faer::{Accum, Mat, MatRef, Par};

/// `a · b`.
pub fn mul(a: MatRef<'_, f64>, b: MatRef<'_, f64>, par: Par) -> Mat<f64> {
    let mut out = Mat::<f64>::zeros(a.nrows(), b.ncols());
    matmul::matmul(out.as_mut(), Accum::Replace, a, b, 1.0, par);
    out
}

/// The lower Cholesky factor `L` of a symmetric positive definite `a` (lower triangle read), or `None`.
pub fn cholesky_lower(a: MatRef<'_, f64>, par: Par) -> Option<Mat<f64>> {
    let n = a.nrows();
    let mut l = Mat::<f64>::zeros(n, n);
    l.copy_from_triangular_lower(a);
    let mut mem = MemBuffer::new(llt::cholesky_in_place_scratch::<f64>(
        n,
        par,
        Default::default(),
    ));
    llt::cholesky_in_place(
        l.as_mut(),
        Default::default(),
        par,
        MemStack::new(&mut mem),
        Default::default(),
    )
    .ok()?;
    for j in 0..n {
        for i in 0..j {
            l[(i, j)] = 0.0;
        }
    }
    Some(l)
}

/// `L⁻¹` of a lower triangular `L`.
pub fn lower_inverse(l: MatRef<'_, f64>, par: Par) -> Mat<f64> {
    let mut inv = Mat::<f64>::identity(l.nrows(), l.nrows());
    triangular_solve::solve_lower_triangular_in_place(l, inv.as_mut(), par);
    inv
}

/// Eigenvalues (nondecreasing) and, when `vectors`, eigenvectors of a symmetric `a` (lower triangle).
pub fn self_adjoint_eigen(
    a: MatRef<'_, f64>,
    vectors: bool,
    par: Par,
) -> Option<(Vec<f64>, Option<Mat<f64>>)> {
    let n = a.nrows();
    let mut s = Diag::<f64>::zeros(n);
    let mut u = vectors.then(|| Mat::<f64>::zeros(n, n));
    let compute = if vectors {
        evd::ComputeEigenvectors::Yes
    } else {
        evd::ComputeEigenvectors::No
    };
    let mut mem = MemBuffer::new(evd::self_adjoint_evd_scratch::<f64>(
        n,
        compute,
        par,
        Default::default(),
    ));
    evd::self_adjoint_evd(
        a,
        s.as_mut(),
        u.as_mut().map(|u| u.as_mut()),
        par,
        MemStack::new(&mut mem),
        Default::default(),
    )
    .ok()?;
    Some((s.column_vector().iter().copied().collect(), u))
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::Side;

    /// The explicit-parallelism calls give what faer's own methods give (bit for bit, sequentially).
    #[test]
    fn agrees_with_faer_methods() {
        let g = Mat::<f64>::from_fn(7, 7, |i, j| ((i * 5 + j * 3) % 7) as f64 - 3.0);
        let a = &g * g.transpose() + Mat::<f64>::identity(7, 7);
        assert_eq!(mul(g.as_ref(), a.as_ref(), Par::Seq), &g * &a);
        let l = cholesky_lower(a.as_ref(), Par::Seq).unwrap();
        assert_eq!(l, a.llt(Side::Lower).unwrap().L().to_owned());
        let (s, u) = self_adjoint_eigen(a.as_ref(), true, Par::Seq).unwrap();
        let e = a.self_adjoint_eigen(Side::Lower).unwrap();
        assert_eq!(s, e.S().column_vector().iter().copied().collect::<Vec<_>>());
        assert_eq!(u.unwrap(), e.U().to_owned());
        assert_eq!(
            self_adjoint_eigen(a.as_ref(), false, Par::Seq).unwrap().0,
            a.self_adjoint_eigenvalues(Side::Lower).unwrap()
        );
        let inv = lower_inverse(l.as_ref(), Par::Seq);
        let id = mul(l.as_ref(), inv.as_ref(), Par::Seq);
        assert!((id - Mat::<f64>::identity(7, 7)).norm_max() < 1e-12);
    }
}
