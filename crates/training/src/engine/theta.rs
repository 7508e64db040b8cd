//! The model's parameters as the engine's flat `theta`, and back.

use autoencoder::Autoencoder;

use crate::Result;

/// The model's parameters as one flat vector (the engine's `theta`), appended to `out` after
/// clearing it.
///
/// # Errors
/// Candle errors reading the variables.
pub fn read_theta(model: &Autoencoder, out: &mut Vec<f64>) -> Result<()> {
    out.clear();
    for p in model.params() {
        let (storage, layout) = p.var.as_tensor().storage_and_layout();
        match (&*storage, layout.contiguous_offsets()) {
            (candle_core::Storage::Cpu(candle_core::CpuStorage::F64(v)), Some((a, b))) => {
                out.extend_from_slice(&v[a..b]);
            }
            _ => {
                drop(storage);
                out.extend(p.var.as_tensor().flatten_all()?.to_vec1::<f64>()?);
            }
        }
    }
    Ok(())
}

/// Writes the flat `theta` back into the model's variables.
///
/// # Errors
/// Candle errors setting the variables.
///
/// # Panics
/// If `theta` does not have the model's parameter count (caller bug).
#[track_caller]
pub fn write_theta(model: &Autoencoder, theta: &[f64]) -> Result<()> {
    let total: usize = model.params().iter().map(|p| p.var.elem_count()).sum();
    assert_eq!(theta.len(), total, "write_theta: theta length");
    let mut off = 0;
    for p in model.params() {
        let n = p.var.elem_count();
        let t =
            candle_core::Tensor::from_slice(&theta[off..off + n], p.var.shape(), p.var.device())?;
        p.var.set(&t)?;
        off += n;
    }
    Ok(())
}
