//! Fuzz target: the MCAP demo reader (`kdmp_cli::input::parse_trajectory` on a `.mcap` name),
//! channel `/demo`, field `x`, time field `t` and then `log_time`, must return `Ok` or a typed
//! error.
//!
//! As in `parse_mat`: by default a silent panic hook replaces libFuzzer's abort-on-panic hook,
//! so a panic that `parse_mcap` contains (it wraps the `mcap` crate in `catch_unwind`: mcap 0.26
//! underflows a chunk's remaining size on some malformed chunks) is the error it becomes, and
//! only a panic escaping the reader (libfuzzer-sys aborts on it), a crash, an OOM or a timeout
//! counts. `KDMP_FUZZ_STRICT=1` keeps libFuzzer's hook, which finds the panics inside `mcap`.
#![no_main]

use std::path::Path;
use std::sync::Once;

use kdmp_cli::input::{parse_trajectory, InputOptions};
use libfuzzer_sys::fuzz_target;

static HOOK: Once = Once::new();

fuzz_target!(|data: &[u8]| {
    HOOK.call_once(|| {
        if std::env::var_os("KDMP_FUZZ_STRICT").is_none() {
            std::panic::set_hook(Box::new(|_| {}));
        }
    });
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
