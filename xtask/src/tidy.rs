//! `cargo xtask tidy`: keeps `docs/architecture.md` true and the code within the workspace's
//! size and structure rules. Modelled on rust-analyzer's `xtask/src/tidy.rs`; run by
//! `cargo test -p xtask` (the `workspace_is_tidy` test) and by `cargo xtask tidy`.
//!
//! # The architecture doc
//! Every workspace crate's entry there states which workspace crates it may depend on and what
//! I/O it may do, and [`check`] compares that with the workspace as it is (`cargo metadata`, the
//! crates' sources). The entry of a crate is the section under its heading
//! (`` ### `crates/NAME` ``, or `` ### `xtask` `` / `` ### `tests` ``) and holds two machine-read
//! lines:
//!
//! ```text
//! **Depends on:** `koopman-linalg`, `metrics`.      (or: no workspace crate.)
//! **Kind:** library; **I/O:** files, processes.   (or: **Kind:** edge; **I/O:** none.)
//! ```
//!
//! Rules, each a [`Violation`]:
//! - every workspace package has an entry, and every entry names a package;
//! - a package's normal (non-dev) dependencies on workspace crates are exactly its `Depends on`
//!   list (dev-dependencies are free: tests may use anything);
//! - only `edge` packages (binaries and the task runner) depend on `anyhow`;
//! - a package's non-test sources use the filesystem (`std::fs`, `fs::`, `File::`, `OpenOptions`)
//!   only if its `I/O` includes `files`, and processes (`std::process`, `Command::new`) only if it
//!   includes `processes`. Non-test sources are the `.rs` files under the package's `src/` other
//!   than `tests.rs` and `*_tests.rs`, each read up to its first `#[cfg(test)]` line (test
//!   modules sit at the end of a file, the workspace's convention);
//! - no package's non-test sources change the process environment (`set_var(`, `remove_var(`:
//!   unsound while other threads may read it, and a library never owns the process), whatever
//!   its entry says.
//!
//! # The code rules
//! On every library and binary target, its non-test code as `code` reads it (test modules, in
//! the file or in their own, do not count; `tests/`, `benches/`, `examples/` are not read):
//! - a file has at most [`MAX_FILE_LINES`] lines outside `#[cfg(test)]` items;
//! - a function has at most [`MAX_FN_LINES`] lines, from its `fn` to its closing brace;
//! - no module circle: no modules of one crate that use each other, directly or through a chain
//!   (`use crate::..`, `super::..`, paths in code; `pub use` re-exports and `mod` declarations
//!   are not uses);
//! - every normal dependency is named by the code (a path or `use` starting with it); one used
//!   only by tests, benches or examples is a dev-dependency.
//!
//! The exceptions are [`ALLOWED`] (generated tables, SIMD twins and feature-alignment
//! dependencies only, each with its reason).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};

mod code;
mod source;
mod violation;

pub use code::{MAX_FILE_LINES, MAX_FN_LINES};
pub use violation::Violation;

/// Exceptions to the code rules, each with its reason: only generated tables, feature-alignment
/// dependencies and SIMD twins (a kernel written once per instruction set, kept side by side so that they can be read against
/// each other). Entries are `(rule, place, item, reason)`, with rule `file` (place: the file,
/// item: empty), `function` (place: the file, item: the function's name), `circle` (place: the
/// crate target, item: the circle's modules, sorted, joined by `, `) or `dependency` (place: the
/// package, item: the dependency as code names it). An entry that matches nothing is a violation.
pub const ALLOWED: &[(&str, &str, &str, &str)] = &[
    (
        "circle",
        "autoencoder",
        "kernels, kernels::avx2",
        "SIMD twins: `kernels` dispatches each kernel to its AVX2 twin in `kernels::avx2`, which \
         shares the generic kernel's types and scalar tail so that the two can be read side by side",
    ),
    (
        "dependency",
        "kdmp-py",
        "bytemuck",
        FEATURE_ALIGNMENT,
    ),
    (
        "dependency",
        "kdmp-py",
        "getrandom",
        FEATURE_ALIGNMENT,
    ),
    (
        "dependency",
        "kdmp-py",
        "libc",
        FEATURE_ALIGNMENT,
    ),
    (
        "dependency",
        "kdmp-py",
        "simd_adler32",
        FEATURE_ALIGNMENT,
    ),
    (
        "dependency",
        "kdmp-py",
        "syn",
        FEATURE_ALIGNMENT,
    ),
];

/// The reason of the feature-alignment entries of [`ALLOWED`].
const FEATURE_ALIGNMENT: &str =
    "feature alignment: declared only to switch on the features the other workspace members \
     switch on, so the wheel reuses the `cargo test --workspace` artefacts \
     (crates/kdmp-py/Cargo.toml, ci/check_features.py)";

/// What a crate's entry allows.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Entry {
    /// Workspace crates it may (and does) depend on.
    pub depends_on: BTreeSet<String>,
    /// `edge` (may use `anyhow`) or `library`.
    pub edge: bool,
    /// Allowed I/O: `files`, `processes`.
    pub io: BTreeSet<String>,
}

/// One package as the checks see it.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Package {
    /// Package name.
    pub name: String,
    /// Normal dependencies on workspace crates.
    pub workspace_deps: BTreeSet<String>,
    /// Normal dependencies outside the workspace.
    pub external_deps: BTreeSet<String>,
    /// I/O kinds its non-test sources use, with the first file and line of each.
    pub io_used: BTreeMap<String, String>,
    /// Every normal dependency as code names it (`candle_core`).
    pub dependency_idents: BTreeSet<String>,
    /// Its library and binary targets: label and root file.
    pub roots: Vec<(String, PathBuf)>,
    /// Every build-dependency as code names it: used only by the build script.
    pub build_dependency_idents: BTreeSet<String>,
    /// Its build script (`build.rs`), if it has one.
    pub build_script: Option<PathBuf>,
}

/// Parses the entries of `doc` (the text of `docs/architecture.md`).
///
/// # Errors
/// An entry without its two machine-read lines, or with an unknown kind or I/O word.
pub fn parse_entries(doc: &str) -> Result<BTreeMap<String, Entry>> {
    let mut out = BTreeMap::new();
    let mut current: Option<(String, Option<Entry>, bool)> = None;
    let finish = |cur: Option<(String, Option<Entry>, bool)>,
                  out: &mut BTreeMap<String, Entry>|
     -> Result<()> {
        if let Some((name, entry, kind_seen)) = cur {
            match (entry, kind_seen) {
                (Some(e), true) => {
                    out.insert(name, e);
                }
                _ => bail!(
                    "docs/architecture.md: the entry of `{name}` needs a `**Depends on:**` line and a \
                     `**Kind:** ...; **I/O:** ...` line"
                ),
            }
        }
        Ok(())
    };
    for line in doc.lines() {
        if let Some(rest) = line.strip_prefix("### `") {
            finish(current.take(), &mut out)?;
            let path = rest.trim_end_matches('`');
            let name = path.strip_prefix("crates/").unwrap_or(path);
            // The `tests/` member's package is `workspace-tests`.
            let name = if name == "tests" {
                "workspace-tests"
            } else {
                name
            };
            current = Some((name.to_string(), None, false));
            continue;
        }
        if line.starts_with("## ") {
            finish(current.take(), &mut out)?;
            continue;
        }
        let Some((name, entry, kind_seen)) = current.as_mut() else {
            continue;
        };
        if let Some(rest) = line.strip_prefix("**Depends on:**") {
            let deps = rest
                .split('`')
                .skip(1)
                .step_by(2)
                .map(str::to_string)
                .collect();
            entry.get_or_insert_with(Entry::default).depends_on = deps;
        } else if let Some(rest) = line.strip_prefix("**Kind:**") {
            let (kind, io) = rest
                .split_once("**I/O:**")
                .with_context(|| format!("`{name}`: `**Kind:** ...; **I/O:** ...` on one line"))?;
            let e = entry.get_or_insert_with(Entry::default);
            e.edge = match kind.trim().trim_end_matches(';').trim() {
                "edge" => true,
                "library" => false,
                other => bail!("`{name}`: kind `{other}` (want `library` or `edge`)"),
            };
            e.io = BTreeSet::new();
            for word in io.trim().trim_end_matches('.').split(',').map(str::trim) {
                match word {
                    "none" => {}
                    "files" | "processes" => {
                        e.io.insert(word.to_string());
                    }
                    other => bail!("`{name}`: I/O `{other}` (want files, processes or none)"),
                }
            }
            *kind_seen = true;
        }
    }
    finish(current.take(), &mut out)?;
    Ok(out)
}

/// The rules of the module docs, on parsed inputs.
pub fn violations(entries: &BTreeMap<String, Entry>, packages: &[Package]) -> Vec<Violation> {
    let mut out = Vec::new();
    let names: BTreeSet<&str> = packages.iter().map(|p| p.name.as_str()).collect();
    for name in entries.keys() {
        if !names.contains(name.as_str()) {
            out.push(Violation::UnknownEntry(name.clone()));
        }
    }
    for p in packages {
        let Some(e) = entries.get(&p.name) else {
            out.push(Violation::NoEntry(p.name.clone()));
            continue;
        };
        for d in p.workspace_deps.difference(&e.depends_on) {
            out.push(Violation::UndeclaredDependency {
                package: p.name.clone(),
                dependency: d.clone(),
            });
        }
        for d in e.depends_on.difference(&p.workspace_deps) {
            out.push(Violation::StaleDependency {
                package: p.name.clone(),
                dependency: d.clone(),
            });
        }
        if !e.edge && p.external_deps.contains("anyhow") {
            out.push(Violation::AnyhowInLibrary(p.name.clone()));
        }
        for (kind, at) in &p.io_used {
            if kind == ENVIRONMENT {
                out.push(Violation::EnvMutation {
                    package: p.name.clone(),
                    at: at.clone(),
                });
            } else if !e.io.contains(kind) {
                out.push(Violation::UndeclaredIo {
                    package: p.name.clone(),
                    kind: kind.clone(),
                    at: at.clone(),
                });
            }
        }
    }
    out
}

/// The pseudo I/O kind of a change of the process environment, which no package may do
/// ([`Violation::EnvMutation`], whatever its entry allows).
pub const ENVIRONMENT: &str = "environment";

/// The I/O kinds `source` (one file's text, up to its first `#[cfg(test)]`) uses: kind and line
/// (with [`ENVIRONMENT`] for `set_var` / `remove_var`).
pub fn io_in_source(source: &str) -> Vec<(&'static str, usize)> {
    const PATTERNS: [(&str, &str); 8] = [
        ("files", "std::fs"),
        ("files", "fs::"),
        ("files", "File::"),
        ("files", "OpenOptions"),
        ("processes", "std::process"),
        ("processes", "Command::new"),
        // Split so that this table does not match itself.
        (ENVIRONMENT, concat!("set", "_var(")),
        (ENVIRONMENT, concat!("remove", "_var(")),
    ];
    let mut out: Vec<(&'static str, usize)> = Vec::new();
    for (i, line) in source.lines().enumerate() {
        if line.trim_start().starts_with("#[cfg(test)]") {
            break;
        }
        // The process's own id (a unique temporary name) is no process I/O.
        let code = line
            .split("//")
            .next()
            .unwrap_or("")
            .replace("std::process::id()", "");
        for (kind, pat) in PATTERNS {
            if code.contains(pat) && !out.iter().any(|(k, _)| *k == kind) {
                out.push((kind, i + 1));
            }
        }
    }
    out
}

/// The workspace's packages from `cargo metadata`, with their sources scanned.
///
/// # Errors
/// `cargo metadata` failing, or unreadable sources.
pub fn workspace_packages(root: &Path) -> Result<Vec<Package>> {
    let out = std::process::Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()))
        .args([
            "metadata",
            "--format-version",
            "1",
            "--no-deps",
            "--offline",
        ])
        .current_dir(root)
        .output()
        .context("running `cargo metadata`")?;
    if !out.status.success() {
        bail!("cargo metadata: {}", String::from_utf8_lossy(&out.stderr));
    }
    let meta: serde_json::Value =
        serde_json::from_slice(&out.stdout).context("parsing `cargo metadata`")?;
    let pkgs = meta["packages"].as_array().context("metadata: packages")?;
    let members: BTreeSet<String> = pkgs
        .iter()
        .filter_map(|p| p["name"].as_str().map(str::to_string))
        .collect();
    let mut result = Vec::new();
    for p in pkgs {
        let name = p["name"].as_str().context("package name")?.to_string();
        let mut package = Package {
            name: name.clone(),
            ..Default::default()
        };
        for d in p["dependencies"].as_array().into_iter().flatten() {
            let dep = d["name"].as_str().context("dependency name")?.to_string();
            let ident = d["rename"].as_str().unwrap_or(&dep).replace('-', "_");
            match d["kind"].as_str() {
                None => {}
                Some("build") => {
                    package.build_dependency_idents.insert(ident);
                    continue;
                }
                Some(_) => continue, // dev-dependencies: tests may use anything
            }
            package.dependency_idents.insert(ident);
            if members.contains(&dep) {
                package.workspace_deps.insert(dep);
            } else {
                package.external_deps.insert(dep);
            }
        }
        package.roots = target_roots(p, &name)?;
        package.build_script = build_script(p)?;
        let manifest = PathBuf::from(p["manifest_path"].as_str().context("manifest path")?);
        let src = manifest.parent().context("manifest dir")?.join("src");
        let mut files = Vec::new();
        collect_rs(&src, &mut files)?;
        files.sort();
        for f in files {
            let fname = f.file_name().and_then(|s| s.to_str()).unwrap_or("");
            if fname == "tests.rs" || fname.ends_with("_tests.rs") {
                continue;
            }
            let text =
                std::fs::read_to_string(&f).with_context(|| format!("reading {}", f.display()))?;
            for (kind, line) in io_in_source(&text) {
                let rel = f.strip_prefix(root).unwrap_or(&f).display().to_string();
                package
                    .io_used
                    .entry(kind.to_string())
                    .or_insert_with(|| format!("{rel}:{line}"));
            }
        }
        result.push(package);
    }
    Ok(result)
}

/// The library and binary targets of package `p` (a `cargo metadata` package): label (the
/// package's name; for a binary, `NAME (bin BIN)`) and root file.
fn target_roots(p: &serde_json::Value, name: &str) -> Result<Vec<(String, PathBuf)>> {
    let mut out = Vec::new();
    for t in p["targets"].as_array().into_iter().flatten() {
        let kinds: Vec<&str> = t["kind"]
            .as_array()
            .into_iter()
            .flatten()
            .filter_map(|k| k.as_str())
            .collect();
        let src = PathBuf::from(t["src_path"].as_str().context("target src_path")?);
        if kinds.contains(&"bin") {
            let bin = t["name"].as_str().unwrap_or("?");
            out.push((format!("{name} (bin {bin})"), src));
        } else if kinds.iter().any(|k| LIBRARY_KINDS.contains(k)) {
            out.push((name.to_string(), src));
        }
    }
    Ok(out)
}

/// The package's build script (its `custom-build` target), if any.
fn build_script(p: &serde_json::Value) -> Result<Option<PathBuf>> {
    for t in p["targets"].as_array().into_iter().flatten() {
        if t["kind"]
            .as_array()
            .into_iter()
            .flatten()
            .any(|k| k == "custom-build")
        {
            let src = t["src_path"].as_str().context("build script src_path")?;
            return Ok(Some(PathBuf::from(src)));
        }
    }
    Ok(None)
}

fn collect_rs(dir: &Path, out: &mut Vec<PathBuf>) -> Result<()> {
    if !dir.is_dir() {
        return Ok(());
    }
    for e in std::fs::read_dir(dir).with_context(|| format!("listing {}", dir.display()))? {
        let path = e?.path();
        if path.is_dir() {
            collect_rs(&path, out)?;
        } else if path.extension().is_some_and(|x| x == "rs") {
            out.push(path);
        }
    }
    Ok(())
}

/// Target kinds read as a library.
const LIBRARY_KINDS: [&str; 6] = ["lib", "rlib", "dylib", "cdylib", "staticlib", "proc-macro"];

/// The code rules (the `code` module) on every package: file and function length, module circles, unused
/// dependencies, before the allowlists.
///
/// # Errors
/// A module file that cannot be read.
pub fn code_violations(root: &Path, packages: &[Package]) -> Result<Vec<Violation>> {
    let mut out = Vec::new();
    for p in packages {
        let mut targets = Vec::new();
        for (label, file) in &p.roots {
            let t = code::load_from_disk(root, label, file).map_err(anyhow::Error::msg)?;
            out.extend(code::length_violations(&t));
            out.extend(code::module_circles(&t));
            targets.push(t);
        }
        out.extend(code::unused_dependencies(
            &p.name,
            &p.dependency_idents,
            &targets,
        ));
        // Build-dependencies serve the build script alone: without one, each is unused.
        let build = match &p.build_script {
            Some(file) => {
                vec![
                    code::load_from_disk(root, &format!("{} (build script)", p.name), file)
                        .map_err(anyhow::Error::msg)?,
                ]
            }
            None => Vec::new(),
        };
        out.extend(code::unused_dependencies(
            &p.name,
            &p.build_dependency_idents,
            &build,
        ));
    }
    // A file shared by two targets (a binary including the library's modules) reports once.
    let mut seen = Vec::new();
    out.retain(|v| {
        let new = !seen.contains(v);
        seen.push(v.clone());
        new
    });
    Ok(out)
}

/// `found` without the violations [`ALLOWED`] lists, plus one
/// [`Violation::StaleAllowance`] per entry that matches nothing.
pub fn apply_allowlists(
    found: Vec<Violation>,
    allowed: &[(&str, &str, &str, &str)],
) -> Vec<Violation> {
    let lists: Vec<(&'static str, (&str, &str, &str))> = allowed
        .iter()
        .map(|&(r, p, i, _)| ("ALLOWED", (r, p, i)))
        .collect();
    let mut used = vec![false; lists.len()];
    let mut out: Vec<Violation> = found
        .into_iter()
        .filter(|v| {
            let Some((rule, place, item)) = v.key() else {
                return true;
            };
            let hit = lists
                .iter()
                .position(|(_, (r, p, i))| *r == rule && *p == place && *i == item);
            if let Some(k) = hit {
                used[k] = true;
            }
            hit.is_none()
        })
        .collect();
    for ((list, (r, p, i)), u) in lists.iter().zip(used) {
        if !u {
            out.push(Violation::StaleAllowance {
                list,
                key: (r.to_string(), p.to_string(), i.to_string()),
            });
        }
    }
    out
}

/// Every violation in the workspace at `root`: against its `docs/architecture.md`, and of the
/// code rules after the allowlists.
///
/// # Errors
/// The doc unreadable or malformed, `cargo metadata` failing, or unreadable sources.
pub fn check(root: &Path) -> Result<Vec<Violation>> {
    let doc_path = root.join("docs/architecture.md");
    let doc = std::fs::read_to_string(&doc_path)
        .with_context(|| format!("reading {}", doc_path.display()))?;
    let entries = parse_entries(&doc)?;
    let packages = workspace_packages(root)?;
    let mut out = violations(&entries, &packages);
    let code = code_violations(root, &packages)?;
    out.extend(apply_allowlists(code, ALLOWED));
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn workspace_is_tidy() {
        let v = check(&crate::reproduce::workspace_root()).expect("tidy check");
        assert!(
            v.is_empty(),
            "cargo xtask tidy:\n{}",
            v.iter()
                .map(|v| format!("- {v}"))
                .collect::<Vec<_>>()
                .join("\n")
        );
    }

    const DOC: &str = "# Architecture\n\n## Code map\n\n### `crates/alpha`\nOwns a.\n\
        **Depends on:** no workspace crate.\n**Kind:** library; **I/O:** none.\n\n\
        ### `crates/beta`\n**Depends on:** `alpha`.\n**Kind:** library; **I/O:** files.\n\n\
        ### `xtask`\n**Depends on:** `alpha`, `beta`.\n**Kind:** edge; **I/O:** files, processes.\n\n\
        ## Invariants\nprose\n";

    fn pkg(name: &str, ws: &[&str], ext: &[&str], io: &[&str]) -> Package {
        Package {
            name: name.into(),
            workspace_deps: ws.iter().map(|s| s.to_string()).collect(),
            external_deps: ext.iter().map(|s| s.to_string()).collect(),
            io_used: io
                .iter()
                .map(|k| (k.to_string(), "src/lib.rs:1".into()))
                .collect(),
            ..Default::default()
        }
    }

    #[test]
    fn parses_entries() {
        let e = parse_entries(DOC).unwrap();
        assert_eq!(e.len(), 3);
        assert!(e["alpha"].depends_on.is_empty() && !e["alpha"].edge && e["alpha"].io.is_empty());
        assert_eq!(e["xtask"].depends_on.len(), 2);
        assert!(e["xtask"].edge && e["xtask"].io.contains("processes"));
        assert!(parse_entries("### `crates/x`\n**Depends on:** `y`.\n").is_err());
        assert!(parse_entries(
            "### `crates/x`\n**Depends on:** .\n**Kind:** odd; **I/O:** none.\n"
        )
        .is_err());
    }

    #[test]
    fn every_rule_fires() {
        let e = parse_entries(DOC).unwrap();
        let ok = [
            pkg("alpha", &[], &["faer"], &[]),
            pkg("beta", &["alpha"], &[], &["files"]),
            pkg(
                "xtask",
                &["alpha", "beta"],
                &["anyhow"],
                &["files", "processes"],
            ),
        ];
        assert_eq!(violations(&e, &ok), vec![]);
        let bad = [
            pkg("alpha", &["beta"], &["anyhow"], &["processes"]),
            pkg("beta", &[], &[], &["files"]),
            pkg("gamma", &[], &[], &[]),
        ];
        let v = violations(&e, &bad);
        for want in [
            Violation::UnknownEntry("xtask".into()),
            Violation::UndeclaredDependency {
                package: "alpha".into(),
                dependency: "beta".into(),
            },
            Violation::AnyhowInLibrary("alpha".into()),
            Violation::UndeclaredIo {
                package: "alpha".into(),
                kind: "processes".into(),
                at: "src/lib.rs:1".into(),
            },
            Violation::StaleDependency {
                package: "beta".into(),
                dependency: "alpha".into(),
            },
            Violation::NoEntry("gamma".into()),
        ] {
            assert!(v.contains(&want), "{want} not reported: {v:?}");
        }
        assert_eq!(v.len(), 6);
    }

    #[test]
    fn an_unused_build_dependency_fires() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("lib.rs"), "pub fn f() {}\n").unwrap();
        std::fs::write(
            dir.path().join("build.rs"),
            "fn main() { cc::Build::new(); }\n",
        )
        .unwrap();
        let mut p = pkg("alpha", &[], &[], &[]);
        p.roots = vec![("alpha".into(), "lib.rs".into())];
        p.build_dependency_idents = ["cc".to_string(), "syn".to_string()].into();
        let unused = |p: &Package| code_violations(dir.path(), std::slice::from_ref(p)).unwrap();
        let want = |d: &str| Violation::UnusedDependency {
            package: "alpha".into(),
            dependency: d.into(),
        };
        // Without a build script every build-dependency is unused; with one, those it names.
        assert_eq!(unused(&p), vec![want("cc"), want("syn")]);
        p.build_script = Some("build.rs".into());
        assert_eq!(unused(&p), vec![want("syn")]);
    }

    #[test]
    fn finds_io_outside_tests_and_comments() {
        let src = "use std::fs;\n// std::process in a comment\nfn f() {}\n#[cfg(test)]\nmod tests { use std::process::Command; }\n";
        assert_eq!(io_in_source(src), vec![("files", 1)]);
        assert_eq!(
            io_in_source("let c = Command::new(\"pip\");"),
            vec![("processes", 1)]
        );
        assert_eq!(io_in_source("let pid = std::process::id();"), vec![]);
        assert_eq!(
            io_in_source("let id = std::process::id(); std::process::exit(1);"),
            vec![("processes", 1)]
        );
    }

    #[test]
    fn an_environment_change_fires_in_any_package() {
        let src = "// set_var( in a comment\nfn f() {\n    std::env::set_var(\"RAYON_NUM_THREADS\", \"1\");\n}\n";
        assert_eq!(io_in_source(src), vec![(ENVIRONMENT, 3)]);
        assert_eq!(
            io_in_source("unsafe { env::remove_var(\"X\") }"),
            vec![(ENVIRONMENT, 1)]
        );
        let in_test =
            "fn f() {}\n#[cfg(test)]\nmod t { fn g() { std::env::set_var(\"A\", \"1\"); } }\n";
        assert_eq!(io_in_source(in_test), vec![]);
        // A library and an edge package alike (no entry can allow it).
        let e = parse_entries(DOC).unwrap();
        let library = pkg("alpha", &[], &[], &[]);
        let edge = pkg(
            "xtask",
            &["alpha", "beta"],
            &["anyhow"],
            &["files", "processes"],
        );
        for mut p in [library, edge] {
            p.io_used.insert(ENVIRONMENT.into(), "src/lib.rs:3".into());
            let want = Violation::EnvMutation {
                package: p.name.clone(),
                at: "src/lib.rs:3".into(),
            };
            let v = violations(&e, std::slice::from_ref(&p));
            assert!(v.contains(&want), "{}: {v:?}", p.name);
            assert!(
                !v.iter()
                    .any(|x| matches!(x, Violation::UndeclaredIo { .. })),
                "{v:?}"
            );
        }
    }

    #[test]
    fn allowlists_remove_their_violations_and_stale_entries_fire() {
        let long = Violation::LongFile {
            file: "a.rs".into(),
            lines: 900,
            limit: MAX_FILE_LINES,
        };
        let dep = Violation::UnusedDependency {
            package: "p".into(),
            dependency: "d".into(),
        };
        let out = apply_allowlists(
            vec![long, dep.clone()],
            &[
                ("file", "a.rs", "", "a generated table"),
                ("function", "b.rs", "f", "a SIMD twin"),
            ],
        );
        assert_eq!(
            out,
            vec![
                dep,
                Violation::StaleAllowance {
                    list: "ALLOWED",
                    key: ("function".into(), "b.rs".into(), "f".into()),
                },
            ]
        );
        assert!(
            ALLOWED.iter().all(|e| !e.3.trim().is_empty()),
            "every exception has a reason"
        );
    }
}
