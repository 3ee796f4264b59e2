//! The memory and time a job will take, estimated before it starts from its size (N, contacts, Z), the
//! solver and the shell order m, with the costs measured in `reports/bench/README.md` (2-core machine,
//! current build); and the refusal of a job that would not fit in the memory available now.
//!
//! Memory is linear in the contacts (the element table and its cached blocks dominate: bench measured
//! 30k → 1.06M particles at 36× the contacts), plus, for LAF, one shell's dense worst-case workspace per
//! thread. Time is linear in N with a per-particle cost; LAF's grows with the inner particles per shell.
//! The numbers are estimates (the machine's speed drifts by ±45 %, bench README): shown, never asserted.

use std::fmt;

/// The solver of a job.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Solver {
    Uniform,
    Exact,
    Laf(usize),
}

/// What a job is expected to cost.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Budget {
    /// Peak resident memory, bytes.
    pub bytes: f64,
    /// Wall time on the benchmark machine (2 cores), seconds.
    pub seconds: f64,
}

impl Budget {
    /// Two jobs one after the other: the larger peak, the summed time.
    pub fn then(self, other: Budget) -> Budget {
        Budget {
            bytes: self.bytes.max(other.bytes),
            seconds: self.seconds + other.seconds,
        }
    }
}

impl fmt::Display for Budget {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "≈ {} peak memory, ≈ {} on the benchmark machine",
            bytes_text(self.bytes),
            seconds_text(self.seconds)
        )
    }
}

/// `1.2 GiB`, `340 MiB`.
pub fn bytes_text(b: f64) -> String {
    let mib = b / (1024.0 * 1024.0);
    if mib >= 1024.0 {
        format!("{:.1} GiB", mib / 1024.0)
    } else {
        format!("{mib:.0} MiB")
    }
}

/// `45 s`, `12 min`, `3.1 h`.
pub fn seconds_text(s: f64) -> String {
    if s < 120.0 {
        format!("{s:.1} s")
    } else if s < 7200.0 {
        format!("{:.0} min", s / 60.0)
    } else {
        format!("{:.1} h", s / 3600.0)
    }
}

/// Resident memory before any solver: the program, the assembly read and its network (bench: the
/// intercepts of peak memory against contacts, 42–55 MB).
const BASE_BYTES: f64 = 60e6;

/// Peak bytes per network contact: uniform 121 MiB at 84,628 contacts and 3.84 GiB at 3.55M; exact
/// 234 MiB at 84,628 and 2.48 GB at 1.02M; LAF m = 3 235 MiB at 84,628 and 6.94 GB at 3.05M.
fn bytes_per_contact(solver: Solver) -> f64 {
    match solver {
        Solver::Uniform => 1.1e3,
        Solver::Exact => 2.4e3,
        Solver::Laf(_) => 2.3e3,
    }
}

/// Inner particles per shell of order m measured at Z = 5.74 (bench: 30k YADE packing; m = 8 on the
/// 2,000 one, same pressure); m = 5, 7 interpolated geometrically.
const INNER_AT_Z574: [f64; 9] = [0.0, 1.0, 6.7, 27.2, 76.5, 157.0, 320.0, 522.0, 851.0];

/// Mean inner particles of a shell of order m on a network of coordination `z`: the measured table
/// scaled by (Z/5.74)^((m−1)/2) (Z = 6.60 gave 1.21×, 1.23×, 1.24× at m = 3, 4, 6; the rule gives 1.15×,
/// 1.23×, 1.42×), beyond m = 8 growing like the ball's volume m³.
pub fn inner_per_shell(m: usize, z: f64) -> f64 {
    let base = match m {
        0 => 0.0,
        1..=8 => INNER_AT_Z574[m],
        _ => INNER_AT_Z574[8] * (m as f64 / 8.0).powi(3),
    };
    base * (z / 5.74).max(0.0).powf((m.max(1) - 1) as f64 / 2.0)
}

/// Wall seconds per particle on the benchmark machine (m = 3: between 12 µs at 30k and 21 µs at 1.06M):
/// uniform 0.053 s and exact 2.96 s at 29,471
/// particles (exact 50.3 s at 353,652: 1.4e-4, the mean taken); LAF from m = 1..4 at 30k, m = 6 (17 s at
/// 30k) and m = 8 (10.5 s at 1,963), in between and beyond ∝ (inner per shell)^2.3 (the m = 6 → 8 growth).
fn seconds_per_particle(solver: Solver, z: f64) -> f64 {
    const LAF: [(usize, f64); 6] = [
        (1, 4.7e-6),
        (2, 6.1e-6),
        (3, 16e-6),
        (4, 45e-6),
        (6, 577e-6),
        (8, 5.35e-3),
    ];
    match solver {
        Solver::Uniform => 1.8e-6,
        Solver::Exact => 1.2e-4,
        Solver::Laf(0) => 0.0,
        Solver::Laf(m) => {
            // The nearest measured order at or below m, scaled by the shell growth.
            let &(m0, t0) = LAF.iter().rev().find(|(k, _)| *k <= m).expect("m >= 1");
            let growth = inner_per_shell(m, z) / inner_per_shell(m0, 5.74);
            t0 * growth.powf(2.3)
        }
    }
}

/// The estimated cost of one solver on a network of `particles` non-rattlers and `contacts` contacts
/// with `threads` worker threads.
pub fn estimate(
    particles: usize,
    contacts: usize,
    z: f64,
    solver: Solver,
    threads: usize,
) -> Budget {
    let mut bytes = BASE_BYTES + bytes_per_contact(solver) * contacts as f64;
    if let Solver::Laf(m) = solver {
        // A shell's dense worst case: (6 I)² doubles per thread.
        let dofs = 6.0 * inner_per_shell(m, z);
        bytes += threads.max(1) as f64 * dofs * dofs * 8.0;
    }
    Budget {
        bytes,
        seconds: seconds_per_particle(solver, z) * particles as f64,
    }
}

/// The cost of a predict-like job: uniform, exact if asked, and every shell order, one after the other.
pub fn estimate_job(
    particles: usize,
    contacts: usize,
    z: f64,
    exact: bool,
    shells: &[usize],
    threads: usize,
) -> Budget {
    let mut total = estimate(particles, contacts, z, Solver::Uniform, threads);
    if exact {
        total = total.then(estimate(particles, contacts, z, Solver::Exact, threads));
    }
    for &m in shells {
        total = total.then(estimate(particles, contacts, z, Solver::Laf(m), threads));
    }
    total
}

/// The cost of one solver on a network, with rayon's worker threads.
pub fn for_network(network: &crate::model::network::Network, solver: Solver) -> Budget {
    estimate(
        network.len(),
        network.contacts.len(),
        network.coordination(),
        solver,
        rayon::current_num_threads(),
    )
}

/// The cost of `predict` on a network: uniform, exact if asked, and every shell order.
pub fn for_predict(
    network: &crate::model::network::Network,
    exact: bool,
    shells: &[usize],
) -> Budget {
    estimate_job(
        network.len(),
        network.contacts.len(),
        network.coordination(),
        exact,
        shells,
        rayon::current_num_threads(),
    )
}

/// `MemAvailable` of a `/proc/meminfo` text, bytes.
pub fn parse_meminfo(text: &str) -> Option<f64> {
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024.0)
}

/// The memory available now (`/proc/meminfo`), if the system says.
pub fn available_memory() -> Option<f64> {
    parse_meminfo(&std::fs::read_to_string("/proc/meminfo").ok()?)
}

/// A job that would not fit.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "{what} would need {}, but only {} of memory is available now (MemAvailable in /proc/meminfo): \
     use fewer particles or a lower shell order, a larger machine (or --partition for LAF), or pass \
     --force to run it anyway",
    .budget, bytes_text(*.available)
)]
pub struct TooLarge {
    pub what: String,
    pub budget: Budget,
    pub available: f64,
}

/// Refuses `budget` if its memory exceeds `available` (unknown: accepted) unless `force`.
pub fn check_fits(
    what: &str,
    budget: Budget,
    available: Option<f64>,
    force: bool,
) -> Result<(), TooLarge> {
    match available {
        Some(available) if !force && budget.bytes > available => Err(TooLarge {
            what: what.to_string(),
            budget,
            available,
        }),
        _ => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_estimates_reproduce_the_benchmarks_they_come_from() {
        // Independent check against the measured rows (bench README), within the stated ±50 % scatter.
        let near = |est: f64, measured: f64| (est / measured - 1.0).abs() < 0.5;
        let exact = estimate(29_471, 84_628, 5.74, Solver::Exact, 2);
        assert!(near(exact.bytes, 234.4 * 1048576.0), "{exact}");
        assert!(near(exact.seconds, 2.957), "{exact}");
        let laf3 = estimate(1_060_956, 3_046_608, 5.74, Solver::Laf(3), 2);
        assert!(near(laf3.bytes, 6.94e9), "{laf3}");
        assert!(near(laf3.seconds, 22.1), "{laf3}");
        let laf6 = estimate(29_471, 84_628, 5.74, Solver::Laf(6), 2);
        assert!(near(laf6.seconds, 17.1), "{laf6}");
        let laf8 = estimate(1_963, 5_600, 5.74, Solver::Laf(8), 2);
        assert!(near(laf8.seconds, 10.5), "{laf8}");
    }

    #[test]
    fn costs_grow_with_size_order_and_coordination() {
        let b = |n: usize, m: usize, z: f64| estimate(n, 3 * n, z, Solver::Laf(m), 2);
        for m in 1..12 {
            assert!(
                b(1000, m + 1, 5.7).seconds > b(1000, m, 5.7).seconds,
                "m = {m}"
            );
            assert!(
                b(1000, m + 1, 5.7).bytes >= b(1000, m, 5.7).bytes,
                "m = {m}"
            );
            assert!(b(2000, m, 5.7).seconds > b(1000, m, 5.7).seconds);
        }
        assert!(b(1000, 4, 6.6).seconds > b(1000, 4, 5.7).seconds);
        // The shell table at its own coordination is the identity.
        assert_eq!(inner_per_shell(4, 5.74), 76.5);
        assert_eq!(inner_per_shell(1, 9.0), 1.0);
    }

    #[test]
    fn a_job_adds_times_and_keeps_the_larger_peak() {
        let j = estimate_job(1000, 3000, 5.7, true, &[1, 2], 2);
        let parts = [
            estimate(1000, 3000, 5.7, Solver::Uniform, 2),
            estimate(1000, 3000, 5.7, Solver::Exact, 2),
            estimate(1000, 3000, 5.7, Solver::Laf(1), 2),
            estimate(1000, 3000, 5.7, Solver::Laf(2), 2),
        ];
        let t: f64 = parts.iter().map(|p| p.seconds).sum();
        assert!((j.seconds - t).abs() <= 1e-12 * t);
        assert_eq!(j.bytes, parts.iter().map(|p| p.bytes).fold(0.0, f64::max));
    }

    #[test]
    fn meminfo_is_read_and_a_too_large_job_refused_unless_forced() {
        let text = "MemTotal:       24683820 kB\nMemFree:        13670000 kB\nMemAvailable:   23784000 kB\n";
        assert_eq!(parse_meminfo(text), Some(23_784_000.0 * 1024.0));
        assert_eq!(parse_meminfo("MemTotal: 1 kB\n"), None);
        // LAF m = 8 on ten million particles: the element table alone is ~70 GB.
        let big = estimate(10_000_000, 28_700_000, 5.74, Solver::Laf(8), 2);
        let e = check_fits("laf m = 8", big, Some(24e9), false).unwrap_err();
        let text = e.to_string();
        assert!(text.contains("--force") && text.contains("GiB"), "{text}");
        assert_eq!(check_fits("laf m = 8", big, Some(24e9), true), Ok(()));
        assert_eq!(check_fits("laf m = 8", big, None, false), Ok(()));
        let small = estimate(1000, 3000, 5.7, Solver::Laf(3), 2);
        assert_eq!(check_fits("laf", small, Some(24e9), false), Ok(()));
    }
}
