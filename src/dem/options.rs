//! Which DEM engine, and its engine-specific probe switches as a typed struct that serialises to the
//! JSON map the probe cache keys were always made of.

use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};

use super::{DemError, Engine, liggghts::Liggghts, yade::Yade};

/// A DEM engine lafield can drive.
#[derive(
    Clone,
    Copy,
    Debug,
    PartialEq,
    Eq,
    PartialOrd,
    Ord,
    Hash,
    Serialize,
    Deserialize,
    clap::ValueEnum,
)]
#[serde(rename_all = "kebab-case")]
pub enum EngineKind {
    /// YADE (Debian package `yade`): frozen and prestressed probes, packing generation.
    Yade,
    /// LIGGGHTS (Debian package `liggghts`): prestressed probes of diagonal strain paths.
    Liggghts,
}

impl EngineKind {
    /// The name in cache file names, results and tables.
    pub fn name(self) -> &'static str {
        match self {
            EngineKind::Yade => "yade",
            EngineKind::Liggghts => "liggghts",
        }
    }

    /// The engine with its default settings (the one place a name becomes an engine).
    pub fn engine(self) -> Box<dyn Engine> {
        self.engine_with_mpi(1)
    }

    /// The engine, LIGGGHTS under `mpirun -np mpi` when `mpi > 1` (YADE ignores `mpi`).
    pub fn engine_with_mpi(self, mpi: usize) -> Box<dyn Engine> {
        match self {
            EngineKind::Yade => Box::new(Yade::default()),
            EngineKind::Liggghts => Box::new(Liggghts {
                mpi,
                ..Liggghts::default()
            }),
        }
    }
}

impl std::fmt::Display for EngineKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.name())
    }
}

/// What a YADE probe starts from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ProbeMode {
    /// The force-free frozen network (YADE's default when no mode is given).
    Frozen,
    /// The compressed equilibrium state with its contact forces.
    Prestress,
}

/// Engine-specific switches of a probe request, part of its cache key. Serialised as one flat JSON map:
/// `avoid_granular_ratcheting` (YADE), then `mode` (when prestressed), then the `--set` variables in the
/// order given, exactly the map requests were keyed by before this struct existed.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EngineOptions {
    /// YADE's `avoidGranularRatcheting` (absent for LIGGGHTS, which has no such switch; absent means on).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub avoid_granular_ratcheting: Option<bool>,
    /// YADE: what the probe starts from (absent: frozen).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mode: Option<ProbeMode>,
    /// The scripts' own numeric variables (`--set NAME=VALUE`: YADE `damping`; LIGGGHTS `damping`,
    /// `visc`, `dtfac`, `chunk`, `nramp`), in the order given.
    #[serde(flatten)]
    pub variables: Map<String, Value>,
}

impl EngineOptions {
    /// The default switches of an engine: YADE with `avoidGranularRatcheting` on; none for LIGGGHTS.
    pub fn defaults(engine: EngineKind) -> Self {
        Self {
            avoid_granular_ratcheting: (engine == EngineKind::Yade).then_some(true),
            ..Self::default()
        }
    }

    /// Whether YADE's `avoidGranularRatcheting` is on (the default when not given).
    pub fn avoid_granular_ratcheting(&self) -> bool {
        self.avoid_granular_ratcheting != Some(false)
    }

    /// Whether the probe starts from the prestressed state.
    pub fn prestress(&self) -> bool {
        self.mode == Some(ProbeMode::Prestress)
    }

    /// Sets a script variable; the typed switches cannot be set this way (they would be keyed twice).
    pub fn set(&mut self, name: &str, value: f64) -> Result<(), DemError> {
        if matches!(name, "avoid_granular_ratcheting" | "mode") {
            return Err(DemError::BadRequest(format!(
                "`{name}` is not a script variable: use --no-agr or --prestress"
            )));
        }
        self.variables.insert(name.to_string(), Value::from(value));
        Ok(())
    }

    /// The contact stiffness the recorded forces were made with (`--kn`), when given: part of the key,
    /// but not a script variable (it goes into the probed network's meta.json).
    pub fn kn(&self) -> Option<f64> {
        self.variables.get("kn").and_then(Value::as_f64)
    }

    /// The switches the engine's script is given: every one but `kn`, in key order.
    pub fn script_map(&self) -> Map<String, Value> {
        let mut map = self.to_map();
        map.remove("kn");
        map
    }

    /// Every switch as the flat JSON map it serialises to, in key order.
    pub fn to_map(&self) -> Map<String, Value> {
        match serde_json::to_value(self).expect("options serialise") {
            Value::Object(map) => map,
            _ => unreachable!("a struct serialises to a map"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The typed options serialise to the map the cache keys were made from (the order matters: the
    /// JSON map preserves insertion order).
    #[test]
    fn options_serialise_to_the_old_map() {
        let mut old = Map::new();
        old.insert("avoid_granular_ratcheting".into(), Value::Bool(false));
        old.insert("mode".into(), Value::from("prestress"));
        old.insert("damping".into(), serde_json::json!(0.3));
        let mut typed = EngineOptions::defaults(EngineKind::Yade);
        typed.avoid_granular_ratcheting = Some(false);
        typed.mode = Some(ProbeMode::Prestress);
        typed.set("damping", 0.3).unwrap();
        assert_eq!(
            serde_json::to_string(&typed).unwrap(),
            serde_json::to_string(&old).unwrap()
        );
        let back: EngineOptions = serde_json::from_value(Value::Object(old)).unwrap();
        assert_eq!(back, typed);
        assert_eq!(
            serde_json::to_string(&EngineOptions::defaults(EngineKind::Liggghts)).unwrap(),
            "{}"
        );
        assert!(typed.set("mode", 1.0).is_err());
    }
}
