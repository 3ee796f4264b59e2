//! The probe cache keys of the committed DEM results still match their file names: the typed engine
//! options serialise to the same JSON map the keys were made of (renaming a field or reordering the map
//! would silently orphan every recorded probe).

use lafield::dem;

#[test]
fn recorded_probes_are_found_under_their_keys() {
    let root = crate::common::root().join("fixtures");
    let mut checked = 0;
    for entry in std::fs::read_dir(&root).unwrap() {
        let dir = entry.unwrap().path();
        let probes = dir.join("probes");
        if !probes.is_dir() {
            continue;
        }
        let files = std::fs::read_dir(&probes)
            .unwrap()
            .filter(|e| {
                let p = e.as_ref().unwrap().path();
                p.extension().is_some_and(|x| x == "json")
            })
            .count();
        let recorded = dem::recorded(&dir).unwrap();
        // Every file is an intact entry (a checksum or parse failure would drop it).
        assert_eq!(recorded.len(), files, "{}", dir.display());
        let sha = dem::assembly_hash(&dir).unwrap();
        for r in &recorded {
            let path = dem::cache_path(&dir, r.engine.name(), &sha, &r.request);
            assert!(
                path.is_file(),
                "{}: no entry at {}",
                dir.display(),
                path.display()
            );
            let back = dem::read_cache(&path, &sha).expect("intact");
            assert_eq!(back.request, r.request);
            checked += 1;
        }
    }
    assert!(checked >= 5, "only {checked} recorded probes found");
}
