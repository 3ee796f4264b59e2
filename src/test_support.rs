//! What the library's unit tests share: the bundled fixtures, read by name.

use std::path::{Path, PathBuf};

use crate::io::assembly::Assembly;
use crate::model::network::Network;

/// The directory of the bundled fixture `name`.
pub(crate) fn fixture_dir(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures")
        .join(name)
}

/// The bundled fixture `name` as an assembly.
pub(crate) fn fixture_assembly(name: &str) -> Assembly {
    Assembly::read(&fixture_dir(name)).unwrap_or_else(|e| panic!("fixture {name}: {e}"))
}

/// The contact network of the bundled fixture `name`.
pub(crate) fn fixture(name: &str) -> Network {
    Network::from_assembly(&fixture_assembly(name))
}
