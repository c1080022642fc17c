//! The method registry (`models::for_each_method!`) against what reads it: every entry builds
//! from its presets under its own name, and docs/methods.md documents every entry.

use burn::tensor::Device;
use models::MethodConfig;
use models::methods::{METHODS, REGISTRY};

/// Builds method `C` from its `tiny` preset and returns its name.
macro_rules! tiny_name {
    (() $($config:path => $label:literal, $table1:literal, [$($paper:tt)*];)*) => {
        vec![$({
            let cfg = <$config as MethodConfig>::preset("tiny").expect("tiny preset");
            cfg.validate().expect("valid tiny preset");
            let _ = cfg.init(&Device::flex()).expect("init");
            <$config as MethodConfig>::NAME
        }),*]
    };
}

#[test]
fn every_entry_builds_under_its_own_name_in_the_registry_order() {
    let names: Vec<&str> = models::for_each_method!(tiny_name!());
    assert_eq!(names, METHODS.to_vec());
    assert_eq!(names.len(), REGISTRY.len());
}

#[test]
fn every_method_of_the_registry_is_documented() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../docs/methods.md");
    let doc = std::fs::read_to_string(path).expect("docs/methods.md");
    for m in REGISTRY {
        assert!(doc.contains(&format!("`{}`", m.name)), "docs/methods.md does not name `{}`", m.name);
    }
}

#[test]
fn every_path_of_the_design_pages_block_table_exists() {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");
    let doc = std::fs::read_to_string(format!("{root}/docs/design.md")).expect("docs/design.md");
    let start = doc.find("### Where each block is").expect("the block table's heading");
    let section = &doc[start..];
    let section = &section[..section[4..].find("\n### ").map_or(section.len(), |e| e + 4)];
    let paths: Vec<&str> =
        section.split('`').skip(1).step_by(2).filter(|s| s.starts_with("crates/")).collect();
    assert!(paths.len() >= 15, "the table names {} paths", paths.len());
    for p in paths {
        assert!(
            std::path::Path::new(&format!("{root}/{p}")).exists(),
            "docs/design.md names `{p}`, which does not exist"
        );
    }
}
