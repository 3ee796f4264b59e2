//! The names of the estimators and of their two bases, one enum each, serialised to the strings the JSON
//! output, the report and the cache have always used.

use serde::{Deserialize, Serialize};

/// An estimator of the moduli (the `method` of a row).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// Uniform strain in closed form, isotropic and nearly monodisperse (Eq. 29).
    UniformAnalytical,
    /// The discrete uniform-strain field (U' = 0) summed over the actual contacts.
    Uniform,
    /// The exact global solution of the periodic fluctuations (Eq. 22).
    Exact,
    /// The exact solution of the prestressed problem (reference forces f⁰).
    ExactPrestressed,
    /// The local adjustment field of one shell order (Section 4).
    Laf,
}

impl Method {
    /// The name in tables, JSON and cache entries.
    pub fn name(self) -> &'static str {
        match self {
            Method::UniformAnalytical => "uniform-analytical",
            Method::Uniform => "uniform",
            Method::Exact => "exact",
            Method::ExactPrestressed => "exact-prestressed",
            Method::Laf => "laf",
        }
    }

    /// Whether it is a uniform-strain estimate (one value in both bases: ε is the field).
    pub fn is_uniform(self) -> bool {
        matches!(self, Method::UniformAnalytical | Method::Uniform)
    }
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // `pad`, not `write_str`: tables align the name with `{:<20}`.
        f.pad(self.name())
    }
}

/// How a field is turned into a stiffness: by the mean stress (Eq. 4) or by the energy (Eq. 15).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Basis {
    /// Stress-based (Eq. 4).
    Stress,
    /// Energy-based (Eq. 15).
    Energy,
}

impl Basis {
    /// Both bases, stress first (the order of every table).
    pub const BOTH: [Basis; 2] = [Basis::Stress, Basis::Energy];

    /// The name in tables, JSON and cache entries.
    pub fn name(self) -> &'static str {
        match self {
            Basis::Stress => "stress",
            Basis::Energy => "energy",
        }
    }
}

impl std::fmt::Display for Basis {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The serialised names are the strings of every existing JSON file and cache entry.
    #[test]
    fn names_serialise_as_before() {
        for m in [
            Method::UniformAnalytical,
            Method::Uniform,
            Method::Exact,
            Method::ExactPrestressed,
            Method::Laf,
        ] {
            assert_eq!(
                serde_json::to_string(&m).unwrap(),
                format!("\"{}\"", m.name())
            );
            let back: Method = serde_json::from_str(&format!("\"{m}\"")).unwrap();
            assert_eq!(back, m);
        }
        for b in Basis::BOTH {
            assert_eq!(
                serde_json::to_string(&b).unwrap(),
                format!("\"{}\"", b.name())
            );
        }
        assert_eq!(format!("{:<8}|", Basis::Stress), "stress  |");
    }
}
