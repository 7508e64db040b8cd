//! Rust errors as Python exceptions, and the panic guard of every entry point.

use std::panic::{catch_unwind, AssertUnwindSafe};

use pyo3::exceptions::{
    PyFileExistsError, PyFileNotFoundError, PyFloatingPointError, PyOSError, PyRuntimeError,
    PyTypeError, PyValueError,
};
use pyo3::{create_exception, PyErr, PyResult};

create_exception!(
    kdmp,
    KdmpError,
    PyRuntimeError,
    "A failure inside kdmp that is not the caller's input (a numerical failure of a fit, an \
     internal error). Bad input raises `ValueError` (or `TypeError` for an object that is not an \
     array), file problems `OSError`."
);

/// The Python exception for a `kdmp_model` error, with its one-line message:
/// `FileNotFoundError` / `OSError` for unreadable or unwritable files, `FloatingPointError` for a
/// diverged rollout, `ValueError` for the rest of the input the user can fix
/// ([`kdmp_model::Error::is_caller_error`], what the CLI exits with code 2 for: shapes,
/// dimensions, lengths, options, the model directory, the run configuration), [`KdmpError`] (a
/// `RuntimeError`) for the rest.
pub(crate) fn to_py(e: &kdmp_model::Error) -> PyErr {
    use kdmp_model::Error;
    let msg = e.to_string();
    match e {
        Error::Read { source, .. } if source.kind() == std::io::ErrorKind::NotFound => {
            PyFileNotFoundError::new_err(msg)
        }
        Error::Read { .. } | Error::Write { .. } => PyOSError::new_err(msg),
        Error::Diverged { .. } => PyFloatingPointError::new_err(msg),
        _ if e.is_caller_error() => PyValueError::new_err(msg),
        _ => KdmpError::new_err(msg),
    }
}

/// A `lasa` error as a Python exception: an unknown shape name is a `ValueError`, a missing or
/// unfetchable file an `OSError`, a corrupt file (checksum, MAT format) a [`KdmpError`].
pub(crate) fn lasa_to_py(e: &lasa::Error) -> PyErr {
    let msg = e.to_string();
    match e {
        lasa::Error::UnknownShape { .. } => PyValueError::new_err(msg),
        lasa::Error::Io { .. } | lasa::Error::MissingFile { .. } | lasa::Error::Fetch(_) => {
            PyOSError::new_err(msg)
        }
        _ => KdmpError::new_err(msg),
    }
}

/// `ValueError(msg)`.
pub(crate) fn value(msg: impl Into<String>) -> PyErr {
    PyValueError::new_err(msg.into())
}

/// `TypeError(msg)`.
pub(crate) fn type_err(msg: impl Into<String>) -> PyErr {
    PyTypeError::new_err(msg.into())
}

/// `FileExistsError(msg)`.
pub(crate) fn exists(msg: impl Into<String>) -> PyErr {
    PyFileExistsError::new_err(msg.into())
}

/// Runs `f`, turning a panic into a [`KdmpError`] (so a bug raises a Python exception naming it
/// instead of `pyo3_runtime.PanicException`, which derives from `BaseException` and escapes
/// `except Exception`).
pub(crate) fn guard<T>(f: impl FnOnce() -> PyResult<T>) -> PyResult<T> {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(r) => r,
        Err(payload) => {
            let what = payload
                .downcast_ref::<&str>()
                .map(|s| (*s).to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "a panic without a message".into());
            Err(KdmpError::new_err(format!(
                "internal error (a bug in kdmp, please report it): {what}"
            )))
        }
    }
}
