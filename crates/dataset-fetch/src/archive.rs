//! Reading members out of a wheel (zip) or an sdist (gzip-compressed tar), with size caps
//! against a hostile archive.
//!
//! Nothing is extracted to disk: members are read into memory, and only those the caller's
//! [`Members`] wants. The tar reader streams ustar archives with GNU long names (`L` records)
//! or pax headers (`x` records, their `path` key), as Python's `tarfile` writes sdists.

use std::fs;
use std::io::{self, BufReader, Read};
use std::path::Path;

use crate::{Error, Result};

/// The two archive formats a Python package comes in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ArchiveKind {
    /// A zip (a wheel): first bytes `PK\x03\x04`.
    Zip,
    /// A gzip-compressed tar (an sdist): first bytes `\x1f\x8b`.
    TarGz,
}

impl ArchiveKind {
    /// The kind of the file at `path` from its first bytes; [`Error::UnknownArchive`] if it is
    /// neither.
    pub fn detect(path: &Path) -> Result<Self> {
        let mut file = fs::File::open(path).map_err(|source| Error::Open {
            path: path.to_path_buf(),
            source,
        })?;
        let mut magic = [0u8; 4];
        let got = file.read(&mut magic).map_err(|source| Error::Read {
            what: path.display().to_string(),
            source,
        })?;
        match &magic[..got] {
            [b'P', b'K', 3, 4] => Ok(ArchiveKind::Zip),
            [0x1f, 0x8b, ..] => Ok(ArchiveKind::TarGz),
            _ => Err(Error::UnknownArchive {
                path: path.to_path_buf(),
            }),
        }
    }
}

/// Caps of the tar reader, in bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TarLimits {
    /// Largest member read into memory.
    pub member_bytes: u64,
    /// Largest metadata record (GNU long name, pax header) read into memory.
    pub meta_bytes: u64,
}

/// The caller's choice of members during [`scan_zip`] and [`scan_tar_gz`].
pub trait Members {
    /// Whether member `name` (its full path in the archive) is wanted and not yet taken.
    fn wants(&mut self, name: &str) -> bool;
    /// Takes the bytes of the wanted member `name` (typically verifying them); an error stops
    /// the scan with that error.
    fn take(&mut self, name: &str, bytes: Vec<u8>) -> Result<()>;
    /// Whether every wanted member has been taken ([`scan_tar_gz`] stops there).
    fn complete(&self) -> bool;
}

/// Reads all of `r`, at most `limit` bytes: [`Error::TooLarge`] beyond, [`Error::Read`] on a
/// read error; `what` names the source in both.
pub fn read_limited(r: impl Read, limit: u64, what: &str) -> Result<Vec<u8>> {
    let mut bytes = Vec::new();
    r.take(limit + 1)
        .read_to_end(&mut bytes)
        .map_err(|source| Error::Read {
            what: what.to_string(),
            source,
        })?;
    if bytes.len() as u64 > limit {
        return Err(Error::TooLarge {
            what: what.to_string(),
            limit,
        });
    }
    Ok(bytes)
}

/// Opens the zip archive at `path` ([`Error::Open`], [`Error::NotZip`]).
pub fn open_zip(path: &Path) -> Result<zip::ZipArchive<fs::File>> {
    let file = fs::File::open(path).map_err(|source| Error::Open {
        path: path.to_path_buf(),
        source,
    })?;
    zip::ZipArchive::new(file).map_err(|e| Error::NotZip {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })
}

/// The bytes of member `member` (its full name) of `zip`, at most `limit`
/// ([`Error::ZipMember`] if it is missing or unreadable; the read as [`read_limited`] with
/// `what = "member <member>"`).
pub fn zip_member(
    zip: &mut zip::ZipArchive<fs::File>,
    member: &str,
    limit: u64,
) -> Result<Vec<u8>> {
    let entry = zip.by_name(member).map_err(|e| Error::ZipMember {
        member: member.to_string(),
        reason: e.to_string(),
    })?;
    read_limited(entry, limit, &format!("member {member}"))
}

/// Walks every entry of the zip at `path` in order and hands each wanted one to `members`
/// (read as [`read_limited`] with `what = "member <name>"`). A name that is not UTF-8 is never
/// wanted.
pub fn scan_zip(path: &Path, limit: u64, members: &mut dyn Members) -> Result<()> {
    let mut zip = open_zip(path)?;
    for index in 0..zip.len() {
        let mut entry = zip.by_index(index).map_err(|e| Error::ZipEntry {
            index,
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
        let Ok(name) = entry.name().map(|n| n.to_string()) else {
            continue;
        };
        if !members.wants(&name) {
            continue;
        }
        let bytes = read_limited(&mut entry, limit, &format!("member {name}"))?;
        members.take(&name, bytes)?;
    }
    Ok(())
}

/// Reads a NUL-terminated (or full) tar header field as text.
fn tar_str(field: &[u8]) -> String {
    let end = field.iter().position(|&b| b == 0).unwrap_or(field.len());
    String::from_utf8_lossy(&field[..end]).into_owned()
}

/// Parses an octal tar number (spaces / NULs allowed around it).
fn tar_octal(field: &[u8]) -> Option<u64> {
    let s = tar_str(field);
    let s = s.trim();
    if s.is_empty() {
        return Some(0);
    }
    u64::from_str_radix(s, 8).ok()
}

/// The `path` record of a pax extended header (`"<len> path=<value>\n"` records), if any.
fn pax_path(data: &[u8]) -> Option<String> {
    let mut rest = data;
    let mut path = None;
    while !rest.is_empty() {
        let sp = rest.iter().position(|&b| b == b' ')?;
        let len: usize = std::str::from_utf8(&rest[..sp]).ok()?.parse().ok()?;
        if len <= sp || len > rest.len() {
            return None;
        }
        let record = &rest[sp + 1..len];
        let record = record.strip_suffix(b"\n").unwrap_or(record);
        if let Some(v) = record.strip_prefix(b"path=") {
            path = Some(String::from_utf8_lossy(v).into_owned());
        }
        rest = &rest[len..];
    }
    path
}

/// The member name of a tar header: its `name` field, after the `prefix` field of a ustar header.
fn header_name(header: &[u8; 512]) -> String {
    let name = tar_str(&header[0..100]);
    let prefix = if &header[257..262] == b"ustar" {
        tar_str(&header[345..500])
    } else {
        String::new()
    };
    if prefix.is_empty() {
        name
    } else {
        format!("{prefix}/{name}")
    }
}

/// Streams the `.tar.gz` at `path` and hands each wanted regular file to `members`, stopping
/// once [`Members::complete`] or at the end of the archive; malformations are [`Error::Tar`]
/// naming the byte offset.
pub fn scan_tar_gz(path: &Path, limits: TarLimits, members: &mut dyn Members) -> Result<()> {
    let file = fs::File::open(path).map_err(|source| Error::Open {
        path: path.to_path_buf(),
        source,
    })?;
    let mut r = flate2::read::GzDecoder::new(BufReader::new(file));
    let bad = |what: String| Error::Tar {
        path: path.to_path_buf(),
        what,
    };
    let mut next_name: Option<String> = None;
    let mut header = [0u8; 512];
    let mut offset: u64 = 0;
    while !members.complete() {
        match r.read_exact(&mut header) {
            Ok(()) => {}
            Err(e) if e.kind() == io::ErrorKind::UnexpectedEof => break,
            Err(e) => return Err(bad(format!("cannot read the tar stream: {e}"))),
        }
        if header.iter().all(|&b| b == 0) {
            break;
        }
        let size = tar_octal(&header[124..136])
            .ok_or_else(|| bad(format!("tar header at byte {offset}: bad size field")))?;
        let padded = size.div_ceil(512) * 512;
        let typeflag = header[156];
        let name = header_name(&header);
        offset += 512;
        let mut body = (&mut r).take(padded);
        match typeflag {
            b'L' | b'x' => {
                if size > limits.meta_bytes {
                    return Err(bad(format!(
                        "tar metadata record of {size} bytes at byte {offset} (limit {})",
                        limits.meta_bytes
                    )));
                }
                let mut data = vec![0u8; size as usize];
                body.read_exact(&mut data)
                    .map_err(|e| bad(format!("truncated tar record at byte {offset}: {e}")))?;
                next_name = if typeflag == b'L' {
                    Some(tar_str(&data))
                } else {
                    pax_path(&data).or(next_name)
                };
            }
            b'0' | 0 | b'7' => {
                let name = next_name.take().unwrap_or(name);
                if members.wants(&name) {
                    if size > limits.member_bytes {
                        return Err(bad(format!(
                            "member {name} is larger than {} bytes",
                            limits.member_bytes
                        )));
                    }
                    let mut data = vec![0u8; size as usize];
                    body.read_exact(&mut data)
                        .map_err(|e| bad(format!("truncated member {name}: {e}")))?;
                    members.take(&name, data)?;
                }
            }
            _ => next_name = None,
        }
        io::copy(&mut body, &mut io::sink())
            .map_err(|e| bad(format!("cannot read the tar stream at byte {offset}: {e}")))?;
        offset += padded;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pax_path_reads_the_path_record() {
        let rec = b"29 path=a/very/long/name.txt\n";
        assert_eq!(rec.len(), 29);
        let mut data = b"20 mtime=1234567.89\n".to_vec();
        data.extend_from_slice(rec);
        assert_eq!(pax_path(&data).as_deref(), Some("a/very/long/name.txt"));
        assert_eq!(pax_path(b"99 path=x\n"), None);
    }

    #[test]
    fn octal_fields() {
        assert_eq!(tar_octal(b"0000644\0"), Some(0o644));
        assert_eq!(tar_octal(b"   \0"), Some(0));
        assert_eq!(tar_octal(b"9\0"), None);
    }

    #[test]
    fn read_limited_caps_the_size() {
        assert_eq!(read_limited(&b"abc"[..], 3, "x").unwrap(), b"abc");
        let e = read_limited(&b"abcd"[..], 3, "member m").unwrap_err();
        assert_eq!(e.to_string(), "member m is larger than 3 bytes");
    }

    #[test]
    fn unknown_archives_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("junk.bin");
        std::fs::write(&p, b"junk").unwrap();
        let e = ArchiveKind::detect(&p).unwrap_err().to_string();
        assert!(
            e.ends_with("junk.bin is neither a zip (wheel) nor a gzip tar (sdist)"),
            "{e}"
        );
        let e = open_zip(&p).unwrap_err().to_string();
        assert!(
            e.contains("junk.bin is not a readable zip archive: "),
            "{e}"
        );
    }
}
