//! Fuzz target: the model directory's weights (`model.safetensors`:
//! `autoencoder::store::from_safetensors_bytes`, then `Autoencoder::from_st_file`, which
//! rebuilds the network from the embedded config) must return `Ok` or a typed error.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let path = Path::new("fuzz.safetensors");
    if let Ok(file) = autoencoder::store::from_safetensors_bytes(data, path) {
        let _ = autoencoder::Autoencoder::from_st_file(&file, path);
    }
});
