//! The directory `yade_scripts/export.py` writes from a live YADE scene: an assembly directory
//! (`particles.csv`, `contacts.csv` with YADE's `cellDist` as the shift and forces/overlaps/kn/ks as extra
//! columns, `meta.json` with `O.cell.hSize`). Importing validates it with the reader and checks that the
//! listed contacts really carry one kn and one ks, as the model assumes.

use std::path::Path;

use serde_json::json;

use super::ImportError;
use crate::io::assembly::{Assembly, GapReport, MaxGap, ReadOptions};

/// Reads and checks an export directory; returns the assembly, the reader's gap report and what was
/// found of the stiffnesses (`kn`, `ks` ranges).
pub fn read(
    dir: &Path,
    max_gap: Option<f64>,
) -> Result<(Assembly, GapReport, serde_json::Value), ImportError> {
    let options = ReadOptions {
        max_gap: max_gap.map_or(MaxGap::Detect, MaxGap::Absolute),
        ..ReadOptions::default()
    };
    let (mut a, gaps) = Assembly::read_reporting(dir, options)?;
    let path = dir.join("contacts.csv");
    let mut found = serde_json::Map::new();
    for name in ["kn", "ks"] {
        let Some(c) = a.contact_extra.names.iter().position(|n| n == name) else {
            continue;
        };
        let values: Vec<f64> = a
            .contact_extra
            .rows
            .iter()
            .map(|r| r[c].parse::<f64>().unwrap_or(f64::NAN))
            .collect();
        let (lo, hi) = values
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &v| {
                (l.min(v), h.max(v))
            });
        if values.iter().any(|v| !v.is_finite()) {
            return Err(ImportError::Invalid {
                path,
                message: format!("column `{name}` holds a value that is not a finite number"),
            });
        }
        // One stiffness everywhere, to round-off (YADE's MatchMaker or per-radius materials both give
        // values equal to ~1e-12 when set up as docs/METHOD.md (DEM engines and their conventions) says).
        if hi > lo * (1.0 + 1e-9) {
            return Err(ImportError::Invalid {
                path,
                message: format!(
                    "`{name}` ranges from {lo} to {hi}: the model needs one {name} at every contact"
                ),
            });
        }
        found.insert(name.into(), json!(lo));
        if name == "kn" && !a.meta.contains_key("kn") {
            a.meta.insert("kn".into(), json!(lo));
        }
    }
    Ok((a, gaps, serde_json::Value::Object(found)))
}
