//! Committed SHA-256 sums of the 20 clips (`datasets/mocap.sha256`, embedded at compile time).

use dataset_fetch::Manifest;

/// The text of `datasets/mocap.sha256` (`sha256  relative/path.txt` per line, as written by
/// `sha256sum` run inside the motions folder).
pub const SHA256_FILE: &str = include_str!("../../../datasets/mocap.sha256");

/// [`SHA256_FILE`] as the manifest the fetch routes check clips against.
pub(crate) const MANIFEST: Manifest = Manifest::new(SHA256_FILE, "datasets/mocap.sha256");

/// The committed lower-case hex SHA-256 of the clip file `rel_path` (e.g.
/// `"humanoid3d_walk.txt"` or `"walker/0walk_forward.txt"`), if it is listed.
pub fn expected_sha256(rel_path: &str) -> Option<&'static str> {
    MANIFEST.expected(rel_path)
}

/// Lower-case hex SHA-256 of `bytes`.
pub fn sha256_hex(bytes: &[u8]) -> String {
    dataset_fetch::sha256_hex(bytes)
}

/// `Ok(())` if `bytes` hash to the committed sum of `rel_path`, else `Err((expected, actual))`.
pub(crate) fn verify(rel_path: &str, bytes: &[u8]) -> Result<(), (String, String)> {
    MANIFEST.verify(rel_path, bytes)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{clip_file, CLIP_NAMES};

    #[test]
    fn every_clip_has_a_sum_and_nothing_else_is_listed() {
        for n in CLIP_NAMES {
            let s = expected_sha256(&clip_file(n)).expect("listed");
            assert_eq!(s.len(), 64);
            assert!(s
                .bytes()
                .all(|c| c.is_ascii_hexdigit() && !c.is_ascii_uppercase()));
        }
        assert_eq!(SHA256_FILE.lines().count(), CLIP_NAMES.len());
        assert_eq!(expected_sha256("laikago_walk.txt"), None);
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
