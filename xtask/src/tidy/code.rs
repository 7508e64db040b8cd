//! The code rules: file and function length, module circles, unused dependencies. They read a
//! crate target (a library or a binary) as the module files reached from its root file through
//! non-test `mod` declarations, each scanned by [`Source`].
//!
//! - **Files**: at most [`MAX_FILE_LINES`] lines outside `#[cfg(test)]` items (every physical line
//!   counts, docs and blank lines too). A module declared under `#[cfg(test)]` (`tests.rs`,
//!   `engine_fd_tests.rs`, ...) is test code and is not read at all, nor are `tests/`, `benches/`
//!   and `examples/` (not reached from a library or binary root).
//! - **Functions**: every `fn` with a body outside test code, nested ones and trait methods
//!   included, at most [`MAX_FN_LINES`] lines from the line of its `fn` keyword to the line of
//!   its closing brace (doc comments and attributes above it do not count).
//! - **Module circles**: module A depends on module B when A's non-test code names a path that
//!   resolves into B: `use crate::b::..`, `super::..`, `self::..`, a child `b::..`, or the same
//!   paths written in code; a name re-exported by a `pub use` resolves to the module it comes
//!   from. A `pub use` itself (a facade) and a `mod` declaration are not dependencies. Every
//!   strongly connected set of two or more modules is one circle.
//! - **Unused dependencies**: a normal dependency (not dev-) whose name never starts a path or a
//!   `use` in the package's non-test code (all its library and binary targets); a
//!   build-dependency likewise in its build script (every one, when it has none).

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use super::source::Source;
use super::violation::Violation;

/// The most lines a file may have outside test code.
pub const MAX_FILE_LINES: usize = 800;
/// The most lines a function may have.
pub const MAX_FN_LINES: usize = 80;

/// One module file of a crate target.
#[derive(Debug, Clone)]
pub struct ModFile {
    /// Path relative to the workspace root.
    pub path: String,
    /// Module path inside the crate (empty for the root).
    pub module: Vec<String>,
    /// Its scan.
    pub source: Source,
}

/// A crate target: its label (`training`, `kdmp-cli (bin kdmp)`) and its module files.
#[derive(Debug, Clone)]
pub struct Target {
    /// The package, and for a binary ` (bin NAME)`.
    pub label: String,
    /// The module files, root first.
    pub files: Vec<ModFile>,
}

/// Reads the target whose root file is `root_file` (relative to the workspace root), following
/// non-test `mod NAME;` declarations; `read` gives a file's text (`None`: it does not exist).
///
/// # Errors
/// The root file or a declared module file missing.
pub fn load_target(
    label: &str,
    root_file: &Path,
    read: &dyn Fn(&Path) -> Option<String>,
) -> Result<Target, String> {
    let mut files = Vec::new();
    let mut queue = vec![(root_file.to_path_buf(), Vec::<String>::new(), true)];
    while let Some((path, module, mod_rs)) = queue.pop() {
        let text = read(&path).ok_or_else(|| format!("{}: cannot read", path.display()))?;
        let source = Source::new(&text);
        let dir = path.parent().unwrap_or(Path::new("")).to_path_buf();
        for m in source.mods.iter().filter(|m| !m.test) {
            let mut child = module.clone();
            child.push(m.name.clone());
            let (file, child_mod_rs) = match &m.path {
                Some(p) => (dir.join(p), p.ends_with("mod.rs")),
                None => {
                    let base = if mod_rs {
                        dir.clone()
                    } else {
                        dir.join(path.file_stem().unwrap_or_default())
                    };
                    let flat = base.join(format!("{}.rs", m.name));
                    if read(&flat).is_some() {
                        (flat, false)
                    } else {
                        (base.join(&m.name).join("mod.rs"), true)
                    }
                }
            };
            queue.push((file, child, child_mod_rs));
        }
        files.push(ModFile {
            path: path.display().to_string(),
            module,
            source,
        });
    }
    files.sort_by(|a, b| a.module.cmp(&b.module));
    Ok(Target {
        label: label.to_string(),
        files,
    })
}

/// Files over [`MAX_FILE_LINES`] and functions over [`MAX_FN_LINES`].
pub fn length_violations(target: &Target) -> Vec<Violation> {
    let mut out = Vec::new();
    for f in &target.files {
        let lines = f.source.non_test_lines();
        if lines > MAX_FILE_LINES {
            out.push(Violation::LongFile {
                file: f.path.clone(),
                lines,
                limit: MAX_FILE_LINES,
            });
        }
        for func in f.source.functions() {
            if func.lines > MAX_FN_LINES {
                out.push(Violation::LongFunction {
                    file: f.path.clone(),
                    function: func.name,
                    line: func.line,
                    lines: func.lines,
                    limit: MAX_FN_LINES,
                });
            }
        }
    }
    out
}

/// The module graph of a target: for each module, the modules it depends on, each with the first
/// place (`path:line`) that makes it so.
pub fn module_graph(target: &Target) -> BTreeMap<Vec<String>, BTreeMap<Vec<String>, String>> {
    let modules: BTreeSet<Vec<String>> = target.files.iter().map(|f| f.module.clone()).collect();
    let mut reexports = BTreeMap::new();
    let paths: Vec<_> = target.files.iter().map(|f| f.source.paths()).collect();
    for (f, ps) in target.files.iter().zip(&paths) {
        for p in ps.iter().filter(|p| p.reexport) {
            if let Some(name) = &p.binds {
                reexports.insert((f.module.clone(), name.clone()), p.segments.clone());
            }
        }
    }
    let resolver = Resolver {
        modules: &modules,
        reexports: &reexports,
    };
    let mut graph: BTreeMap<Vec<String>, BTreeMap<Vec<String>, String>> = BTreeMap::new();
    for (f, ps) in target.files.iter().zip(&paths) {
        let edges = graph.entry(f.module.clone()).or_default();
        for p in ps.iter().filter(|p| !p.reexport) {
            if let Some(to) = resolver.resolve(&f.module, &p.segments, 0) {
                if to != f.module {
                    edges
                        .entry(to)
                        .or_insert_with(|| format!("{}:{}", f.path, p.line));
                }
            }
        }
    }
    graph
}

struct Resolver<'a> {
    modules: &'a BTreeSet<Vec<String>>,
    reexports: &'a BTreeMap<(Vec<String>, String), Vec<String>>,
}

impl Resolver<'_> {
    /// The module `segs`, named in module `from`, points into (`None`: outside the crate).
    fn resolve(&self, from: &[String], segs: &[String], depth: usize) -> Option<Vec<String>> {
        let first = segs.first()?;
        let (mut cur, rest): (Vec<String>, &[String]) = match first.as_str() {
            "crate" => (Vec::new(), &segs[1..]),
            "self" => (from.to_vec(), &segs[1..]),
            "super" => {
                let mut c = from.to_vec();
                let mut k = 0;
                while segs.get(k).map(String::as_str) == Some("super") {
                    c.pop()?;
                    k += 1;
                }
                (c, &segs[k..])
            }
            _ => {
                let mut c = from.to_vec();
                c.push(first.clone());
                if !self.modules.contains(&c) {
                    return None;
                }
                (from.to_vec(), segs)
            }
        };
        for seg in rest {
            let mut next = cur.clone();
            next.push(seg.clone());
            if self.modules.contains(&next) {
                cur = next;
                continue;
            }
            if depth < 8 {
                if let Some(path) = self.reexports.get(&(cur.clone(), seg.clone())) {
                    return self.resolve(&cur, path, depth + 1).or(Some(cur));
                }
            }
            break;
        }
        Some(cur)
    }
}

fn module_name(m: &[String]) -> String {
    if m.is_empty() {
        "crate".to_string()
    } else {
        m.join("::")
    }
}

/// Every module circle of a target: each strongly connected set of two or more modules, named by
/// one cycle through its first module and every member.
pub fn module_circles(target: &Target) -> Vec<Violation> {
    let graph = module_graph(target);
    let mut out = Vec::new();
    for scc in strongly_connected(&graph) {
        if scc.len() < 2 {
            continue;
        }
        let start = scc[0].clone();
        let cycle = shortest_cycle(&graph, &scc, &start);
        let mut at = Vec::new();
        for w in cycle.windows(2) {
            at.push(graph[&w[0]][&w[1]].clone());
        }
        out.push(Violation::ModuleCircle {
            target: target.label.clone(),
            members: scc.iter().map(|m| module_name(m)).collect(),
            cycle: cycle.iter().map(|m| module_name(m)).collect(),
            at,
        });
    }
    out
}

type Graph = BTreeMap<Vec<String>, BTreeMap<Vec<String>, String>>;

/// Tarjan's strongly connected components, each sorted, in order of their first member.
fn strongly_connected(graph: &Graph) -> Vec<Vec<Vec<String>>> {
    struct State<'g> {
        graph: &'g Graph,
        index: BTreeMap<&'g Vec<String>, usize>,
        low: BTreeMap<&'g Vec<String>, usize>,
        stack: Vec<&'g Vec<String>>,
        on_stack: BTreeSet<&'g Vec<String>>,
        out: Vec<Vec<Vec<String>>>,
    }
    fn visit<'g>(s: &mut State<'g>, v: &'g Vec<String>) {
        let i = s.index.len();
        s.index.insert(v, i);
        s.low.insert(v, i);
        s.stack.push(v);
        s.on_stack.insert(v);
        let graph = s.graph;
        for w in graph.get(v).into_iter().flat_map(|e| e.keys()) {
            if !graph.contains_key(w) {
                continue;
            }
            if !s.index.contains_key(w) {
                visit(s, w);
                let lw = s.low[w];
                let lv = s.low.get_mut(v).expect("visited");
                *lv = (*lv).min(lw);
            } else if s.on_stack.contains(w) {
                let iw = s.index[w];
                let lv = s.low.get_mut(v).expect("visited");
                *lv = (*lv).min(iw);
            }
        }
        if s.low[v] == s.index[v] {
            let mut comp = Vec::new();
            while let Some(w) = s.stack.pop() {
                s.on_stack.remove(w);
                comp.push(w.clone());
                if w == v {
                    break;
                }
            }
            comp.sort();
            s.out.push(comp);
        }
    }
    let mut s = State {
        graph,
        index: BTreeMap::new(),
        low: BTreeMap::new(),
        stack: Vec::new(),
        on_stack: BTreeSet::new(),
        out: Vec::new(),
    };
    for v in graph.keys() {
        if !s.index.contains_key(v) {
            visit(&mut s, v);
        }
    }
    let mut out = s.out;
    out.sort();
    out
}

/// The shortest cycle from `start` back to itself inside `scc` (breadth first).
fn shortest_cycle(graph: &Graph, scc: &[Vec<String>], start: &Vec<String>) -> Vec<Vec<String>> {
    let inside: BTreeSet<&Vec<String>> = scc.iter().collect();
    let mut prev: BTreeMap<&Vec<String>, &Vec<String>> = BTreeMap::new();
    let mut queue = std::collections::VecDeque::from([start]);
    while let Some(v) = queue.pop_front() {
        for w in graph[v].keys().filter(|w| inside.contains(w)) {
            if w == start {
                let mut cycle = vec![start.clone(), v.clone()];
                let mut cur = v;
                while cur != start {
                    cur = prev[cur];
                    cycle.push(cur.clone());
                }
                cycle.reverse();
                cycle.dedup();
                if cycle.first() != cycle.last() || cycle.len() == 1 {
                    cycle.push(start.clone());
                }
                return cycle;
            }
            if !prev.contains_key(w) {
                prev.insert(w, v);
                queue.push_back(w);
            }
        }
    }
    vec![start.clone()]
}

/// The normal dependencies (as named in code: `-` spelled `_`) that no non-test path of the
/// package's targets starts with.
pub fn unused_dependencies(
    package: &str,
    deps: &BTreeSet<String>,
    targets: &[Target],
) -> Vec<Violation> {
    let mut used = BTreeSet::new();
    for t in targets {
        for f in &t.files {
            for p in f.source.paths() {
                if let Some(first) = p.segments.first() {
                    used.insert(first.clone());
                }
            }
        }
    }
    deps.iter()
        .filter(|d| !used.contains(*d))
        .map(|d| Violation::UnusedDependency {
            package: package.to_string(),
            dependency: d.clone(),
        })
        .collect()
}

/// Reads `root_file` and its modules from disk, paths relative to `root`.
///
/// # Errors
/// A module file missing.
pub fn load_from_disk(root: &Path, label: &str, root_file: &Path) -> Result<Target, String> {
    let rel = root_file
        .strip_prefix(root)
        .unwrap_or(root_file)
        .to_path_buf();
    let read = |p: &Path| -> Option<String> { std::fs::read_to_string(root.join(p)).ok() };
    load_target(label, &rel, &read)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    /// A crate from `(path, text)` pairs, root `src/lib.rs`.
    fn target(files: &[(&str, &str)]) -> Target {
        let map: BTreeMap<PathBuf, String> = files
            .iter()
            .map(|(p, t)| (PathBuf::from(p), t.to_string()))
            .collect();
        let read = |p: &Path| map.get(p).cloned();
        load_target("demo", Path::new("src/lib.rs"), &read).expect("synthetic crate")
    }

    fn lines(n: usize, line: &str) -> String {
        (0..n).map(|_| format!("{line}\n")).collect()
    }

    #[test]
    fn a_long_file_fires_and_its_test_module_does_not_count() {
        let long = lines(MAX_FILE_LINES + 1, "const A: u8 = 0;");
        let with_tests = format!(
            "{}#[cfg(test)]\nmod tests {{\n{}}}\n",
            lines(MAX_FILE_LINES - 2, "const A: u8 = 0;"),
            lines(500, "    const B: u8 = 0;")
        );
        let huge_test_file = lines(2000, "const C: u8 = 0;");
        let t = target(&[
            (
                "src/lib.rs",
                "mod long;\nmod ok;\n#[cfg(test)]\nmod tests;\n",
            ),
            ("src/long.rs", &long),
            ("src/ok.rs", &with_tests),
            ("src/tests.rs", &huge_test_file),
        ]);
        assert_eq!(t.files.len(), 3, "the test module file is not read");
        assert_eq!(
            length_violations(&t),
            vec![Violation::LongFile {
                file: "src/long.rs".into(),
                lines: MAX_FILE_LINES + 1,
                limit: MAX_FILE_LINES,
            }]
        );
    }

    #[test]
    fn a_long_function_fires() {
        let body = |n: usize| lines(n - 2, "    let _x = 1;");
        let src = format!(
            "fn long() {{\n{}}}\n\nfn ok() {{\n{}}}\n#[cfg(test)]\nmod tests {{\n    fn long_test() {{\n{}    }}\n}}\n",
            body(MAX_FN_LINES + 1),
            body(MAX_FN_LINES),
            body(200)
        );
        let t = target(&[("src/lib.rs", &src)]);
        assert_eq!(
            length_violations(&t),
            vec![Violation::LongFunction {
                file: "src/lib.rs".into(),
                function: "long".into(),
                line: 1,
                lines: MAX_FN_LINES + 1,
                limit: MAX_FN_LINES,
            }]
        );
    }

    #[test]
    fn a_circle_through_a_chain_fires_and_facades_do_not() {
        let t = target(&[
            (
                "src/lib.rs",
                "mod a;\nmod b;\nmod c;\nmod d;\nmod e;\npub use a::Alpha;\npub use e::Epsilon;\npub struct Error;\n",
            ),
            ("src/a.rs", "use crate::b::Beta;\npub struct Alpha;\n"),
            ("src/b.rs", "pub struct Beta(crate::c::Gamma);\n"),
            // c reaches a through the root's re-export of `Alpha`.
            ("src/c.rs", "pub struct Gamma;\nfn f(_: crate::Alpha, _: crate::Error) {}\n"),
            // d and e: the parent uses its child and the child its parent.
            ("src/d.rs", "mod inner;\nfn g() { inner::h(); }\npub struct Delta;\n"),
            ("src/d/inner.rs", "pub fn h() { let _ = super::Delta; }\n"),
            ("src/e.rs", "pub struct Epsilon;\n#[cfg(test)]\nmod tests { use crate::a::Alpha; }\n"),
        ]);
        let v = module_circles(&t);
        let names: Vec<_> = v.iter().filter_map(|v| v.key()).map(|k| k.2).collect();
        assert_eq!(names, vec!["a, b, c", "d, d::inner"], "{v:?}");
        let Violation::ModuleCircle { cycle, at, .. } = &v[0] else {
            panic!("{v:?}")
        };
        assert_eq!(cycle, &["a", "b", "c", "a"]);
        assert_eq!(at, &["src/a.rs:1", "src/b.rs:1", "src/c.rs:2"]);
    }

    #[test]
    fn an_unused_dependency_fires() {
        let t = target(&[(
            "src/lib.rs",
            "use faer::Mat;\n#[derive(serde::Serialize)]\npub struct S;\n#[cfg(test)]\nmod tests { use rand::Rng; }\n",
        )]);
        let deps: BTreeSet<String> = ["faer", "serde", "rand", "candle_core"]
            .map(String::from)
            .into();
        let got: Vec<_> = unused_dependencies("demo", &deps, &[t])
            .into_iter()
            .filter_map(|v| v.key())
            .map(|k| k.2)
            .collect();
        assert_eq!(got, vec!["candle_core", "rand"]);
    }
}
