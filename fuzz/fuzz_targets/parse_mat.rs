//! Fuzz target: `lasa::parse_mat` must return `Ok` or a typed error on any input, never panic.
//!
//! Two modes:
//! - default: a silent panic hook replaces libFuzzer's abort-on-panic hook, so panics that
//!   `parse_mat` contains (it wraps the `matrw` call in `catch_unwind`) become errors, and only
//!   a panic escaping `parse_mat` (libfuzzer-sys aborts on it) or a crash/OOM/timeout counts.
//!   This checks the library's contract.
//! - `LASA_FUZZ_STRICT=1`: libFuzzer's hook is kept, so any panic, even one contained inside
//!   `matrw`, aborts. This finds bugs in `matrw` itself (see the report in the crate docs).
#![no_main]

use std::sync::Once;

use libfuzzer_sys::fuzz_target;

static HOOK: Once = Once::new();

fuzz_target!(|data: &[u8]| {
    HOOK.call_once(|| {
        if std::env::var_os("LASA_FUZZ_STRICT").is_none() {
            std::panic::set_hook(Box::new(|_| {}));
        }
    });
    let _ = lasa::parse_mat(data, "fuzz.mat");
});
