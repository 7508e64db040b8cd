//! Cross-crate integration tests on real LASA data.
