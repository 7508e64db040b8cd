//! The lexical layer of the code rules: one source file with its comments and literals blanked,
//! its `#[cfg(test)]` items, its `fn` bodies, its `mod` declarations and the paths it names.
//!
//! Everything is a plain scan of the blanked text (no parser): braces, parentheses and brackets are
//! matched, `fn NAME` starts a function, `mod NAME;` declares a module file, and a path is a chain
//! `a::b::c` of identifiers (or a `use` tree). Macros are not expanded; code a macro generates is
//! invisible to the rules.

/// One source file, scanned.
#[derive(Debug, Clone)]
pub struct Source {
    /// The text with comments and the contents of string and char literals blanked (same chars,
    /// same lines), then every `#[cfg(test)]` item blanked too.
    code: Vec<char>,
    /// Per line (0-based): whether it lies in a `#[cfg(test)]` item.
    pub test_line: Vec<bool>,
    /// `mod NAME;` declarations: name, `#[path]` value if any, whether under `#[cfg(test)]`.
    pub mods: Vec<ModDecl>,
}

/// A `mod NAME;` declaration (a module in its own file).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ModDecl {
    /// The module's name.
    pub name: String,
    /// The `#[path = "..."]` attribute's value, if any.
    pub path: Option<String>,
    /// Declared under `#[cfg(test)]`.
    pub test: bool,
}

/// A function with a body, outside test code.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FnSpan {
    /// Its name.
    pub name: String,
    /// 1-based line of the `fn` keyword.
    pub line: usize,
    /// Lines from the `fn` keyword's line to the closing brace's line, both included.
    pub lines: usize,
}

/// A path the non-test code names: its segments and 1-based line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PathRef {
    /// Segments (`crate`, `super`, `self` kept; a `use` tree is flattened, `*` dropped).
    pub segments: Vec<String>,
    /// 1-based line.
    pub line: usize,
    /// A `pub`/`pub(...)` `use` (a re-export: names an item for others, not a use by this module).
    pub reexport: bool,
    /// For a `use` path, the name it binds (last segment or its `as` alias; `None` for a glob).
    pub binds: Option<String>,
}

fn is_ident(c: char) -> bool {
    c.is_alphanumeric() || c == '_'
}

/// `text` with comments and the contents of string and char literals replaced by spaces
/// (newlines kept): one output char per input char.
pub fn mask(text: &str) -> Vec<char> {
    let c: Vec<char> = text.chars().collect();
    let n = c.len();
    let mut out = Vec::with_capacity(n);
    let mut i = 0;
    while i < n {
        let ch = c[i];
        let next = c.get(i + 1).copied();
        i = if ch == '/' && next == Some('/') {
            while i < n && c[i] != '\n' {
                out.push(' ');
                i += 1;
            }
            i
        } else if ch == '/' && next == Some('*') {
            block_comment(&c, i, &mut out)
        } else if let Some((open, hashes)) = raw_string_start(&c, i) {
            out.extend_from_slice(&c[i..open + 1]);
            raw_string_body(&c, open + 1, hashes, &mut out)
        } else if ch == '"' {
            string_literal(&c, i, &mut out)
        } else if ch == '\'' && next == Some('\\') {
            escaped_char(&c, i, &mut out)
        } else if ch == '\'' && c.get(i + 2) == Some(&'\'') {
            out.extend(['\'', ' ', '\'']);
            i + 3
        } else {
            // Code, or a lifetime's quote.
            out.push(ch);
            i + 1
        };
    }
    out
}

fn blank(ch: char) -> char {
    if ch == '\n' {
        '\n'
    } else {
        ' '
    }
}

/// The (nested) block comment at `i`, blanked: the index after it.
fn block_comment(c: &[char], mut i: usize, out: &mut Vec<char>) -> usize {
    let mut depth = 0usize;
    while i < c.len() {
        if c[i] == '/' && c.get(i + 1) == Some(&'*') {
            depth += 1;
            out.extend([' ', ' ']);
            i += 2;
        } else if c[i] == '*' && c.get(i + 1) == Some(&'/') {
            depth -= 1;
            out.extend([' ', ' ']);
            i += 2;
            if depth == 0 {
                break;
            }
        } else {
            out.push(blank(c[i]));
            i += 1;
        }
    }
    i
}

/// A raw string's contents from `i` blanked, its closing quote and `#`s kept: the index after.
fn raw_string_body(c: &[char], mut i: usize, hashes: usize, out: &mut Vec<char>) -> usize {
    while i < c.len() {
        if c[i] == '"' && (1..=hashes).all(|k| c.get(i + k) == Some(&'#')) {
            out.extend_from_slice(&c[i..i + 1 + hashes]);
            return i + 1 + hashes;
        }
        out.push(blank(c[i]));
        i += 1;
    }
    i
}

/// The string literal opening at `i`, contents blanked: the index after it.
fn string_literal(c: &[char], mut i: usize, out: &mut Vec<char>) -> usize {
    out.push('"');
    i += 1;
    while i < c.len() && c[i] != '"' {
        if c[i] == '\\' && i + 1 < c.len() {
            out.push(' ');
            i += 1;
        }
        out.push(blank(c[i]));
        i += 1;
    }
    if i < c.len() {
        out.push('"');
        i += 1;
    }
    i
}

/// An escaped char literal at `i` (`'\n'`, `'\''`, `'\u{..}'`), blanked: the index after it.
fn escaped_char(c: &[char], mut i: usize, out: &mut Vec<char>) -> usize {
    out.extend(['\'', ' ']);
    i += 2;
    if i < c.len() {
        out.push(blank(c[i]));
        i += 1;
    }
    while i < c.len() && c[i] != '\'' && c[i] != '\n' {
        out.push(' ');
        i += 1;
    }
    if i < c.len() && c[i] == '\'' {
        out.push('\'');
        i += 1;
    }
    i
}

/// At `i`, `r"`, `r#"`, `br"`, ... : the index of the opening quote and the number of `#`.
fn raw_string_start(c: &[char], i: usize) -> Option<(usize, usize)> {
    if i > 0 && is_ident(c[i - 1]) {
        return None;
    }
    let mut j = i;
    if c.get(j) == Some(&'b') || c.get(j) == Some(&'c') {
        j += 1;
    }
    if c.get(j) != Some(&'r') {
        return None;
    }
    j += 1;
    let mut hashes = 0;
    while c.get(j) == Some(&'#') {
        hashes += 1;
        j += 1;
    }
    (c.get(j) == Some(&'"')).then_some((j, hashes))
}

/// The index one past the bracket matching the opener at `open` (or the end).
fn matching(code: &[char], open: usize) -> usize {
    let mut depth = 0usize;
    for (k, &ch) in code.iter().enumerate().skip(open) {
        match ch {
            '(' | '[' | '{' => depth += 1,
            ')' | ']' | '}' => {
                depth -= 1;
                if depth == 0 {
                    return k + 1;
                }
            }
            _ => {}
        }
    }
    code.len()
}

fn skip_ws(code: &[char], mut i: usize) -> usize {
    while i < code.len() && code[i].is_whitespace() {
        i += 1;
    }
    i
}

/// The end (exclusive) of the item starting at `i`: its first `;` or `,` at depth 0, the end of
/// its first `{...}` block at depth 0, or an unmatched closer.
fn item_end(code: &[char], mut i: usize) -> usize {
    let mut depth = 0usize;
    while i < code.len() {
        match code[i] {
            '{' if depth == 0 => return matching(code, i),
            '(' | '[' | '{' => depth += 1,
            ')' | ']' | '}' => {
                if depth == 0 {
                    return i;
                }
                depth -= 1;
            }
            ';' | ',' if depth == 0 => return i + 1,
            _ => {}
        }
        i += 1;
    }
    i
}

fn starts_with_at(code: &[char], i: usize, pat: &str) -> bool {
    pat.chars()
        .enumerate()
        .all(|(j, p)| code.get(i + j) == Some(&p))
}

/// The identifier starting at `i`, if any.
fn ident_at(code: &[char], i: usize) -> Option<String> {
    let mut k = i;
    while k < code.len() && is_ident(code[k]) {
        k += 1;
    }
    (k > i && !code[i].is_ascii_digit()).then(|| code[i..k].iter().collect())
}

/// Whether the word `w` starts at `i` (identifier boundaries on both sides).
fn word_at(code: &[char], i: usize, w: &str) -> bool {
    (i == 0 || !is_ident(code[i - 1]))
        && starts_with_at(code, i, w)
        && !code
            .get(i + w.chars().count())
            .copied()
            .is_some_and(is_ident)
}

impl Source {
    /// Scans `text`.
    pub fn new(text: &str) -> Source {
        let raw: Vec<char> = text.chars().collect();
        let mut code = mask(text);
        let line_of = line_index(&code);
        let newlines = code.iter().filter(|c| **c == '\n').count();
        let lines = newlines + usize::from(code.last().is_some_and(|c| *c != '\n'));
        let mut test_line = vec![false; line_of.last().map_or(0, |l| l + 1)];
        let mut mods = Vec::new();
        // At each line's first token: an attribute run and the item it decorates, or a `mod`.
        let mut i = 0;
        while i < code.len() {
            if code[i].is_whitespace() || !line_start(&code, i) {
                i += 1;
                continue;
            }
            if code[i] != '#' || code.get(i + 1) != Some(&'[') {
                if let Some(name) = mod_decl(&code, i) {
                    mods.push(ModDecl {
                        name,
                        path: None,
                        test: false,
                    });
                }
                i += 1;
                continue;
            }
            let start = i;
            let mut test = false;
            let mut path = None;
            while code.get(i) == Some(&'#') && code.get(i + 1) == Some(&'[') {
                let end = matching(&code, i + 1);
                let attr: String = code[i..end].iter().filter(|c| !c.is_whitespace()).collect();
                if attr == "#[cfg(test)]" {
                    test = true;
                }
                if attr.starts_with("#[path=") {
                    let lit: String = raw[i..end].iter().collect();
                    path = lit.split('"').nth(1).map(str::to_string);
                }
                i = skip_ws(&code, end);
            }
            if let Some(name) = mod_decl(&code, i) {
                mods.push(ModDecl { name, path, test });
            }
            if test {
                let end = item_end(&code, i);
                let lines = line_of[start]..=line_of[end.saturating_sub(1).max(start)];
                for flag in &mut test_line[lines] {
                    *flag = true;
                }
                for ch in &mut code[start..end] {
                    if *ch != '\n' {
                        *ch = ' ';
                    }
                }
                i = end;
            } else {
                i += 1;
            }
        }
        test_line.truncate(lines);
        Source {
            code,
            test_line,
            mods,
        }
    }

    /// Lines outside `#[cfg(test)]` items.
    pub fn non_test_lines(&self) -> usize {
        self.test_line.iter().filter(|t| !**t).count()
    }

    /// Every function with a body outside test code, nested ones included.
    pub fn functions(&self) -> Vec<FnSpan> {
        let code = &self.code;
        let line_of = line_index(code);
        let mut out = Vec::new();
        for i in 0..code.len() {
            if !word_at(code, i, "fn") {
                continue;
            }
            let Some(name) = ident_at(code, skip_ws(code, i + 2)) else {
                continue; // `fn(..)` pointer types
            };
            let mut k = i + 2;
            let mut depth = 0usize;
            while k < code.len() {
                match code[k] {
                    '(' | '[' => depth += 1,
                    ')' | ']' => depth = depth.saturating_sub(1),
                    '{' | ';' if depth == 0 => break,
                    _ => {}
                }
                k += 1;
            }
            if code.get(k) != Some(&'{') {
                continue; // a declaration without a body
            }
            let end = matching(code, k).saturating_sub(1);
            let (a, b) = (line_of[i], line_of[end.min(code.len() - 1)]);
            out.push(FnSpan {
                name,
                line: a + 1,
                lines: b - a + 1,
            });
        }
        out
    }

    /// The paths the non-test code names: `use` trees flattened, and `a::b` chains elsewhere.
    pub fn paths(&self) -> Vec<PathRef> {
        let mut code = self.code.clone();
        let line_of = line_index(&code);
        let mut out = Vec::new();
        let mut i = 0;
        while i < code.len() {
            if word_at(&code, i, "use") {
                let end = item_end(&code, i);
                let reexport = is_pub_before(&code, i);
                let tree: String = code[i + 3..end].iter().collect();
                for (segments, binds) in flatten_use(tree.trim().trim_end_matches(';')) {
                    out.push(PathRef {
                        segments,
                        line: line_of[i] + 1,
                        reexport,
                        binds,
                    });
                }
                for ch in &mut code[i..end] {
                    if *ch != '\n' {
                        *ch = ' ';
                    }
                }
                i = end;
            } else if word_at(&code, i, "extern") {
                let k = skip_ws(&code, i + 6);
                if word_at(&code, k, "crate") {
                    if let Some(name) = ident_at(&code, skip_ws(&code, k + 5)) {
                        out.push(PathRef {
                            segments: vec![name],
                            line: line_of[i] + 1,
                            reexport: false,
                            binds: None,
                        });
                    }
                }
                i += 6;
            } else {
                i += 1;
            }
        }
        let mut i = 0;
        while i < code.len() {
            if (i > 0 && is_ident(code[i - 1])) || !is_ident(code[i]) {
                i += 1;
                continue;
            }
            let start = i;
            let mut segments = Vec::new();
            let mut k = i;
            while let Some(seg) = ident_at(&code, k) {
                k += seg.chars().count();
                segments.push(seg);
                if starts_with_at(&code, k, "::") && code.get(k + 2).copied().is_some_and(is_ident)
                {
                    k += 2;
                } else {
                    break;
                }
            }
            if segments.len() > 1 {
                out.push(PathRef {
                    segments,
                    line: line_of[start] + 1,
                    reexport: false,
                    binds: None,
                });
            }
            i = k.max(i + 1);
        }
        out
    }
}

/// Per char, its 0-based line.
fn line_index(code: &[char]) -> Vec<usize> {
    let mut l = 0;
    let mut out = Vec::with_capacity(code.len() + 1);
    for &c in code {
        out.push(l);
        if c == '\n' {
            l += 1;
        }
    }
    out.push(l);
    out
}

/// Whether only whitespace precedes `i` on its line.
fn line_start(code: &[char], i: usize) -> bool {
    code[..i]
        .iter()
        .rev()
        .take_while(|c| **c != '\n')
        .all(|c| c.is_whitespace())
}

/// `mod NAME;` (optionally `pub`/`pub(...)`) at `i`: the name.
fn mod_decl(code: &[char], mut i: usize) -> Option<String> {
    if word_at(code, i, "pub") {
        i = skip_ws(code, i + 3);
        if code.get(i) == Some(&'(') {
            i = skip_ws(code, matching(code, i));
        }
    }
    if !word_at(code, i, "mod") {
        return None;
    }
    let k = skip_ws(code, i + 3);
    let name = ident_at(code, k)?;
    let after = skip_ws(code, k + name.chars().count());
    (code.get(after) == Some(&';')).then_some(name)
}

/// Whether the `use` at `i` is `pub use` / `pub(...) use`.
fn is_pub_before(code: &[char], i: usize) -> bool {
    let before: String = code[..i].iter().collect();
    let before = before.trim_end();
    let before = if before.ends_with(')') {
        match before.rfind('(') {
            Some(p) => before[..p].trim_end(),
            None => before,
        }
    } else {
        before
    };
    before.ends_with("pub") && !before[..before.len() - 3].ends_with(|c: char| is_ident(c))
}

/// A `use` tree (`a::{b, c::d as e, f::*}`) as its flat paths, each with the name it binds.
pub fn flatten_use(tree: &str) -> Vec<(Vec<String>, Option<String>)> {
    let toks = tokens(tree);
    let mut out = Vec::new();
    let mut pos = 0;
    use_tree(&toks, &mut pos, &[], &mut out);
    out
}

fn tokens(s: &str) -> Vec<String> {
    let mut out = Vec::new();
    let c: Vec<char> = s.chars().collect();
    let mut i = 0;
    while i < c.len() {
        if c[i].is_whitespace() {
            i += 1;
        } else if is_ident(c[i]) {
            let st = i;
            while i < c.len() && is_ident(c[i]) {
                i += 1;
            }
            out.push(c[st..i].iter().collect());
        } else if c[i] == ':' && c.get(i + 1) == Some(&':') {
            out.push("::".into());
            i += 2;
        } else {
            out.push(c[i].to_string());
            i += 1;
        }
    }
    out
}

fn use_tree(
    t: &[String],
    pos: &mut usize,
    prefix: &[String],
    out: &mut Vec<(Vec<String>, Option<String>)>,
) {
    let mut path = prefix.to_vec();
    if t.get(*pos).map(String::as_str) == Some("::") {
        *pos += 1; // a leading `::`
    }
    loop {
        match t.get(*pos).map(String::as_str) {
            Some("{") => {
                *pos += 1;
                loop {
                    match t.get(*pos).map(String::as_str) {
                        Some("}") => {
                            *pos += 1;
                            break;
                        }
                        Some(",") => *pos += 1,
                        None => break,
                        _ => use_tree(t, pos, &path, out),
                    }
                }
                return;
            }
            Some("*") => {
                *pos += 1;
                out.push((path, None));
                return;
            }
            Some(seg) if seg.chars().next().is_some_and(is_ident) => {
                *pos += 1;
                if seg == "self"
                    && !path.is_empty()
                    && t.get(*pos).map(String::as_str) != Some("::")
                {
                    // `a::{self}` binds `a`.
                } else {
                    path.push(seg.to_string());
                }
                if t.get(*pos).map(String::as_str) == Some("::") {
                    *pos += 1;
                    continue;
                }
                let mut binds = path.last().cloned();
                if t.get(*pos).map(String::as_str) == Some("as") {
                    binds = t.get(*pos + 1).cloned().filter(|b| b != "_");
                    *pos += 2;
                }
                out.push((path, binds));
                return;
            }
            _ => return,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mask_blanks_comments_and_literals_only() {
        let src = "let s = \"{ fn x() }\"; // fn y() {\nlet c = '{'; let r = r#\"}\"#; /* { */ let l: &'a str;";
        let m: String = mask(src).into_iter().collect();
        assert_eq!(m.chars().count(), src.chars().count());
        assert!(
            !m.contains("fn") && !m.contains('{') && !m.contains('}'),
            "{m}"
        );
        assert!(m.contains("&'a str") && m.contains("let r = r#\""), "{m}");
        assert_eq!(m.lines().count(), 2);
    }

    #[test]
    fn test_items_are_found_and_left_out() {
        let src = "fn a() {}\n#[cfg(test)]\nmod tests {\n    fn b() {\n    }\n}\n#[cfg(test)]\n#[path = \"x_tests.rs\"]\nmod x_tests;\nmod real;\n";
        let s = Source::new(src);
        assert_eq!(s.non_test_lines(), 2, "{:?}", s.test_line);
        let names: Vec<_> = s.functions().into_iter().map(|f| f.name).collect();
        assert_eq!(names, vec!["a"]);
        assert_eq!(
            s.mods,
            vec![
                ModDecl {
                    name: "x_tests".into(),
                    path: Some("x_tests.rs".into()),
                    test: true
                },
                ModDecl {
                    name: "real".into(),
                    path: None,
                    test: false
                }
            ]
        );
    }

    #[test]
    fn function_lines_run_from_fn_to_closing_brace() {
        let src = "/// doc\n#[inline]\npub fn f(x: [f64; 2]) -> f64 {\n    let g = |y: f64| { y };\n    g(x[0])\n}\ntrait T { fn decl(&self); fn with_body(&self) {} }\ntype P = fn(u8) -> u8;\n";
        let f = Source::new(src).functions();
        assert_eq!(
            f,
            vec![
                FnSpan {
                    name: "f".into(),
                    line: 3,
                    lines: 4
                },
                FnSpan {
                    name: "with_body".into(),
                    line: 7,
                    lines: 1
                }
            ]
        );
    }

    #[test]
    fn paths_flatten_use_trees_and_mark_reexports() {
        let src = "use crate::{a::X, b::{self, c::Y as Z}, d::*};\npub use e::F;\npub(crate) use super::g;\nfn h() { let v = crate::k::m(); faer::Mat::<f64>::zeros(1, 1); }\n#[cfg(test)]\nmod tests { use crate::t::U; }\n";
        let p = Source::new(src).paths();
        let got: Vec<(String, bool, Option<String>)> = p
            .iter()
            .map(|p| (p.segments.join("::"), p.reexport, p.binds.clone()))
            .collect();
        let want = |s: &str, r: bool, b: Option<&str>| (s.to_string(), r, b.map(str::to_string));
        assert_eq!(
            got,
            vec![
                want("crate::a::X", false, Some("X")),
                want("crate::b", false, Some("b")),
                want("crate::b::c::Y", false, Some("Z")),
                want("crate::d", false, None),
                want("e::F", true, Some("F")),
                want("super::g", true, Some("g")),
                want("crate::k::m", false, None),
                want("faer::Mat", false, None),
            ]
        );
    }
}
