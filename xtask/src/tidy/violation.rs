//! What `cargo xtask tidy` reports.

use std::fmt;

/// A way the workspace breaks a rule of `cargo xtask tidy`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Violation {
    /// A workspace package without an entry.
    NoEntry(String),
    /// An entry naming no workspace package.
    UnknownEntry(String),
    /// A dependency the entry does not list.
    UndeclaredDependency {
        /// The package.
        package: String,
        /// The workspace crate it depends on.
        dependency: String,
    },
    /// A listed dependency the package does not have (the doc is stale).
    StaleDependency {
        /// The package.
        package: String,
        /// The workspace crate the entry lists.
        dependency: String,
    },
    /// `anyhow` in a library.
    AnyhowInLibrary(String),
    /// I/O of a kind the entry does not allow.
    UndeclaredIo {
        /// The package.
        package: String,
        /// `files` or `processes`.
        kind: String,
        /// Where (`path:line`).
        at: String,
    },
    /// A change of the process environment (`std::env::set_var`, `remove_var`) in non-test code:
    /// unsound while other threads may read it, and a library never owns the process.
    EnvMutation {
        /// The package.
        package: String,
        /// Where (`path:line`).
        at: String,
    },
    /// A file with more non-test lines than allowed.
    LongFile {
        /// The file.
        file: String,
        /// Its non-test lines.
        lines: usize,
        /// The most allowed.
        limit: usize,
    },
    /// A function with more lines than allowed.
    LongFunction {
        /// The file.
        file: String,
        /// The function's name.
        function: String,
        /// The line of its `fn`.
        line: usize,
        /// Its lines.
        lines: usize,
        /// The most allowed.
        limit: usize,
    },
    /// Modules of one crate that depend on each other, directly or through a chain.
    ModuleCircle {
        /// The crate target (`training`, `kdmp-cli (bin kdmp)`).
        target: String,
        /// Every module of the strongly connected set, sorted.
        members: Vec<String>,
        /// One cycle through the first member: `a`, `b`, ..., `a`.
        cycle: Vec<String>,
        /// Where each step of the cycle is made (`path:line`).
        at: Vec<String>,
    },
    /// A normal dependency the package's non-test code never names.
    UnusedDependency {
        /// The package.
        package: String,
        /// The dependency as code names it (`candle_core`).
        dependency: String,
    },
    /// An allowlist entry that matches no violation (remove it).
    StaleAllowance {
        /// `ALLOWED`.
        list: &'static str,
        /// The entry's rule, place and item.
        key: (String, String, String),
    },
}

impl Violation {
    /// The rule, place and item an allowlist entry names (`None`: no allowlist for this rule).
    pub fn key(&self) -> Option<(&'static str, String, String)> {
        Some(match self {
            Violation::LongFile { file, .. } => ("file", file.clone(), String::new()),
            Violation::LongFunction { file, function, .. } => {
                ("function", file.clone(), function.clone())
            }
            Violation::ModuleCircle {
                target, members, ..
            } => ("circle", target.clone(), members.join(", ")),
            Violation::UnusedDependency {
                package,
                dependency,
            } => ("dependency", package.clone(), dependency.clone()),
            _ => return None,
        })
    }
}

impl fmt::Display for Violation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Violation::NoEntry(p) => write!(f, "{p}: no entry in docs/architecture.md"),
            Violation::UnknownEntry(p) => {
                write!(f, "docs/architecture.md has an entry for `{p}`, which is no workspace package")
            }
            Violation::UndeclaredDependency { package, dependency } => write!(
                f,
                "{package} depends on {dependency}, which its architecture entry does not allow"
            ),
            Violation::StaleDependency { package, dependency } => write!(
                f,
                "{package}'s architecture entry lists {dependency}, but {package} does not depend on it"
            ),
            Violation::AnyhowInLibrary(p) => {
                write!(f, "{p} is a library and depends on anyhow (typed errors only)")
            }
            Violation::UndeclaredIo { package, kind, at } => write!(
                f,
                "{package} does {kind} I/O at {at}, which its architecture entry does not allow"
            ),
            Violation::EnvMutation { package, at } => write!(
                f,
                "{package} changes the process environment at {at} (set_var/remove_var: unsound \
                 with other threads running; pass the value as a parameter instead)"
            ),
            Violation::LongFile { file, lines, limit } => write!(
                f,
                "{file}: {lines} lines of non-test code (at most {limit})"
            ),
            Violation::LongFunction {
                file,
                function,
                line,
                lines,
                limit,
            } => write!(f, "{file}:{line}: fn {function} has {lines} lines (at most {limit})"),
            Violation::ModuleCircle {
                target,
                members,
                cycle,
                at,
            } => write!(
                f,
                "{target}: module circle {} (steps at {}; all of: {})",
                cycle.join(" -> "),
                at.join(", "),
                members.join(", ")
            ),
            Violation::UnusedDependency {
                package,
                dependency,
            } => write!(
                f,
                "{package} declares the dependency {dependency} and its non-test code never names it"
            ),
            Violation::StaleAllowance { list, key } => write!(
                f,
                "tidy.rs {list} entry ({:?}, {:?}, {:?}) matches no violation: remove it",
                key.0, key.1, key.2
            ),
        }
    }
}
