//! The architecture's rules, checked on the source tree (in the manner of
//! rust-analyzer's tidy tests). ARCHITECTURE.md states them; this test is
//! their guard, so a change that breaks one fails here with the file, the
//! line and the rule.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Each layer and the layers it may import (`crate::<layer>`), lowest first.
const LAYERS: &[(&str, &[&str])] = &[
    ("math", &[]),
    ("config", &["math"]),
    ("core", &["config", "math"]),
    ("model", &["core", "config", "math"]),
    ("io", &["core", "config", "math"]),
    ("sim", &["io", "model", "core", "config", "math"]),
    ("report", &["io", "model", "core", "config", "math"]),
    (
        "daemon",
        &["sim", "report", "io", "model", "core", "config", "math"],
    ),
    (
        "testing",
        &[
            "daemon", "sim", "report", "io", "model", "core", "config", "math",
        ],
    ),
];

/// The pure layers: no IO, no clock, no threads, no randomness, no
/// iteration-order surprises. What they compute depends on their inputs only.
const PURE: &[&str] = &["math", "core", "model"];

/// What a pure layer must not touch, and why it would break the rules.
const IMPURE: &[(&str, &str)] = &[
    ("std::fs", "file IO"),
    ("File::", "file IO"),
    ("std::net", "sockets"),
    ("tokio", "an async runtime"),
    ("socketcan", "SocketCAN"),
    ("std::thread", "threads"),
    ("std::process", "processes"),
    ("std::env", "the environment"),
    ("Instant", "a clock read"),
    ("SystemTime", "a clock read"),
    ("rand", "randomness"),
    ("HashMap", "hash iteration order"),
    ("HashSet", "hash iteration order"),
];

fn src() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let mut entries: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|e| e == "rs") {
            out.push(p);
        }
    }
}

/// `src/core/pipeline.rs` → ("core", "core/pipeline.rs").
fn layer_of(path: &Path) -> (String, String) {
    let rel = path.strip_prefix(src()).unwrap();
    let rel_s = rel.to_string_lossy().replace('\\', "/");
    let layer = rel_s.split('/').next().unwrap().trim_end_matches(".rs");
    (layer.to_string(), rel_s)
}

/// The code of a Rust file with comments, strings and character literals
/// blanked out (lengths and lines kept), so words inside them are not
/// taken for code: a CSP string saying `'unsafe-inline'` is not `unsafe`.
fn code_only(text: &str) -> String {
    let b = text.as_bytes();
    let mut out = b.to_vec();
    let blank = |out: &mut Vec<u8>, from: usize, to: usize| {
        for c in &mut out[from..to] {
            if *c != b'\n' {
                *c = b' ';
            }
        }
    };
    let mut i = 0;
    while i < b.len() {
        if b[i..].starts_with(b"//") {
            let end = b[i..]
                .iter()
                .position(|&c| c == b'\n')
                .map_or(b.len(), |n| i + n);
            blank(&mut out, i, end);
            i = end;
        } else if b[i..].starts_with(b"/*") {
            let mut depth = 0;
            let mut j = i;
            while j < b.len() {
                if b[j..].starts_with(b"/*") {
                    depth += 1;
                    j += 2;
                } else if b[j..].starts_with(b"*/") {
                    depth -= 1;
                    j += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    j += 1;
                }
            }
            blank(&mut out, i, j);
            i = j;
        } else if b[i] == b'r' && (b.get(i + 1) == Some(&b'"') || b.get(i + 1) == Some(&b'#')) {
            // Raw string r#"..."#: find the matching quote and hashes.
            let hashes = b[i + 1..].iter().take_while(|&&c| c == b'#').count();
            if b.get(i + 1 + hashes) != Some(&b'"') {
                i += 1;
                continue;
            }
            let close: Vec<u8> = std::iter::once(b'"')
                .chain(std::iter::repeat_n(b'#', hashes))
                .collect();
            let start = i + 2 + hashes;
            let end = (start..b.len())
                .find(|&j| b[j..].starts_with(&close))
                .map_or(b.len(), |j| j + close.len());
            blank(&mut out, i, end);
            i = end;
        } else if b[i] == b'"' {
            let mut j = i + 1;
            while j < b.len() && b[j] != b'"' {
                j += if b[j] == b'\\' { 2 } else { 1 };
            }
            blank(&mut out, i, (j + 1).min(b.len()));
            i = j + 1;
        } else if b[i] == b'\'' {
            // A char literal ('x', '\n', '\u{..}'), not a lifetime ('a).
            let end = if b.get(i + 1) == Some(&b'\\') {
                b[i + 2..]
                    .iter()
                    .position(|&c| c == b'\'')
                    .map(|n| i + 3 + n)
            } else if b.get(i + 2) == Some(&b'\'') {
                Some(i + 3)
            } else {
                // A multi-byte char: its closing quote within 5 bytes.
                b[i + 1..(i + 6).min(b.len())]
                    .iter()
                    .position(|&c| c == b'\'')
                    .filter(|&n| n > 1 && !b[i + 1].is_ascii())
                    .map(|n| i + 2 + n)
            };
            match end {
                Some(e) => {
                    blank(&mut out, i, e);
                    i = e;
                }
                None => i += 1,
            }
        } else {
            i += 1;
        }
    }
    String::from_utf8(out).expect("blanking keeps UTF-8: it only replaces whole literals")
}

/// Whole-word occurrences of `word` in `code`, as (line, column).
fn find_word(code: &str, word: &str) -> Vec<(usize, usize)> {
    let is_ident = |c: u8| c.is_ascii_alphanumeric() || c == b'_';
    let mut hits = Vec::new();
    for (n, line) in code.lines().enumerate() {
        let lb = line.as_bytes();
        let mut from = 0;
        while let Some(k) = line[from..].find(word) {
            let at = from + k;
            let before = at.checked_sub(1).map(|p| lb[p]);
            let after = lb.get(at + word.len()).copied();
            let starts_ident = word.as_bytes()[0].is_ascii_alphanumeric();
            let ends_ident = word.as_bytes()[word.len() - 1].is_ascii_alphanumeric();
            let glued_before = starts_ident && before.is_some_and(is_ident);
            let glued_after = ends_ident && after.is_some_and(is_ident);
            if !glued_before && !glued_after {
                hits.push((n + 1, at + 1));
            }
            from = at + word.len();
        }
    }
    hits
}

/// Each `path` in the code with the identifier that follows it, by line:
/// `crate::core::x` gives (line, "core") for the path `crate::`.
fn names_after(code: &str, path: &str) -> Vec<(usize, String)> {
    find_word(code, path)
        .into_iter()
        .map(|(line, col)| {
            let l = code.lines().nth(line - 1).expect("find_word's line exists");
            let name = l[col - 1 + path.len()..]
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                .collect();
            (line, name)
        })
        .collect()
}

struct Source {
    layer: String,
    rel: String,
    code: String,
    /// The line of the unit-test module (`#[cfg(test)]`), if any: test
    /// code may also use the `testing` layer.
    tests_from_line: Option<usize>,
}

fn library_sources() -> Vec<Source> {
    let mut files = Vec::new();
    rust_files(&src(), &mut files);
    files
        .iter()
        .filter_map(|p| {
            let (layer, rel) = layer_of(p);
            // The binary edge may use everything; lib.rs only declares.
            if layer == "cli" || rel == "main.rs" || rel == "lib.rs" {
                return None;
            }
            let text = std::fs::read_to_string(p).unwrap();
            let code = code_only(&text);
            let tests_from_line = code
                .lines()
                .position(|l| l.trim() == "#[cfg(test)]")
                .map(|n| n + 1);
            Some(Source {
                layer,
                code,
                rel,
                tests_from_line,
            })
        })
        .collect()
}

#[test]
fn every_file_lives_in_its_layer_folder_with_a_documented_mod_rs() {
    let mut problems = Vec::new();
    let layers: BTreeSet<&str> = LAYERS.iter().map(|l| l.0).chain(["cli"]).collect();
    for entry in std::fs::read_dir(src()).unwrap() {
        let p = entry.unwrap().path();
        let name = p.file_name().unwrap().to_string_lossy().into_owned();
        if p.is_dir() {
            if !layers.contains(name.as_str()) {
                problems.push(format!("src/{name}/: a folder that is no layer of LAYERS"));
            }
            let m = p.join("mod.rs");
            match std::fs::read_to_string(&m) {
                Ok(t) if t.starts_with("//!") => {}
                Ok(_) => problems.push(format!("src/{name}/mod.rs: must open with a //! doc")),
                Err(_) => problems.push(format!("src/{name}/: has no mod.rs")),
            }
        } else if name.ends_with(".rs") && name != "lib.rs" && name != "main.rs" {
            problems.push(format!("src/{name}: outside any layer folder"));
        }
    }
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}

#[test]
fn layers_import_only_the_layers_below_them() {
    let allowed: BTreeMap<&str, &[&str]> = LAYERS.iter().copied().collect();
    let mut problems = Vec::new();
    for s in library_sources() {
        let Some(ok) = allowed.get(s.layer.as_str()) else {
            problems.push(format!("src/{}: layer {} is not in LAYERS", s.rel, s.layer));
            continue;
        };
        for (line, target) in names_after(&s.code, "crate::") {
            let in_tests = s.tests_from_line.is_some_and(|t| line > t);
            if target == "testing" && in_tests {
                continue;
            }
            if target != s.layer && !ok.contains(&target.as_str()) {
                problems.push(format!(
                    "src/{}:{line}: layer {} imports crate::{target}, which is not below it ({} may import: {})",
                    s.rel,
                    s.layer,
                    s.layer,
                    if ok.is_empty() { "nothing".to_string() } else { ok.join(", ") }
                ));
            }
        }
    }
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}

#[test]
fn the_core_model_and_math_do_no_io_read_no_clock_and_use_no_randomness() {
    let mut problems = Vec::new();
    for s in library_sources() {
        if !PURE.contains(&s.layer.as_str()) {
            continue;
        }
        for (word, what) in IMPURE {
            for (line, _) in find_word(&s.code, word) {
                problems.push(format!(
                    "src/{}:{line}: `{word}` ({what}) in the pure layer {}",
                    s.rel, s.layer
                ));
            }
        }
    }
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}

/// The files ARCHITECTURE.md allows `unsafe` in: the list after the line
/// starting "`unsafe` is allowed only in".
fn unsafe_allowed_by_architecture() -> BTreeSet<String> {
    let doc =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("ARCHITECTURE.md"))
            .unwrap();
    let line = doc
        .lines()
        .find(|l| l.starts_with("`unsafe` is allowed only in"))
        .expect("ARCHITECTURE.md has a line starting \"`unsafe` is allowed only in\"");
    line.split('`')
        .skip(1)
        .step_by(2)
        .filter(|s| s.starts_with("src/"))
        .map(|s| s.trim_start_matches("src/").to_string())
        .collect()
}

#[test]
fn unsafe_code_is_denied_except_in_the_files_architecture_md_names() {
    for root in ["lib.rs", "main.rs"] {
        let text = std::fs::read_to_string(src().join(root)).unwrap();
        assert!(
            text.contains("#![deny(unsafe_code)]"),
            "src/{root}: must carry #![deny(unsafe_code)]"
        );
    }
    let allowed = unsafe_allowed_by_architecture();
    let mut files = Vec::new();
    rust_files(&src(), &mut files);
    let mut found = BTreeSet::new();
    let mut problems = Vec::new();
    for p in &files {
        let (_, rel) = layer_of(p);
        let code = code_only(&std::fs::read_to_string(p).unwrap());
        let uses = !find_word(&code, "unsafe").is_empty();
        let allows = code.contains("allow(unsafe_code)");
        if uses || allows {
            found.insert(rel.clone());
        }
        if (uses || allows) && !allowed.contains(&rel) {
            problems.push(format!(
                "src/{rel}: `unsafe` outside the files ARCHITECTURE.md names ({})",
                allowed.iter().cloned().collect::<Vec<_>>().join(", ")
            ));
        }
        if uses && !allows {
            problems.push(format!(
                "src/{rel}: `unsafe` without #![allow(unsafe_code)]"
            ));
        }
    }
    for rel in allowed.difference(&found) {
        problems.push(format!(
            "ARCHITECTURE.md allows `unsafe` in src/{rel}, which has none: drop it from the list"
        ));
    }
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}

#[test]
fn the_files_of_a_folder_do_not_import_each_other_in_a_circle() {
    // Edges between sibling files (mod.rs, the folder's face, excepted):
    // `crate::a::b::c` from a file in a/b/ to the sibling file c.rs.
    let sources = library_sources();
    let files: BTreeSet<String> = sources.iter().map(|s| s.rel.clone()).collect();
    let mut edges: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for s in &sources {
        let Some((dir, _)) = s.rel.rsplit_once('/') else {
            continue;
        };
        if s.rel.ends_with("/mod.rs") {
            continue;
        }
        let prefix = format!("crate::{}::", dir.replace('/', "::"));
        for path in [prefix.as_str(), "super::"] {
            for (_, sibling) in names_after(&s.code, path) {
                let target = format!("{dir}/{sibling}.rs");
                if target != s.rel && files.contains(&target) {
                    edges.entry(s.rel.clone()).or_default().insert(target);
                }
            }
        }
    }
    // Depth-first search for a back edge.
    fn visit(
        n: &str,
        edges: &BTreeMap<String, BTreeSet<String>>,
        path: &mut Vec<String>,
        done: &mut BTreeSet<String>,
        cycles: &mut Vec<String>,
    ) {
        if let Some(k) = path.iter().position(|p| p == n) {
            let mut c = path[k..].to_vec();
            c.push(n.to_string());
            cycles.push(c.join(" -> "));
            return;
        }
        if !done.insert(n.to_string()) {
            return;
        }
        path.push(n.to_string());
        for m in edges.get(n).into_iter().flatten() {
            visit(m, edges, path, done, cycles);
        }
        path.pop();
    }
    let mut cycles = Vec::new();
    let mut done = BTreeSet::new();
    for n in edges.keys() {
        visit(n, &edges, &mut Vec::new(), &mut done, &mut cycles);
    }
    assert!(
        cycles.is_empty(),
        "import cycles between files:\n{}",
        cycles.join("\n")
    );
}

#[test]
fn the_checker_sees_through_comments_and_strings_but_not_code() {
    let code = code_only(
        "let a = \"std::fs and unsafe\"; // std::fs\nlet b = r#\"unsafe\"#; /* std::fs */ let c = 'x';\nuse std::fs;\nfn f<'a>(x: &'a str) {}\n",
    );
    assert_eq!(find_word(&code, "std::fs"), vec![(3, 5)]);
    assert!(find_word(&code, "unsafe").is_empty());
    assert_eq!(
        find_word("let x = FileSystem; File::open", "File::"),
        vec![(1, 21)]
    );
    assert!(find_word("my_rand_thing", "rand").is_empty());
    assert_eq!(find_word("use rand::Rng;", "rand"), vec![(1, 5)]);
}
