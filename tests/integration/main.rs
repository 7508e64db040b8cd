//! Cross-crate integration tests on real LASA data (fetched and verified on first use).
//!
//! One test binary, one module per area (the ripgrep layout):
//! - `lasa`: every file parses, shapes and reference values from the files themselves;
//! - `pedmd`: polynomial eDMD on all 26 letters under the default protocol.
//! - `reproduce`: the main job on a small configuration (determinism, MCAP read-back).
//! - `cli`: the `kdmp` command line on a LASA letter, train -> fit -> generate -> eval.

mod cli;
mod lasa;
mod pedmd;
mod reproduce;
