//! Where the bundled default scene runs from: the scene file in the working directory when run from the
//! repository, else the repository the binary was built from (its fixtures are not in the binary), else a
//! message saying how to run it.

use std::path::{Path, PathBuf};

use crate::report::scene::{Scene, SceneError};

/// The repository this binary was built from (it may have been moved or deleted since).
pub const BUILT_FROM: &str = env!("CARGO_MANIFEST_DIR");

/// The default scene for a run from `cwd`: `cwd/scenes/default.toml` if present (a user may have edited
/// it), else the bundled copy resolved against `cwd`, then against `built_from`; an error naming both
/// places and the two ways to run it when neither holds the fixtures.
pub fn default_scene(cwd: &Path, built_from: &Path) -> Result<Scene, SceneError> {
    let on_disk = cwd.join("scenes").join("default.toml");
    if on_disk.is_file() {
        return Scene::read(&on_disk);
    }
    // Parsing checks that every assembly exists (or is generated): the first root that parses holds them.
    for root in [cwd, built_from] {
        if let Ok(scene) = Scene::bundled_default(root) {
            return Ok(scene);
        }
    }
    Err(SceneError {
        path: PathBuf::from("<bundled scenes/default.toml>"),
        line: 0,
        message: format!(
            "the bundled default scene reads the bundled fixtures (fixtures/*), found neither under {} \
             nor in the repository this binary was built from ({}): run it from the repository root \
             (`cargo run --release -- report`), or give a scene with `--scene FILE`",
            cwd.display(),
            built_from.display()
        ),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Whether every assembly the scene reads exists under its resolved path (those it generates may not).
    fn assemblies_present(scene: &Scene) -> bool {
        scene.assemblies.iter().all(|a| {
            a.generate.is_some() || a.synth.is_some() || a.path.join("meta.json").is_file()
        })
    }

    #[test]
    fn from_elsewhere_the_build_repository_is_used() {
        let elsewhere = tempfile::tempdir().unwrap();
        let s = default_scene(elsewhere.path(), Path::new(BUILT_FROM)).unwrap();
        assert!(assemblies_present(&s));
        assert!(s.assemblies[0].path.starts_with(BUILT_FROM));
    }

    #[test]
    fn without_any_repository_the_message_says_how_to_run_it() {
        let elsewhere = tempfile::tempdir().unwrap();
        let gone = elsewhere.path().join("moved-away");
        let e = default_scene(elsewhere.path(), &gone).unwrap_err();
        assert!(e.message.contains("--scene"), "{}", e.message);
        assert!(e.message.contains("repository root"), "{}", e.message);
        assert!(e.message.contains("moved-away"), "{}", e.message);
    }

    #[test]
    fn a_scene_file_in_the_working_directory_wins() {
        let s = default_scene(Path::new(BUILT_FROM), Path::new("/nonexistent")).unwrap();
        assert!(s.source.ends_with("scenes/default.toml"));
        assert!(assemblies_present(&s));
    }
}
