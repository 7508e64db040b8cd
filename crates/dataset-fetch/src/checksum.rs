//! The committed SHA-256 manifest of a dataset and the hash itself.

use sha2::{Digest, Sha256};

/// A dataset's manifest: `sha256  relative/path` per line, as written by `sha256sum` (a leading
/// `*` of binary mode is ignored), with the label it is cited by (its path in the repository).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Manifest {
    text: &'static str,
    label: &'static str,
}

impl Manifest {
    /// The manifest of text `text`, cited as `label` (e.g. `datasets/lasa.sha256`).
    pub const fn new(text: &'static str, label: &'static str) -> Self {
        Self { text, label }
    }

    /// The manifest's text.
    pub fn text(&self) -> &'static str {
        self.text
    }

    /// The label the manifest is cited by.
    pub fn label(&self) -> &'static str {
        self.label
    }

    /// The committed lower-case hex SHA-256 of `rel_path`, if it is listed.
    pub fn expected(&self, rel_path: &str) -> Option<&'static str> {
        self.text.lines().find_map(|line| {
            let mut it = line.split_whitespace();
            let sum = it.next()?;
            let name = it.next()?.trim_start_matches('*');
            (name == rel_path).then_some(sum)
        })
    }

    /// `Ok(())` if `bytes` hash to the committed sum of `rel_path`, else
    /// `Err((expected, actual))`; a path absent from the manifest gives
    /// `expected = "<not listed in LABEL>"`.
    pub fn verify(&self, rel_path: &str, bytes: &[u8]) -> Result<(), (String, String)> {
        let actual = sha256_hex(bytes);
        match self.expected(rel_path) {
            Some(e) if e == actual => Ok(()),
            Some(e) => Err((e.to_string(), actual)),
            None => Err((format!("<not listed in {}>", self.label), actual)),
        }
    }

    /// [`Manifest::verify`] as a route failure: [`crate::Error::Checksum`] naming `what`.
    pub fn check(&self, rel_path: &str, what: &str, bytes: &[u8]) -> crate::Result<()> {
        self.verify(rel_path, bytes)
            .map_err(|(expected, actual)| crate::Error::Checksum {
                what: what.to_string(),
                expected,
                actual,
            })
    }
}

/// Lower-case hex SHA-256 of `bytes`.
pub fn sha256_hex(bytes: &[u8]) -> String {
    let digest = Sha256::digest(bytes);
    let mut s = String::with_capacity(64);
    for b in digest {
        s.push_str(&format!("{b:02x}"));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    const ABC: &str = "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad";

    #[test]
    fn sha256_of_known_input() {
        // Source: FIPS 180-2 example, SHA-256("abc").
        assert_eq!(sha256_hex(b"abc"), ABC);
    }

    #[test]
    fn manifest_lookup_and_verify() {
        let text: &'static str =
            Box::leak(format!("{ABC}  abc.txt\n{ABC} *sub/bin.dat\n").into_boxed_str());
        let m = Manifest::new(text, "datasets/x.sha256");
        assert_eq!(m.expected("abc.txt"), Some(ABC));
        assert_eq!(m.expected("sub/bin.dat"), Some(ABC));
        assert_eq!(m.expected("nope"), None);
        assert!(m.verify("abc.txt", b"abc").is_ok());
        let (e, a) = m.verify("abc.txt", b"abd").unwrap_err();
        assert_eq!((e.as_str(), a), (ABC, sha256_hex(b"abd")));
        let (e, _) = m.verify("nope", b"abc").unwrap_err();
        assert_eq!(e, "<not listed in datasets/x.sha256>");
        let msg = m
            .check("abc.txt", "member a/abc.txt", b"x")
            .unwrap_err()
            .to_string();
        assert!(
            msg.starts_with("member a/abc.txt: sha256 mismatch, expected "),
            "{msg}"
        );
    }
}
