//! Shells are independent: the local adjustment field can be computed in slices of the centres on many
//! machines (`predict --partition I/N`) and merged (`merge`) into moduli identical to a single run.

use std::fs;
use std::path::Path;

use nalgebra::Matrix6;
use serde::{Deserialize, Serialize};

use crate::estimate::laf::{self, ShellStats};
use crate::estimate::predict::{self, Estimate};
use crate::model::contact::{self, ContactLaw};
use crate::model::field;
use crate::model::network::Network;

/// Why slices could not be made or merged.
#[derive(Debug, thiserror::Error)]
pub enum PartitionError {
    #[error("--partition {0}: expected I/N with 0 ≤ I < N")]
    BadPartition(String),
    #[error("{path}: {message}")]
    BadSlice { path: String, message: String },
    #[error("the slices do not fit together: {0}")]
    Mismatch(String),
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
}

/// The field of one shell order over a slice of centres.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SliceShell {
    pub m: usize,
    /// Per centre of the slice, the 6×6 fluctuation (column-major: dofs × probes).
    pub field: Vec<Vec<f64>>,
    pub stats: ShellStats,
}

/// One slice's results, tied to the assembly it was computed from.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Slice {
    pub assembly_sha256: String,
    pub kt_kn: f64,
    pub part: usize,
    pub parts: usize,
    /// Network particles `start..end` are this slice's centres.
    pub start: usize,
    pub end: usize,
    pub particles: usize,
    pub shells: Vec<SliceShell>,
}

/// Parses `I/N`.
pub fn parse(text: &str) -> Result<(usize, usize), PartitionError> {
    let bad = || PartitionError::BadPartition(text.to_string());
    let (i, n) = text.split_once('/').ok_or_else(bad)?;
    let (i, n): (usize, usize) = (
        i.trim().parse().map_err(|_| bad())?,
        n.trim().parse().map_err(|_| bad())?,
    );
    if n == 0 || i >= n {
        return Err(bad());
    }
    Ok((i, n))
}

/// Centres of slice `part` of `parts`: contiguous, as equal as possible, covering every particle once.
pub fn range(particles: usize, part: usize, parts: usize) -> std::ops::Range<usize> {
    (part * particles / parts)..((part + 1) * particles / parts)
}

/// Computes slice `part` of `parts` for every shell order.
pub fn compute(
    network: &Network,
    assembly_sha256: &str,
    kt_kn: f64,
    shells: &[usize],
    (part, parts): (usize, usize),
    progress: &dyn crate::progress::Progress,
) -> Slice {
    let law = ContactLaw::with_ratio(kt_kn);
    let elements = contact::elements(network, &law);
    let centres = range(network.len(), part, parts);
    let shells = shells
        .iter()
        .map(|&m| {
            let s = laf::solve_centres(
                network,
                &elements,
                &law,
                m,
                centres.clone(),
                faer::Par::rayon(0),
                progress,
            );
            SliceShell {
                m,
                field: s.field.iter().map(|u| u.as_slice().to_vec()).collect(),
                stats: s.stats,
            }
        })
        .collect();
    Slice {
        assembly_sha256: assembly_sha256.to_string(),
        kt_kn,
        part,
        parts,
        start: centres.start,
        end: centres.end,
        particles: network.len(),
        shells,
    }
}

/// Writes a slice atomically (`atomic::write_atomic`): a killed run leaves the old file or the new one.
pub fn write(slice: &Slice, path: &Path) -> Result<(), PartitionError> {
    let text = serde_json::to_string(slice).expect("JSON values serialise");
    let io = |source| PartitionError::Io {
        path: path.display().to_string(),
        source,
    };
    // Under the slice's lock, a killed earlier writer's temporary is removed.
    let lock = crate::io::lock::EntryLock::acquire(path, |_| {}).map_err(io)?;
    lock.remove_stale_temporaries(path);
    crate::io::atomic::write_atomic(path, text.as_bytes()).map_err(|source| PartitionError::Io {
        path: path.display().to_string(),
        source,
    })
}

/// Reads a slice.
pub fn read(path: &Path) -> Result<Slice, PartitionError> {
    let text = fs::read_to_string(path).map_err(|source| PartitionError::Io {
        path: path.display().to_string(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|e| PartitionError::BadSlice {
        path: path.display().to_string(),
        message: e.to_string(),
    })
}

/// Merges slices into the LAF rows (stress and energy per m) and the merged shell statistics; the
/// slices must come from this assembly, share kt/kn and shell orders, and cover every centre once.
pub fn merge(
    network: &Network,
    assembly_sha256: &str,
    slices: &[Slice],
) -> Result<(Vec<Estimate>, Vec<ShellStats>), PartitionError> {
    let first = slices
        .first()
        .ok_or_else(|| PartitionError::Mismatch("no slices".into()))?;
    let orders: Vec<usize> = first.shells.iter().map(|s| s.m).collect();
    for s in slices {
        if s.assembly_sha256 != assembly_sha256 {
            return Err(PartitionError::Mismatch(format!(
                "slice {}/{} was computed from another assembly (sha256 {}…)",
                s.part,
                s.parts,
                &s.assembly_sha256[..12.min(s.assembly_sha256.len())]
            )));
        }
        if s.kt_kn != first.kt_kn || s.shells.iter().map(|x| x.m).collect::<Vec<_>>() != orders {
            return Err(PartitionError::Mismatch(
                "slices differ in kt/kn or shell orders".into(),
            ));
        }
        if s.shells
            .iter()
            .any(|x| x.field.len() != s.end - s.start || x.field.iter().any(|u| u.len() != 36))
        {
            return Err(PartitionError::Mismatch(format!(
                "slice {}/{} is truncated",
                s.part, s.parts
            )));
        }
    }
    let mut covered = vec![false; network.len()];
    for s in slices {
        for c in s.start..s.end {
            let slot = covered.get_mut(c).ok_or_else(|| {
                PartitionError::Mismatch(format!("centre {c} is outside the network"))
            })?;
            if *slot {
                return Err(PartitionError::Mismatch(format!(
                    "centre {c} is in two slices"
                )));
            }
            *slot = true;
        }
    }
    if let Some(missing) = covered.iter().position(|c| !c) {
        return Err(PartitionError::Mismatch(format!(
            "centre {missing} is in no slice (is a slice missing?)"
        )));
    }
    let law = ContactLaw::with_ratio(first.kt_kn);
    let elements = contact::elements(network, &law);
    let factor = (network.dimensionless(law.kn), network.dimension);
    let mut estimates = Vec::new();
    let mut stats = Vec::new();
    for (k, &m) in orders.iter().enumerate() {
        let mut u = vec![Matrix6::zeros(); network.len()];
        for s in slices {
            for (i, values) in s.shells[k].field.iter().enumerate() {
                u[s.start + i] = Matrix6::from_column_slice(values);
            }
        }
        let pair = field::evaluate(&elements, Some(&u), network.volume);
        let parts: Vec<&ShellStats> = slices.iter().map(|s| &s.shells[k].stats).collect();
        let total: f64 = slices.iter().map(|s| (s.end - s.start) as f64).sum();
        let merged = ShellStats {
            m,
            inner_mean: slices
                .iter()
                .map(|s| s.shells[k].stats.inner_mean * (s.end - s.start) as f64)
                .sum::<f64>()
                / total,
            inner_min: parts.iter().map(|p| p.inner_min).min().unwrap_or(0),
            inner_max: parts.iter().map(|p| p.inner_max).max().unwrap_or(0),
            singular_shells: parts.iter().map(|p| p.singular_shells).sum(),
            zero_modes: parts.iter().map(|p| p.zero_modes).sum(),
            seconds: parts.iter().map(|p| p.seconds).sum(),
            condition_max: parts.iter().map(|p| p.condition_max).fold(0.0, f64::max),
            condition_checks: parts
                .iter()
                .flat_map(|p| p.condition_checks.iter().cloned())
                .collect(),
        };
        let mut rows = predict::rows(
            crate::estimate::method::Method::Laf,
            Some(m),
            &pair,
            factor,
            merged.seconds,
        );
        // The same flag as one run's (`predict::laf_warning`), so that a merge is identical to it.
        for e in &mut rows {
            e.warning = predict::laf_warning(network, first.kt_kn);
        }
        estimates.extend(rows);
        stats.push(merged);
    }
    Ok((estimates, stats))
}
