//! Fuzz target: the model directory's run configuration (`config.toml`:
//! `training::RunConfig::from_toml`, then `check`) must return `Ok` or a typed error.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = training::RunConfig::from_toml(text).and_then(|c| c.check());
    }
});
