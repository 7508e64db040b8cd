//! Committed SHA-256 sums of the 30 files (`datasets/lasa.sha256`, embedded at compile time).

use dataset_fetch::Manifest;

/// The text of `datasets/lasa.sha256` (`sha256  Name.mat` per line, as written by `sha256sum`).
pub const SHA256_FILE: &str = include_str!("../../../datasets/lasa.sha256");

/// [`SHA256_FILE`] as the manifest the fetch routes check members against.
pub(crate) const MANIFEST: Manifest = Manifest::new(SHA256_FILE, "datasets/lasa.sha256");

/// The committed lower-case hex SHA-256 of `file_name` (e.g. `"Angle.mat"`), if it is listed.
pub fn expected_sha256(file_name: &str) -> Option<&'static str> {
    MANIFEST.expected(file_name)
}

/// Lower-case hex SHA-256 of `bytes`.
pub fn sha256_hex(bytes: &[u8]) -> String {
    dataset_fetch::sha256_hex(bytes)
}

/// `Ok(())` if `bytes` hash to the committed sum of `file_name`, else `Err((expected, actual))`.
/// A file name absent from the sum file gives `expected = "<not listed in datasets/lasa.sha256>"`.
pub(crate) fn verify(file_name: &str, bytes: &[u8]) -> Result<(), (String, String)> {
    MANIFEST.verify(file_name, bytes)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::SHAPE_NAMES;

    #[test]
    fn every_shape_has_a_sum() {
        for n in SHAPE_NAMES {
            let s = expected_sha256(&format!("{n}.mat")).expect("listed");
            assert_eq!(s.len(), 64);
            assert!(s
                .bytes()
                .all(|c| c.is_ascii_hexdigit() && !c.is_ascii_uppercase()));
        }
        assert_eq!(SHA256_FILE.lines().count(), 30);
        assert_eq!(expected_sha256("Nope.mat"), None);
    }

    #[test]
    fn sha256_of_known_input() {
        // Source: FIPS 180-2 example, SHA-256("abc").
        assert_eq!(
            sha256_hex(b"abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
    }
}
