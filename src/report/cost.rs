//! What a scene's plan will cost, known before it runs: the estimate of every job (`estimate::budget`),
//! jobs one after the other, for the memory check and the progress bar.

use crate::estimate::budget::{self, Budget, Solver};
use crate::io::assembly::Assembly;
use crate::model::network::Network;
use crate::report::ReportError;
use crate::report::scene::{Job, JobKind, Scene};

/// The solver a job runs.
fn solver(job: &Job) -> Solver {
    match job.kind {
        JobKind::Uniform => Solver::Uniform,
        JobKind::Exact => Solver::Exact,
        JobKind::Laf(m) => Solver::Laf(m),
    }
}

/// The cost of one job on its network.
pub fn job(network: &Network, job: &Job) -> Budget {
    budget::for_network(network, solver(job))
}

/// The cost of every job of the plan (cached ones included: an upper bound), from the assemblies as
/// stored; one still to be generated is taken at its declared size with the coordination of the bundled
/// YADE packings (Z ≈ 5.7).
pub fn plan(scene: &Scene) -> Result<Budget, ReportError> {
    let mut sizes = Vec::new();
    for spec in &scene.assemblies {
        if spec.path.join("meta.json").is_file() {
            let net = Network::from_assembly(&Assembly::read(&spec.path)?);
            sizes.push((net.len(), net.contacts.len(), net.coordination()));
        } else {
            if let Some(g) = &spec.synth {
                // FIRE packings: Z ≈ 6.5 before thinning.
                let z = g.thin_z.unwrap_or(6.5);
                let n = g.particles;
                sizes.push((n, (n as f64 * z / 2.0) as usize, z));
                continue;
            }
            let n = spec.generate.as_ref().map_or(0, |g| g.particles);
            sizes.push((n, n * 574 / 200, 5.74));
        }
    }
    let threads = rayon::current_num_threads();
    Ok(scene.jobs.iter().fold(
        Budget {
            bytes: 0.0,
            seconds: 0.0,
        },
        |total, j| {
            let (n, c, z) = sizes[j.assembly];
            total.then(budget::estimate(n, c, z, solver(j), threads))
        },
    ))
}
