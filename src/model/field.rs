//! A fluctuation field `U'` and the stiffness it gives, stress-based (Eq. 4) and energy-based (Eq. 15).
//!
//! A field holds, per network particle, a 6×6 matrix: rows are the generalised displacement `[u; R ω]`,
//! columns the six Mandel unit probes. Every estimator produces one; they differ only in how.

use nalgebra::Matrix6;
use rayon::prelude::*;

use crate::model::contact::ContactElement;

/// Per particle: the fluctuation `U'` (6 dofs × 6 probes).
pub type Field = Vec<Matrix6<f64>>;

/// The stress-based and energy-based Mandel stiffness of one field.
#[derive(Clone, Copy, Debug)]
pub struct StiffnessPair {
    /// `M_ab = E_a : σ(E_b)` with `σ = (1/V) Σ f ⊗ l` (Eq. 4), i.e. `(1/V) Σ (E_a l)ᵀ S Δ_b`.
    pub stress: Matrix6<f64>,
    /// `M_ab = (1/V) Σ Δ_aᵀ S Δ_b`, so that `Π = ½ ε̂ᵀ M ε̂` (Eq. 15).
    pub energy: Matrix6<f64>,
}

/// The stiffness of a field; `None` is the uniform-strain field `U' = 0` (Eq. 29, discrete form).
pub fn evaluate(
    elements: &[ContactElement],
    field: Option<&[Matrix6<f64>]>,
    volume: f64,
) -> StiffnessPair {
    let zero = Matrix6::zeros();
    let (stress, energy) = elements
        .par_chunks(4096)
        .map(|chunk| {
            let mut stress = Matrix6::zeros();
            let mut energy = Matrix6::zeros();
            for e in chunk {
                let delta = match field {
                    Some(u) => e.relative_displacement(&u[e.p], &u[e.q]),
                    None => e.relative_displacement(&zero, &zero),
                };
                let f = e.s * delta;
                stress += e.probe().transpose() * f;
                energy += delta.transpose() * f;
            }
            (stress, energy)
        })
        // Chunks are summed in a fixed tree order whatever the thread count, so results are reproducible.
        .collect::<Vec<_>>()
        .into_iter()
        .fold((Matrix6::zeros(), Matrix6::zeros()), |(s, e), (cs, ce)| {
            (s + cs, e + ce)
        });
    StiffnessPair {
        stress: stress / volume,
        energy: energy / volume,
    }
}

/// Out-of-balance generalised forces `r = b − K U'` of a field, per particle (6 × probe); zero for the
/// exact field (Eq. 22).
pub fn residual_forces(
    elements: &[ContactElement],
    field: Option<&[Matrix6<f64>]>,
    particles: usize,
) -> Vec<Matrix6<f64>> {
    let zero = Matrix6::zeros();
    let mut r = vec![Matrix6::zeros(); particles];
    for e in elements {
        let delta = match field {
            Some(u) => e.relative_displacement(&u[e.p], &u[e.q]),
            None => e.relative_displacement(&zero, &zero),
        };
        let f = e.s * delta;
        r[e.p] -= e.wp().transpose() * f;
        r[e.q] -= e.wq().transpose() * f;
    }
    r
}
