//! Fuzz target: the CSV demo reader (`kdmp_cli::input::parse_trajectory` on a `.csv` name:
//! UTF-8 check, then `parse_csv`), with and without `--dt`, must return `Ok` or a typed error.
#![no_main]

use std::path::Path;

use kdmp_cli::input::{parse_trajectory, InputOptions};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let path = Path::new("fuzz.csv");
    let _ = parse_trajectory(data, path, &InputOptions::default());
    let with_dt = InputOptions {
        dt: Some(0.01),
        ..InputOptions::default()
    };
    let _ = parse_trajectory(data, path, &with_dt);
});
