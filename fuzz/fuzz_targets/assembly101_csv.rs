//! Assembly101's fine-grained CSV (`datasets::prepare::csv` and the AssemblyHands reader's
//! segment parsing): the fixture's `validation.csv` edited, then the whole reader run.
#![no_main]

use exo2egopose_fuzz::assemblyhands::{Fixture, write_fixture_upto};
use libfuzzer_sys::fuzz_target;
use std::sync::OnceLock;

fn fixture() -> &'static (Fixture, Vec<Vec<u8>>) {
    static F: OnceLock<(Fixture, Vec<Vec<u8>>)> = OnceLock::new();
    F.get_or_init(|| {
        let f = write_fixture_upto("fuzz-csv", 580);
        exo2egopose_fuzz::compact_json(&f.src.join("annotations"));
        let csv = std::fs::read(f.src.join("fine-grained-annotations/validation.csv")).expect("csv");
        (f, vec![csv])
    })
}

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = datasets::prepare::csv::parse_csv(std::path::Path::new("fuzz.csv"), text);
    }
    let (f, bases) = fixture();
    let Some((_, bytes)) = exo2egopose_fuzz::edit(data, bases) else { return };
    let path = f.src.join("fine-grained-annotations/validation.csv");
    std::fs::write(&path, &bytes).expect("write");
    let opts = datasets::prepare::assemblyhands::Options { exo_frames: Some(f.exo.clone()), ..Default::default() };
    let _ = datasets::prepare::assemblyhands::read(&f.src, &opts);
    std::fs::write(&path, &bases[0]).expect("restore");
});
