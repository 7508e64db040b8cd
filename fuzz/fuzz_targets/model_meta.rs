//! Fuzz target: the model directory's metadata reader (`kdmp_model::ModelMeta::from_json`,
//! `kdmp.json`) must return `Ok` or a typed error.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = kdmp_model::ModelMeta::from_json(text, Path::new("fuzz-model"));
    }
});
