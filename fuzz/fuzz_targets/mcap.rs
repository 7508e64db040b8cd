//! Fuzz target: the MCAP demo reader (`kdmp_cli::input::parse_trajectory` on a `.mcap` name),
//! channel `/demo`, field `x`, time field `t` and then `log_time`, must return `Ok` or a typed
//! error.
#![no_main]

use std::path::Path;

use kdmp_cli::input::{parse_trajectory, InputOptions};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let path = Path::new("fuzz.mcap");
    for time_field in ["t", "log_time"] {
        let options = InputOptions {
            channel: Some("/demo".into()),
            time_field: time_field.into(),
            ..InputOptions::default()
        };
        let _ = parse_trajectory(data, path, &options);
    }
});
