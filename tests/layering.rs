//! The architecture's rules, checked on the source tree (in the manner of
//! rust-analyzer's tidy tests). ARCHITECTURE.md states them; this test is
//! their guard, so a change that breaks one fails here with the file, the
//! line and the rule.
//!
//! The sources are parsed with `syn`, not matched as text: every path in
//! the code (use trees expanded, `crate::`, `self::`, `super::` chains,
//! leading `::`, the names a `use` brings in, globs, `pub use` re-exports
//! followed to where an item is defined, paths inside macro invocations) is
//! resolved to an absolute one before a rule looks at it. Comments and
//! strings are never code. `check` runs every rule on one `src/` directory;
//! the checker itself is tested on small planted trees, one per kind of
//! violation.

use std::cell::RefCell;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use proc_macro2::{Delimiter, Spacing, Span, TokenStream, TokenTree};
use syn::ext::IdentExt;
use syn::punctuated::Punctuated;
use syn::visit::{self, Visit};

/// Each layer and the layers it may import (`crate::<layer>`), lowest first.
/// ARCHITECTURE.md's table says the same (a test holds the two together).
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
        &["report", "io", "model", "core", "config", "math"],
    ),
    (
        "testing",
        &[
            "daemon", "sim", "report", "io", "model", "core", "config", "math",
        ],
    ),
];

/// The binary edge: `src/main.rs` and `src/cli/`, a crate of its own that
/// may use everything.
const BIN_LAYER: &str = "cli";

/// The library's crate name, as the binary spells it.
const LIB_CRATE: &str = "chainrig";

/// The pure layers: no IO, no clock, no threads, no randomness, no
/// iteration-order surprises. What they compute depends on their inputs only.
const PURE: &[&str] = &["math", "config", "core", "model"];

/// The only external crates a pure layer may name, and what they are for.
const PURE_CRATES: &[(&str, &str)] = &[
    ("std", "the standard library, less what BANNED lists"),
    ("core", "the same, as `core`"),
    ("alloc", "the same, as `alloc`"),
    ("serde", "(de)serialisation traits and derives"),
    ("serde_json", "JSON text and values, in memory"),
    ("thiserror", "error derives"),
    ("statrs", "Student-t quantiles"),
    ("can_dbc", "DBC text parsing"),
    ("toml", "TOML text parsing"),
    ("jiff", "calendar arithmetic, less its clock reads"),
    ("sha2", "a digest of a config's text: a pure function"),
    (
        "csv",
        "CSV text in memory (tables in a config, a model grid); its file paths are IO methods",
    ),
    (
        "serde_path_to_error",
        "the failing key's path in a deserialisation error",
    ),
    (
        "schemars",
        "JSON Schema derives of the types recordings carry",
    ),
    (
        "can_dbc_pest",
        "the DBC grammar can_dbc parses with: one signal line re-parsed for its error",
    ),
    (
        "pest",
        "that grammar's token tracking (a process-wide switch, on only for that re-parse)",
    ),
];

/// What a pure layer must not touch inside the allowed crates: a path
/// starting with these segments (`core::` and `alloc::` read as `std::`).
const BANNED: &[(&[&str], &str)] = &[
    (&["std", "fs"], "file IO"),
    // Addresses are values (config validates daemon.listen); sockets and
    // name lookups are IO.
    (&["std", "net", "TcpStream"], "sockets"),
    (&["std", "net", "TcpListener"], "sockets"),
    (&["std", "net", "UdpSocket"], "sockets"),
    (&["std", "net", "ToSocketAddrs"], "name lookups"),
    (&["std", "net", "Shutdown"], "sockets"),
    (&["std", "net", "Incoming"], "sockets"),
    (&["std", "thread"], "threads"),
    (&["std", "process"], "processes"),
    (&["std", "env"], "the environment"),
    (&["std", "os"], "OS-specific IO"),
    (&["std", "io", "stdin"], "the terminal"),
    (&["std", "io", "stdout"], "the terminal"),
    (&["std", "io", "stderr"], "the terminal"),
    (&["std", "io", "Stdin"], "the terminal"),
    (&["std", "io", "Stdout"], "the terminal"),
    (&["std", "io", "Stderr"], "the terminal"),
    (&["std", "io", "StdinLock"], "the terminal"),
    (&["std", "io", "StdoutLock"], "the terminal"),
    (&["std", "io", "StderrLock"], "the terminal"),
    (&["std", "time", "Instant"], "a clock read"),
    (&["std", "time", "SystemTime"], "a clock read"),
    (&["std", "time", "UNIX_EPOCH"], "a clock read"),
    (&["std", "collections", "HashMap"], "hash iteration order"),
    (&["std", "collections", "HashSet"], "hash iteration order"),
    (&["std", "collections", "hash_map"], "hash iteration order"),
    (&["std", "collections", "hash_set"], "hash iteration order"),
    (&["std", "hash", "RandomState"], "randomness"),
    (&["std", "random"], "randomness"),
    (&["std", "sync", "Mutex"], "shared mutable state"),
    (&["std", "sync", "MutexGuard"], "shared mutable state"),
    (&["std", "sync", "RwLock"], "shared mutable state"),
    (&["std", "sync", "RwLockReadGuard"], "shared mutable state"),
    (&["std", "sync", "RwLockWriteGuard"], "shared mutable state"),
    (&["std", "sync", "mpsc"], "threads' channels"),
    (&["std", "sync", "mpmc"], "threads' channels"),
    (&["std", "sync", "atomic"], "shared mutable state"),
    (&["std", "sync", "Condvar"], "threads"),
    (&["std", "sync", "Barrier"], "threads"),
    (&["std", "sync", "Once"], "global state"),
    (&["std", "sync", "OnceLock"], "global state"),
    (&["std", "sync", "LazyLock"], "global state"),
    (&["std", "println"], "printing"),
    (&["std", "print"], "printing"),
    (&["std", "eprintln"], "printing"),
    (&["std", "eprint"], "printing"),
    (&["std", "dbg"], "printing"),
];

/// Methods that do IO on a plain value (`Path::exists`, `str::to_socket_addrs`):
/// no path names them, so a pure layer may call none by these names.
const IO_METHODS: &[&str] = &[
    "exists",
    "try_exists",
    "metadata",
    "symlink_metadata",
    "read_dir",
    "read_link",
    "canonicalize",
    "is_file",
    "is_dir",
    "is_symlink",
    "to_socket_addrs",
    "from_path",
];

/// The standard library's macros, which a bare `name!` means unless a
/// `use` or a `macro_rules!` of the crate says otherwise.
const STD_MACROS: &[&str] = &[
    "assert",
    "assert_eq",
    "assert_ne",
    "cfg",
    "column",
    "compile_error",
    "concat",
    "dbg",
    "debug_assert",
    "debug_assert_eq",
    "debug_assert_ne",
    "env",
    "eprint",
    "eprintln",
    "file",
    "format",
    "format_args",
    "include",
    "include_bytes",
    "include_str",
    "line",
    "matches",
    "module_path",
    "option_env",
    "panic",
    "print",
    "println",
    "stringify",
    "thread_local",
    "todo",
    "unimplemented",
    "unreachable",
    "vec",
    "write",
    "writeln",
];

const PRIMITIVES: &[&str] = &[
    "bool", "char", "str", "u8", "u16", "u32", "u64", "u128", "usize", "i8", "i16", "i32", "i64",
    "i128", "isize", "f16", "f32", "f64", "f128",
];

// ---------------------------------------------------------------------------
// Paths and their resolution

#[derive(Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Debug)]
enum Krate {
    Lib,
    Bin,
}

/// A resolved path: into one of our crates (`krate`) from its root, or into
/// an external crate (`krate: None`, the crate's name first). A
/// speculative one comes from a glob of an external module, which may or
/// may not hold the name.
#[derive(Clone, PartialEq, Eq, Debug)]
struct Res {
    krate: Option<Krate>,
    segs: Vec<String>,
    speculative: bool,
}

impl Res {
    fn ours(k: Krate, segs: Vec<String>) -> Res {
        Res {
            krate: Some(k),
            segs,
            speculative: false,
        }
    }
    fn external(segs: Vec<String>) -> Res {
        Res {
            krate: None,
            segs,
            speculative: false,
        }
    }
    fn join(&self, rest: &[String]) -> Res {
        let mut r = self.clone();
        r.segs.extend(rest.iter().cloned());
        r
    }
    fn show(&self) -> String {
        match self.krate {
            Some(_) => format!("crate::{}", self.segs.join("::")),
            None => self.segs.join("::"),
        }
    }
}

/// Where a resolved path of ours leads once `use` and `pub use` are
/// followed: an item defined in a module, or a module itself.
#[derive(Clone, PartialEq, Eq, Debug)]
enum Canon {
    Item(Krate, Vec<String>, String),
    Module(Krate, Vec<String>),
    External(Res),
}

/// A `use` path before resolution.
#[derive(Clone, Debug)]
struct RawPath {
    leading: bool,
    segs: Vec<String>,
}

#[derive(Default, Debug, Clone)]
struct Lookup {
    definite: Vec<Res>,
    speculative: Vec<Res>,
}

#[derive(Default, Debug)]
struct Module {
    file: usize,
    /// Names defined here, and whether they are visible outside.
    defs: BTreeMap<String, bool>,
    /// Names a `use` brings in, and whether the `use` is `pub`.
    uses: BTreeMap<String, Vec<(RawPath, bool)>>,
    globs: Vec<(RawPath, bool)>,
}

type LookupKey = (Krate, Vec<String>, String, bool);

#[derive(Default)]
struct Table {
    modules: BTreeMap<(Krate, Vec<String>), Module>,
    /// `macro_rules!` names and the module that defines each.
    macros: BTreeMap<(Krate, String), Vec<String>>,
    /// Modules declared `#[cfg(test)] mod x;`, whose files are test code.
    test_modules: BTreeSet<(Krate, Vec<String>)>,
    /// Lookups done, and those under way (a `use` loop finds nothing).
    memo: RefCell<BTreeMap<LookupKey, Lookup>>,
    busy: RefCell<BTreeSet<LookupKey>>,
}

const MAX_DEPTH: usize = 24;

impl Table {
    fn module(&self, k: Krate, m: &[String]) -> Option<&Module> {
        self.modules.get(&(k, m.to_vec()))
    }

    fn is_module(&self, k: Krate, m: &[String]) -> bool {
        self.modules.contains_key(&(k, m.to_vec()))
    }

    /// The name `name` in module `m`, asked from module `from`.
    fn lookup(&self, k: Krate, m: &[String], name: &str, from: &[String], depth: usize) -> Lookup {
        let key = (k, m.to_vec(), name.to_string(), from.starts_with(m));
        if let Some(l) = self.memo.borrow().get(&key) {
            return l.clone();
        }
        if depth > MAX_DEPTH || !self.busy.borrow_mut().insert(key.clone()) {
            return Lookup::default();
        }
        let l = self.lookup_uncached(k, m, name, key.3, depth);
        self.busy.borrow_mut().remove(&key);
        self.memo.borrow_mut().insert(key, l.clone());
        l
    }

    fn lookup_uncached(
        &self,
        k: Krate,
        m: &[String],
        name: &str,
        sees_private: bool,
        depth: usize,
    ) -> Lookup {
        let mut out = Lookup::default();
        let Some(module) = self.module(k, m) else {
            return out;
        };
        let mut child = m.to_vec();
        child.push(name.to_string());
        if self.is_module(k, &child) || module.defs.get(name).is_some_and(|&p| p || sees_private) {
            out.definite.push(Res::ours(k, child));
            return out;
        }
        for (raw, public) in module.uses.get(name).into_iter().flatten() {
            if *public || sees_private {
                let l = self.resolve_raw(k, m, raw, depth + 1);
                out.definite.extend(l.definite);
                out.speculative.extend(l.speculative);
            }
        }
        if !out.definite.is_empty() {
            return out;
        }
        for (raw, public) in &module.globs {
            if !(*public || sees_private) {
                continue;
            }
            let target = self.resolve_raw(k, m, raw, depth + 1);
            for t in target.definite {
                match t.krate {
                    Some(k2) => {
                        let l = self.lookup(k2, &t.segs, name, m, depth + 1);
                        out.definite.extend(l.definite);
                        out.speculative.extend(l.speculative);
                    }
                    None => {
                        let mut s = t.join(&[name.to_string()]);
                        s.speculative = true;
                        out.speculative.push(s);
                    }
                }
            }
        }
        out
    }

    /// A `use` path written in module `m`.
    fn resolve_raw(&self, k: Krate, m: &[String], raw: &RawPath, depth: usize) -> Lookup {
        if let Some(r) = special_start(k, m, raw.leading, &raw.segs) {
            return Lookup {
                definite: r.into_iter().collect(),
                speculative: Vec::new(),
            };
        }
        let first = &raw.segs[0];
        let rest = &raw.segs[1..];
        let l = self.lookup(k, m, first, m, depth + 1);
        if !l.definite.is_empty() {
            return Lookup {
                definite: l.definite.iter().map(|r| r.join(rest)).collect(),
                speculative: Vec::new(),
            };
        }
        Lookup {
            definite: vec![external_start(k, &raw.segs)],
            speculative: l.speculative.iter().map(|r| r.join(rest)).collect(),
        }
    }

    /// Follows a path of ours through modules, `use` and `pub use` to the
    /// item or module it names.
    fn canon(&self, res: &Res, depth: usize) -> Vec<Canon> {
        let Some(k) = res.krate else {
            return vec![Canon::External(res.clone())];
        };
        let mut cur: Vec<String> = Vec::new();
        for (i, s) in res.segs.iter().enumerate() {
            let mut child = cur.clone();
            child.push(s.clone());
            if self.is_module(k, &child) {
                cur = child;
                continue;
            }
            let item = || vec![Canon::Item(k, cur.clone(), s.clone())];
            let Some(module) = self.module(k, &cur) else {
                return item();
            };
            if module.defs.contains_key(s) || depth > MAX_DEPTH {
                return item();
            }
            let l = self.lookup(k, &cur, s, &cur, depth + 1);
            let rest = &res.segs[i + 1..];
            if !l.definite.is_empty() {
                return l
                    .definite
                    .iter()
                    .flat_map(|r| self.canon(&r.join(rest), depth + 1))
                    .collect();
            }
            if !l.speculative.is_empty() {
                return l
                    .speculative
                    .iter()
                    .map(|r| Canon::External(r.join(rest)))
                    .collect();
            }
            return item();
        }
        vec![Canon::Module(k, cur)]
    }
}

/// `crate::`, `$crate::`, `self::`, `super::` and leading `::` paths, which
/// need no name looked up.
fn special_start(k: Krate, m: &[String], leading: bool, segs: &[String]) -> Option<Vec<Res>> {
    if leading {
        return Some(vec![external_start(k, segs)]);
    }
    let first = segs.first()?;
    match first.as_str() {
        "crate" | "$crate" => Some(vec![Res::ours(k, segs[1..].to_vec())]),
        "self" => Some(vec![Res::ours(k, [m, &segs[1..]].concat())]),
        "super" => {
            let n = segs.iter().take_while(|s| *s == "super").count();
            // A `super` above the crate root does not compile; nothing to say.
            let up = m.len().checked_sub(n)?;
            Some(vec![Res::ours(k, [&m[..up], &segs[n..]].concat())])
        }
        _ => None,
    }
}

/// A path naming an external crate; from the binary, `chainrig::` is ours.
fn external_start(k: Krate, segs: &[String]) -> Res {
    if k == Krate::Bin && segs.first().is_some_and(|s| s == LIB_CRATE) {
        Res::ours(Krate::Lib, segs[1..].to_vec())
    } else {
        Res::external(segs.to_vec())
    }
}

fn ident(i: &syn::Ident) -> String {
    i.unraw().to_string()
}

fn line(s: Span) -> usize {
    s.start().line
}

/// A `use` tree's leaves: (path, the name it brings in or None for `_`,
/// line), and its globs as (prefix, line).
#[derive(Default)]
struct UseLeaves {
    names: Vec<(Vec<String>, Option<String>, usize)>,
    globs: Vec<(Vec<String>, usize)>,
}

fn flatten_use(tree: &syn::UseTree, prefix: &mut Vec<String>, out: &mut UseLeaves) {
    match tree {
        syn::UseTree::Path(p) => {
            prefix.push(ident(&p.ident));
            flatten_use(&p.tree, prefix, out);
            prefix.pop();
        }
        syn::UseTree::Name(n) => {
            let name = ident(&n.ident);
            if name == "self" {
                out.names
                    .push((prefix.clone(), prefix.last().cloned(), line(n.ident.span())));
            } else {
                let mut p = prefix.clone();
                p.push(name.clone());
                out.names.push((p, Some(name), line(n.ident.span())));
            }
        }
        syn::UseTree::Rename(r) => {
            let name = ident(&r.ident);
            let mut p = prefix.clone();
            if name != "self" {
                p.push(name);
            }
            let alias = ident(&r.rename);
            let alias = (alias != "_").then_some(alias);
            out.names.push((p, alias, line(r.rename.span())));
        }
        syn::UseTree::Glob(g) => out.globs.push((prefix.clone(), line(g.star_token.span))),
        syn::UseTree::Group(g) => {
            for t in &g.items {
                flatten_use(t, prefix, out);
            }
        }
    }
}

fn item_attrs(item: &syn::Item) -> &[syn::Attribute] {
    use syn::Item::*;
    match item {
        Const(i) => &i.attrs,
        Enum(i) => &i.attrs,
        ExternCrate(i) => &i.attrs,
        Fn(i) => &i.attrs,
        ForeignMod(i) => &i.attrs,
        Impl(i) => &i.attrs,
        Macro(i) => &i.attrs,
        Mod(i) => &i.attrs,
        Static(i) => &i.attrs,
        Struct(i) => &i.attrs,
        Trait(i) => &i.attrs,
        TraitAlias(i) => &i.attrs,
        Type(i) => &i.attrs,
        Union(i) => &i.attrs,
        Use(i) => &i.attrs,
        _ => &[],
    }
}

fn item_name(item: &syn::Item) -> Option<(String, bool)> {
    use syn::Item::*;
    let public = |v: &syn::Visibility| !matches!(v, syn::Visibility::Inherited);
    match item {
        Const(i) => Some((ident(&i.ident), public(&i.vis))),
        Enum(i) => Some((ident(&i.ident), public(&i.vis))),
        Fn(i) => Some((ident(&i.sig.ident), public(&i.vis))),
        Mod(i) => Some((ident(&i.ident), public(&i.vis))),
        Static(i) => Some((ident(&i.ident), public(&i.vis))),
        Struct(i) => Some((ident(&i.ident), public(&i.vis))),
        Trait(i) => Some((ident(&i.ident), public(&i.vis))),
        TraitAlias(i) => Some((ident(&i.ident), public(&i.vis))),
        Type(i) => Some((ident(&i.ident), public(&i.vis))),
        Union(i) => Some((ident(&i.ident), public(&i.vis))),
        Macro(i) => i.ident.as_ref().map(|n| (ident(n), false)),
        _ => None,
    }
}

/// `#[cfg(test)]`, `#[cfg(all(test, …))]`: code compiled for tests only.
fn is_test_cfg(attrs: &[syn::Attribute]) -> bool {
    attrs.iter().any(|a| {
        a.path().is_ident("cfg")
            && matches!(&a.meta, syn::Meta::List(l) if {
                let words = token_idents(&l.tokens);
                words.iter().any(|w| w == "test") && !words.iter().any(|w| w == "not")
            })
    })
}

fn token_idents(ts: &TokenStream) -> Vec<String> {
    let mut out = Vec::new();
    for t in ts.clone() {
        match t {
            TokenTree::Ident(i) => out.push(i.to_string()),
            TokenTree::Group(g) => out.extend(token_idents(&g.stream())),
            _ => {}
        }
    }
    out
}

/// Pass one: what each module defines, imports and globs.
fn collect(table: &mut Table, k: Krate, m: &[String], file: usize, items: &[syn::Item]) {
    table.modules.entry((k, m.to_vec())).or_default().file = file;
    for item in items {
        if let Some((name, public)) = item_name(item) {
            let module = table.modules.get_mut(&(k, m.to_vec())).unwrap();
            module.defs.insert(name.clone(), public);
            if matches!(item, syn::Item::Macro(_)) {
                table.macros.entry((k, name)).or_insert_with(|| m.to_vec());
            }
        }
        match item {
            syn::Item::Use(u) => {
                let public = !matches!(u.vis, syn::Visibility::Inherited);
                let mut leaves = UseLeaves::default();
                flatten_use(&u.tree, &mut Vec::new(), &mut leaves);
                let leading = u.leading_colon.is_some();
                let module = table.modules.get_mut(&(k, m.to_vec())).unwrap();
                for (segs, name, _) in leaves.names {
                    if let Some(name) = name {
                        module
                            .uses
                            .entry(name)
                            .or_default()
                            .push((RawPath { leading, segs }, public));
                    }
                }
                for (segs, _) in leaves.globs {
                    module.globs.push((RawPath { leading, segs }, public));
                }
            }
            syn::Item::ExternCrate(e) => {
                let name = ident(e.rename.as_ref().map_or(&e.ident, |r| &r.1));
                // `extern crate self as x;` makes `x::` our own crate.
                let raw = if e.ident == "self" {
                    RawPath {
                        leading: false,
                        segs: vec!["crate".into()],
                    }
                } else {
                    RawPath {
                        leading: true,
                        segs: vec![ident(&e.ident)],
                    }
                };
                let module = table.modules.get_mut(&(k, m.to_vec())).unwrap();
                module.uses.entry(name).or_default().push((raw, false));
            }
            syn::Item::ForeignMod(f) => {
                let module = table.modules.get_mut(&(k, m.to_vec())).unwrap();
                for fi in &f.items {
                    let name = match fi {
                        syn::ForeignItem::Fn(f) => Some(&f.sig.ident),
                        syn::ForeignItem::Static(s) => Some(&s.ident),
                        syn::ForeignItem::Type(t) => Some(&t.ident),
                        _ => None,
                    };
                    if let Some(n) = name {
                        module.defs.insert(ident(n), false);
                    }
                }
            }
            syn::Item::Mod(md) => {
                let mut sub = m.to_vec();
                sub.push(ident(&md.ident));
                match &md.content {
                    Some((_, inner)) => collect(table, k, &sub, file, inner),
                    None if is_test_cfg(&md.attrs) => {
                        table.test_modules.insert((k, sub));
                    }
                    None => {}
                }
            }
            _ => {}
        }
    }
}

// ---------------------------------------------------------------------------
// Pass two: every path in a file, resolved

/// One path in the code, resolved.
#[derive(Debug)]
struct Ref {
    line: usize,
    res: Res,
    /// The path as written (`fs::read`, `println!`).
    text: String,
    is_macro: bool,
    in_test: bool,
    /// A `pub use` at the file's top level: a re-export, the module's face.
    reexport: bool,
}

#[derive(Default)]
struct Scope {
    aliases: BTreeMap<String, Vec<Res>>,
    globs: Vec<Res>,
    /// Items local to the block: they shadow a name everywhere.
    items: BTreeSet<String>,
    /// Bindings (`let x`, parameters, patterns): they shadow a name only
    /// where it stands alone as a value.
    bindings: BTreeSet<String>,
}

#[derive(Clone, Copy, PartialEq)]
enum Ctx {
    Use,
    /// A path in a type, a pattern, a trait bound, a multi-segment value.
    Path,
    /// A single-segment path in value position: never a module.
    Value,
    Macro,
}

enum First {
    Local,
    Found(Lookup),
}

struct Walker<'a> {
    table: &'a Table,
    krate: Krate,
    module: Vec<String>,
    blocks: Vec<Scope>,
    test_depth: usize,
    inline_depth: usize,
    refs: Vec<Ref>,
    unsafe_at: Vec<usize>,
    allows_unsafe_at: Vec<usize>,
    /// Method calls by name, with line and whether in test code.
    methods: Vec<(usize, String, bool)>,
    /// `#[path]` on a module and `include!`: code the checker cannot place.
    misplaced: Vec<(usize, String)>,
}

impl<'a> Walker<'a> {
    fn lookup_first(&self, name: &str, value: bool) -> First {
        for scope in self.blocks.iter().rev() {
            if let Some(rs) = scope.aliases.get(name) {
                return First::Found(Lookup {
                    definite: rs.clone(),
                    speculative: Vec::new(),
                });
            }
            if scope.items.contains(name) || (value && scope.bindings.contains(name)) {
                return First::Local;
            }
            let mut l = Lookup::default();
            for g in &scope.globs {
                match g.krate {
                    Some(k) => {
                        let found = self.table.lookup(k, &g.segs, name, &self.module, 0);
                        l.definite.extend(found.definite);
                        l.speculative.extend(found.speculative);
                    }
                    None => {
                        let mut s = g.join(&[name.to_string()]);
                        s.speculative = true;
                        l.speculative.push(s);
                    }
                }
            }
            if !l.definite.is_empty() {
                return First::Found(l);
            }
        }
        First::Found(
            self.table
                .lookup(self.krate, &self.module, name, &self.module, 0),
        )
    }

    /// Whether `name` comes from an explicit `use` in scope (not a glob).
    fn is_alias(&self, name: &str) -> bool {
        self.blocks.iter().any(|s| s.aliases.contains_key(name))
            || self
                .table
                .module(self.krate, &self.module)
                .is_some_and(|m| m.uses.contains_key(name))
    }

    fn resolve(&self, leading: bool, segs: &[String], ctx: Ctx) -> Vec<Res> {
        if segs.is_empty() {
            return Vec::new();
        }
        if let Some(r) = special_start(self.krate, &self.module, leading, segs) {
            // `self` alone is the receiver, `crate`/`super` alone a visibility.
            return if segs.len() == 1 && ctx != Ctx::Use {
                Vec::new()
            } else {
                r
            };
        }
        let first = &segs[0];
        let rest = &segs[1..];
        if first == "Self" {
            return Vec::new();
        }
        let l = match self.lookup_first(first, ctx == Ctx::Value) {
            First::Local => return Vec::new(),
            First::Found(l) => l,
        };
        if !l.definite.is_empty() {
            return l
                .definite
                .iter()
                .map(|r| r.join(rest))
                // A value standing alone is never a module.
                .filter(|r| {
                    ctx != Ctx::Value || !r.krate.is_some_and(|k| self.table.is_module(k, &r.segs))
                })
                .collect();
        }
        let mut out: Vec<Res> = l.speculative.iter().map(|r| r.join(rest)).collect();
        match ctx {
            Ctx::Use => out.push(external_start(self.krate, segs)),
            Ctx::Macro if segs.len() == 1 => {
                if let Some(m) = self.table.macros.get(&(self.krate, first.clone())) {
                    out.push(Res::ours(self.krate, [m.as_slice(), segs].concat()));
                } else if STD_MACROS.contains(&first.as_str()) {
                    out.push(Res::external(vec!["std".into(), first.clone()]));
                }
            }
            _ => {
                let typeish = first.starts_with(|c: char| c.is_ascii_uppercase())
                    || PRIMITIVES.contains(&first.as_str());
                if segs.len() > 1 && !typeish {
                    out.push(external_start(self.krate, segs));
                }
            }
        }
        out
    }

    fn push(&mut self, line: usize, res: Vec<Res>, text: String, is_macro: bool, reexport: bool) {
        for r in res {
            self.refs.push(Ref {
                line,
                res: r,
                text: text.clone(),
                is_macro,
                in_test: self.test_depth > 0,
                reexport,
            });
        }
    }

    fn path_segs(p: &syn::Path) -> Vec<String> {
        p.segments.iter().map(|s| ident(&s.ident)).collect()
    }

    fn record_path(&mut self, p: &syn::Path, ctx: Ctx) {
        let segs = Self::path_segs(p);
        let Some(first) = p.segments.first() else {
            return;
        };
        let at = line(first.ident.span());
        let res = self.resolve(p.leading_colon.is_some(), &segs, ctx);
        let text = format!(
            "{}{}{}",
            if p.leading_colon.is_some() { "::" } else { "" },
            segs.join("::"),
            if ctx == Ctx::Macro { "!" } else { "" }
        );
        self.push(at, res, text, ctx == Ctx::Macro, false);
    }

    /// A `<T>::x` path: `T` and `x` as one path when `T` is a plain path.
    fn qualified(&mut self, qself: Option<&syn::QSelf>, path: &syn::Path, value: bool) {
        match qself {
            Some(q) => {
                if let (0, syn::Type::Path(tp)) = (q.position, &*q.ty)
                    && tp.qself.is_none()
                    && let Some(first) = tp.path.segments.first()
                {
                    let mut segs = Self::path_segs(&tp.path);
                    segs.extend(Self::path_segs(path));
                    let res = self.resolve(tp.path.leading_colon.is_some(), &segs, Ctx::Path);
                    self.push(line(first.ident.span()), res, segs.join("::"), false, false);
                }
                self.visit_type(&q.ty);
                if q.position > 0 {
                    self.record_path(path, Ctx::Path);
                }
                for s in &path.segments {
                    self.visit_path_arguments(&s.arguments);
                }
            }
            None => {
                let ctx = if value && path.segments.len() == 1 && path.leading_colon.is_none() {
                    Ctx::Value
                } else {
                    Ctx::Path
                };
                self.record_path(path, ctx);
                for s in &path.segments {
                    self.visit_path_arguments(&s.arguments);
                }
            }
        }
    }

    /// A scope for a block's statements: its `use`s and local items.
    fn scope_for(&self, stmts: &[syn::Stmt]) -> Scope {
        let mut scope = Scope::default();
        for s in stmts {
            let syn::Stmt::Item(item) = s else { continue };
            if let syn::Item::Use(u) = item {
                let mut leaves = UseLeaves::default();
                flatten_use(&u.tree, &mut Vec::new(), &mut leaves);
                let leading = u.leading_colon.is_some();
                for (segs, name, _) in leaves.names {
                    if let Some(name) = name {
                        let res = self.resolve(leading, &segs, Ctx::Use);
                        scope.aliases.entry(name).or_default().extend(res);
                    }
                }
                for (segs, _) in leaves.globs {
                    scope.globs.extend(self.resolve(leading, &segs, Ctx::Use));
                }
            } else if let Some((name, _)) = item_name(item) {
                scope.items.insert(name);
            }
        }
        scope
    }

    /// Macro input: tried as expressions, statements and items, in that
    /// order; else its tokens are scanned for paths.
    fn macro_body(&mut self, tokens: &TokenStream) {
        let exprs = syn::parse::Parser::parse2(
            Punctuated::<syn::Expr, syn::Token![,]>::parse_terminated,
            tokens.clone(),
        );
        if let Ok(exprs) = exprs {
            for e in &exprs {
                self.visit_expr(e);
            }
            return;
        }
        if let Ok(stmts) = syn::parse::Parser::parse2(syn::Block::parse_within, tokens.clone()) {
            let scope = self.scope_for(&stmts);
            self.blocks.push(scope);
            for s in &stmts {
                self.visit_stmt(s);
            }
            self.blocks.pop();
            return;
        }
        if let Ok(file) = syn::parse2::<syn::File>(tokens.clone()) {
            for item in &file.items {
                self.visit_item(item);
            }
            return;
        }
        self.scan_tokens(tokens);
    }

    /// Paths (`a::b::c`, `::a::b`, `$crate::a`) in raw tokens, and `unsafe`.
    fn scan_tokens(&mut self, tokens: &TokenStream) {
        let toks: Vec<TokenTree> = tokens.clone().into_iter().collect();
        let is_colon2 = |i: usize| {
            matches!(toks.get(i), Some(TokenTree::Punct(p)) if p.as_char() == ':' && p.spacing() == Spacing::Joint)
                && matches!(toks.get(i + 1), Some(TokenTree::Punct(p)) if p.as_char() == ':')
        };
        let mut i = 0;
        while i < toks.len() {
            match &toks[i] {
                TokenTree::Group(g) => {
                    self.scan_tokens(&g.stream());
                    i += 1;
                }
                TokenTree::Ident(id) if id == "unsafe" => {
                    self.unsafe_at.push(line(id.span()));
                    i += 1;
                }
                TokenTree::Punct(p) if p.as_char() == '$' => {
                    // `$name` is a macro variable; `$crate` starts a path.
                    match toks.get(i + 1) {
                        Some(TokenTree::Ident(id)) if id == "crate" => {
                            i = self.scan_path(&toks, i + 1, false, "$crate".into(), &is_colon2);
                        }
                        _ => i += 2,
                    }
                }
                TokenTree::Punct(p)
                    if p.as_char() == ':'
                        && is_colon2(i)
                        && matches!(toks.get(i + 2), Some(TokenTree::Ident(_))) =>
                {
                    // After a name, a `>` or a group, `::` goes on a path
                    // (`Vec::<u8>::new`); elsewhere it starts one.
                    let preceded_by_path = i > 0
                        && match &toks[i - 1] {
                            TokenTree::Ident(_) | TokenTree::Group(_) => true,
                            TokenTree::Punct(p) => p.as_char() == '>',
                            TokenTree::Literal(_) => false,
                        };
                    if preceded_by_path {
                        i += 2;
                    } else if let Some(TokenTree::Ident(id)) = toks.get(i + 2) {
                        i = self.scan_path(&toks, i + 2, true, ident(id), &is_colon2);
                    }
                }
                TokenTree::Ident(id) => {
                    i = self.scan_path(&toks, i, false, ident(id), &is_colon2);
                }
                _ => i += 1,
            }
        }
    }

    fn scan_path(
        &mut self,
        toks: &[TokenTree],
        start: usize,
        leading: bool,
        first: String,
        is_colon2: &dyn Fn(usize) -> bool,
    ) -> usize {
        let at = line(toks[start].span());
        let mut segs = vec![first];
        let mut i = start + 1;
        while is_colon2(i) {
            match toks.get(i + 2) {
                Some(TokenTree::Ident(id)) => {
                    segs.push(ident(id));
                    i += 3;
                }
                // `a::<T>` or `a::{..}`: the path so far.
                _ => break,
            }
        }
        let bang = matches!(toks.get(i), Some(TokenTree::Punct(p)) if p.as_char() == '!')
            && matches!(toks.get(i + 1), Some(TokenTree::Group(g)) if g.delimiter() != Delimiter::None);
        if segs[0] == "$crate" {
            segs[0] = "crate".into();
        }
        let ctx = if bang { Ctx::Macro } else { Ctx::Path };
        if segs.len() > 1 || leading || bang || self.is_alias(&segs[0]) {
            let res = self.resolve(leading, &segs, ctx);
            let text = format!(
                "{}{}{}",
                if leading { "::" } else { "" },
                segs.join("::"),
                if bang { "!" } else { "" }
            );
            self.push(at, res, text, bang, false);
        }
        i
    }

    fn with_scope(&mut self, f: impl FnOnce(&mut Self)) {
        self.blocks.push(Scope::default());
        f(self);
        self.blocks.pop();
    }
}

impl<'ast> Visit<'ast> for Walker<'_> {
    fn visit_item(&mut self, i: &'ast syn::Item) {
        let test = is_test_cfg(item_attrs(i));
        self.test_depth += usize::from(test);
        visit::visit_item(self, i);
        self.test_depth -= usize::from(test);
    }

    fn visit_item_mod(&mut self, m: &'ast syn::ItemMod) {
        for a in &m.attrs {
            self.visit_attribute(a);
        }
        if let Some((_, items)) = &m.content {
            let saved = std::mem::take(&mut self.blocks);
            self.module.push(ident(&m.ident));
            self.inline_depth += 1;
            for item in items {
                self.visit_item(item);
            }
            self.inline_depth -= 1;
            self.module.pop();
            self.blocks = saved;
        }
    }

    fn visit_item_use(&mut self, u: &'ast syn::ItemUse) {
        for a in &u.attrs {
            self.visit_attribute(a);
        }
        let mut leaves = UseLeaves::default();
        flatten_use(&u.tree, &mut Vec::new(), &mut leaves);
        let leading = u.leading_colon.is_some();
        let reexport = !matches!(u.vis, syn::Visibility::Inherited)
            && self.inline_depth == 0
            && self.blocks.is_empty();
        let lead = if leading { "::" } else { "" };
        let mut paths: Vec<(Vec<String>, usize, String)> = leaves
            .names
            .into_iter()
            .map(|(segs, _, l)| {
                let text = format!("use {lead}{}", segs.join("::"));
                (segs, l, text)
            })
            .collect();
        paths.extend(leaves.globs.into_iter().map(|(segs, l)| {
            let text = format!("use {lead}{}::*", segs.join("::"));
            (segs, l, text)
        }));
        for (segs, l, text) in paths {
            let res = self.resolve(leading, &segs, Ctx::Use);
            self.push(l, res, text, false, reexport);
        }
    }

    fn visit_item_extern_crate(&mut self, e: &'ast syn::ItemExternCrate) {
        let name = ident(&e.ident);
        if name != "self" {
            let res = vec![external_start(self.krate, std::slice::from_ref(&name))];
            self.push(
                line(e.ident.span()),
                res,
                format!("extern crate {name}"),
                false,
                false,
            );
        }
    }

    fn visit_item_macro(&mut self, m: &'ast syn::ItemMacro) {
        for a in &m.attrs {
            self.visit_attribute(a);
        }
        if m.ident.is_some() {
            // A `macro_rules!` body: its paths as written at the definition.
            self.scan_tokens(&m.mac.tokens);
        } else {
            self.visit_macro(&m.mac);
        }
    }

    fn visit_macro(&mut self, m: &'ast syn::Macro) {
        if m.path.is_ident("include") {
            self.misplaced.push((
                line(m.path.segments[0].ident.span()),
                "`include!` pastes in code that no rule sees".into(),
            ));
        }
        self.record_path(&m.path, Ctx::Macro);
        self.macro_body(&m.tokens);
    }

    fn visit_attribute(&mut self, a: &'ast syn::Attribute) {
        let path = a.path();
        let name = path.get_ident().map(ident);
        match name.as_deref() {
            Some("path") => self.misplaced.push((
                line(path.segments[0].ident.span()),
                "`#[path]` puts a module where its file path does not say".into(),
            )),
            Some("unsafe" | "no_mangle" | "export_name" | "link_section") => {
                self.unsafe_at.push(line(path.segments[0].ident.span()));
            }
            Some("allow" | "expect" | "warn" | "cfg_attr") => {
                if let syn::Meta::List(l) = &a.meta
                    && token_idents(&l.tokens).iter().any(|w| w == "unsafe_code")
                {
                    self.allows_unsafe_at
                        .push(line(path.segments[0].ident.span()));
                }
            }
            Some("derive") => {
                if let Ok(paths) =
                    a.parse_args_with(Punctuated::<syn::Path, syn::Token![,]>::parse_terminated)
                {
                    for p in &paths {
                        self.record_path(p, Ctx::Path);
                    }
                }
            }
            Some("serde") => {
                // `with = "path"`, `default = "path"` and the like name code.
                if let syn::Meta::List(l) = &a.meta {
                    self.serde_paths(&l.tokens);
                }
            }
            // Lint levels, conditions and docs hold no paths of code.
            Some("deny" | "forbid" | "cfg" | "doc") => {}
            _ => {
                let tool = path.segments.first().is_some_and(|s| {
                    matches!(
                        ident(&s.ident).as_str(),
                        "rustfmt" | "clippy" | "rustdoc" | "diagnostic"
                    )
                });
                if tool {
                    return;
                }
                if path.segments.len() > 1 {
                    self.record_path(path, Ctx::Path);
                }
                // Other attributes' arguments (`#[arg(value_parser = x::y)]`).
                match &a.meta {
                    syn::Meta::List(l) => self.scan_tokens(&l.tokens),
                    syn::Meta::NameValue(nv) => self.visit_expr(&nv.value),
                    syn::Meta::Path(_) => {}
                }
            }
        }
    }

    fn visit_visibility(&mut self, _: &'ast syn::Visibility) {}

    fn visit_path(&mut self, p: &'ast syn::Path) {
        self.record_path(p, Ctx::Path);
        for s in &p.segments {
            self.visit_path_arguments(&s.arguments);
        }
    }

    fn visit_expr_path(&mut self, e: &'ast syn::ExprPath) {
        for a in &e.attrs {
            self.visit_attribute(a);
        }
        self.qualified(e.qself.as_ref(), &e.path, true);
    }

    fn visit_type_path(&mut self, t: &'ast syn::TypePath) {
        self.qualified(t.qself.as_ref(), &t.path, false);
    }

    fn visit_block(&mut self, b: &'ast syn::Block) {
        let scope = self.scope_for(&b.stmts);
        self.blocks.push(scope);
        visit::visit_block(self, b);
        self.blocks.pop();
    }

    fn visit_item_fn(&mut self, f: &'ast syn::ItemFn) {
        self.with_scope(|w| visit::visit_item_fn(w, f));
    }

    fn visit_impl_item_fn(&mut self, f: &'ast syn::ImplItemFn) {
        self.with_scope(|w| visit::visit_impl_item_fn(w, f));
    }

    fn visit_trait_item_fn(&mut self, f: &'ast syn::TraitItemFn) {
        self.with_scope(|w| visit::visit_trait_item_fn(w, f));
    }

    fn visit_expr_closure(&mut self, c: &'ast syn::ExprClosure) {
        self.with_scope(|w| visit::visit_expr_closure(w, c));
    }

    fn visit_arm(&mut self, a: &'ast syn::Arm) {
        self.with_scope(|w| visit::visit_arm(w, a));
    }

    fn visit_pat_ident(&mut self, p: &'ast syn::PatIdent) {
        if let Some(scope) = self.blocks.last_mut() {
            scope.bindings.insert(ident(&p.ident));
        }
        visit::visit_pat_ident(self, p);
    }

    fn visit_signature(&mut self, s: &'ast syn::Signature) {
        if let Some(u) = &s.unsafety {
            self.unsafe_at.push(line(u.span));
        }
        visit::visit_signature(self, s);
    }

    fn visit_expr_method_call(&mut self, e: &'ast syn::ExprMethodCall) {
        self.methods
            .push((line(e.method.span()), ident(&e.method), self.test_depth > 0));
        visit::visit_expr_method_call(self, e);
    }

    fn visit_expr_unsafe(&mut self, e: &'ast syn::ExprUnsafe) {
        self.unsafe_at.push(line(e.unsafe_token.span));
        visit::visit_expr_unsafe(self, e);
    }

    fn visit_item_impl(&mut self, i: &'ast syn::ItemImpl) {
        if let Some(u) = &i.unsafety {
            self.unsafe_at.push(line(u.span));
        }
        visit::visit_item_impl(self, i);
    }

    fn visit_item_trait(&mut self, i: &'ast syn::ItemTrait) {
        if let Some(u) = &i.unsafety {
            self.unsafe_at.push(line(u.span));
        }
        visit::visit_item_trait(self, i);
    }

    fn visit_item_foreign_mod(&mut self, i: &'ast syn::ItemForeignMod) {
        if let Some(u) = &i.unsafety {
            self.unsafe_at.push(line(u.span));
        }
        visit::visit_item_foreign_mod(self, i);
    }
}

impl Walker<'_> {
    fn serde_paths(&mut self, tokens: &TokenStream) {
        const KEYS: &[&str] = &[
            "with",
            "serialize_with",
            "deserialize_with",
            "default",
            "getter",
            "from",
            "try_from",
            "into",
            "remote",
            "bound",
        ];
        let toks: Vec<TokenTree> = tokens.clone().into_iter().collect();
        for (i, t) in toks.iter().enumerate() {
            match t {
                TokenTree::Group(g) => self.serde_paths(&g.stream()),
                TokenTree::Ident(key) if KEYS.contains(&key.to_string().as_str()) => {
                    let eq =
                        matches!(toks.get(i + 1), Some(TokenTree::Punct(p)) if p.as_char() == '=');
                    if let (true, Some(TokenTree::Literal(lit))) = (eq, toks.get(i + 2))
                        && let syn::Lit::Str(s) = syn::Lit::new(lit.clone())
                    {
                        let at = line(lit.span());
                        if let Ok(ty) = s.parse::<syn::Type>() {
                            if let syn::Type::Path(tp) = &ty {
                                let segs = Self::path_segs(&tp.path);
                                let res =
                                    self.resolve(tp.path.leading_colon.is_some(), &segs, Ctx::Path);
                                self.push(at, res, segs.join("::"), false, false);
                            }
                        } else if let Ok(wp) = s.parse_with(
                            Punctuated::<syn::WherePredicate, syn::Token![,]>::parse_terminated,
                        ) {
                            for p in &wp {
                                self.visit_where_predicate(p);
                            }
                        }
                    }
                }
                _ => {}
            }
        }
    }
}

// ---------------------------------------------------------------------------
// The rules

struct SrcFile {
    /// Relative to the src directory, with `/`: `core/canopen/sdo.rs`.
    rel: String,
    krate: Krate,
    module: Vec<String>,
    ast: Option<syn::File>,
}

/// `core/canopen/sdo.rs` → core::canopen::sdo; a mod.rs is its folder's
/// module; `main.rs` and `cli/` are the binary crate.
fn module_of(rel: &str) -> (Krate, Vec<String>) {
    let krate = if rel == "main.rs" || rel.starts_with(&format!("{BIN_LAYER}/")) {
        Krate::Bin
    } else {
        Krate::Lib
    };
    let mut parts: Vec<String> = rel.split('/').map(str::to_string).collect();
    let last = parts.pop().unwrap();
    match last.as_str() {
        "mod.rs" => {}
        "lib.rs" | "main.rs" if parts.is_empty() => {}
        _ => parts.push(last.trim_end_matches(".rs").to_string()),
    }
    (krate, parts)
}

fn layer_of(rel: &str) -> Option<&str> {
    rel.split_once('/').map(|(l, _)| l)
}

fn rust_files(root: &Path, dir: &Path, out: &mut Vec<String>) {
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            rust_files(root, &p, out);
        } else if p.extension().is_some_and(|e| e == "rs") {
            let rel = p.strip_prefix(root).unwrap();
            out.push(rel.to_string_lossy().replace('\\', "/"));
        }
    }
}

/// Problems, one per file, rule and subject; the other lines where the
/// same thing recurs are listed with the first.
#[derive(Default)]
struct Problems {
    order: Vec<(String, String, String)>,
    seen: BTreeMap<(String, String, String), (BTreeSet<usize>, String)>,
}

impl Problems {
    /// `file` relative to src/, `rule` the rule's tag, `key` what the
    /// problem is about (for grouping), `msg` the sentence.
    fn add(&mut self, file: &str, line: usize, rule: &str, key: &str, msg: String) {
        let k = (file.to_string(), rule.to_string(), key.to_string());
        match self.seen.get_mut(&k) {
            Some((lines, _)) => {
                lines.insert(line);
            }
            None => {
                self.order.push(k.clone());
                self.seen.insert(k, (BTreeSet::from([line]), msg));
            }
        }
    }

    fn into_vec(self) -> Vec<String> {
        self.order
            .iter()
            .map(|k| {
                let (lines, msg) = &self.seen[k];
                let mut ls = lines.iter();
                let first = ls.next().unwrap();
                let more: Vec<String> = ls.map(|l| l.to_string()).collect();
                let also = if more.is_empty() {
                    String::new()
                } else {
                    format!(" (also at lines {})", more.join(", "))
                };
                format!("src/{}:{first}: [{}] {msg}{also}", k.0, k.1)
            })
            .collect()
    }
}

/// Why a path, in a pure layer, breaks its purity; None if it does not.
fn impurity(r: &Res, is_macro: bool) -> Option<(String, String)> {
    let first = r.segs.first()?;
    if !PURE_CRATES.iter().any(|(c, _)| c == first) {
        return Some((
            format!("crate `{first}`"),
            "a crate not on the pure allow-list".into(),
        ));
    }
    if matches!(first.as_str(), "std" | "core" | "alloc") {
        let mut norm = r.segs.clone();
        norm[0] = "std".into();
        for (ban, what) in BANNED {
            if norm.len() >= ban.len() && norm.iter().zip(ban.iter()).all(|(a, b)| a == b) {
                // The compile-time `env!` macro is no read of the environment.
                if *ban == ["std", "env"] && is_macro && norm.len() == 2 {
                    continue;
                }
                let shown = if is_macro && norm.len() == 2 {
                    format!("{}!", ban[1])
                } else {
                    ban.join("::")
                };
                return Some((format!("`{shown}`"), what.to_string()));
            }
        }
    }
    if first == "jiff" {
        if r.segs.iter().any(|s| s == "now") {
            return Some(("`now` in jiff".into(), "a clock read".into()));
        }
        let s: Vec<&str> = r.segs.iter().map(String::as_str).collect();
        if s.starts_with(&["jiff", "tz", "TimeZone", "system"])
            || s.starts_with(&["jiff", "tz", "TimeZone", "try_system"])
            || s.starts_with(&["jiff", "tz", "db"])
        {
            return Some((
                "jiff's system time zone".into(),
                "a read of the system's time zone files".into(),
            ));
        }
    }
    None
}

/// The files ARCHITECTURE.md allows `unsafe` in: the list on the line
/// starting "`unsafe` is allowed only in".
fn unsafe_allowed_by_architecture(root: &Path) -> Result<BTreeSet<String>, String> {
    let doc_path = root.parent().unwrap_or(root).join("ARCHITECTURE.md");
    let doc =
        std::fs::read_to_string(&doc_path).map_err(|e| format!("{}: {e}", doc_path.display()))?;
    let line = doc
        .lines()
        .find(|l| l.starts_with("`unsafe` is allowed only in"))
        .ok_or("ARCHITECTURE.md has no line starting \"`unsafe` is allowed only in\"")?;
    Ok(line
        .split('`')
        .skip(1)
        .step_by(2)
        .filter(|s| s.starts_with("src/"))
        .map(|s| s.trim_start_matches("src/").to_string())
        .collect())
}

/// Every rule on one `src/` directory (ARCHITECTURE.md beside it): the
/// problems found, each naming the file, the line, the rule and what was
/// expected. Empty when the tree keeps the architecture.
fn check(root: &Path) -> Vec<String> {
    let mut problems = Problems::default();
    let layers: BTreeMap<&str, &[&str]> = LAYERS.iter().copied().collect();

    // Layout: every file in a layer folder, every folder with a documented mod.rs.
    let mut rels = Vec::new();
    rust_files(root, root, &mut rels);
    let mut entries: Vec<PathBuf> = std::fs::read_dir(root)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    entries.sort();
    for p in &entries {
        let name = p.file_name().unwrap().to_string_lossy().into_owned();
        if p.is_dir() && !layers.contains_key(name.as_str()) && name != BIN_LAYER {
            problems.add(
                &format!("{name}/"),
                1,
                "layout",
                "",
                format!(
                    "a folder that is no layer; expected one of {}, {BIN_LAYER}",
                    LAYERS.iter().map(|l| l.0).collect::<Vec<_>>().join(", ")
                ),
            );
        }
    }
    let mut folders: BTreeSet<String> = BTreeSet::new();
    for rel in &rels {
        match rel.rsplit_once('/') {
            Some((dir, _)) => {
                let mut d = String::new();
                for part in dir.split('/') {
                    d = if d.is_empty() { part.to_string() } else { format!("{d}/{part}") };
                    folders.insert(d.clone());
                }
            }
            None if rel == "lib.rs" || rel == "main.rs" => {}
            None => problems.add(
                rel,
                1,
                "layout",
                "",
                "a file outside any layer folder; expected only lib.rs and main.rs directly in src/"
                    .into(),
            ),
        }
    }
    for dir in &folders {
        match std::fs::read_to_string(root.join(dir).join("mod.rs")) {
            Ok(t) if t.starts_with("//!") => {}
            Ok(_) => problems.add(
                &format!("{dir}/mod.rs"),
                1,
                "layout",
                "",
                "must open with a //! doc saying what the folder is".into(),
            ),
            Err(_) => problems.add(
                &format!("{dir}/"),
                1,
                "layout",
                "",
                "has no mod.rs; expected one, opening with a //! doc".into(),
            ),
        }
    }
    if !rels.iter().any(|r| r == "lib.rs") {
        problems.add(
            "lib.rs",
            1,
            "layout",
            "",
            "missing; expected the library's root".into(),
        );
    }

    // Parse every file; build the table of modules.
    let mut files: Vec<SrcFile> = Vec::new();
    for rel in &rels {
        let text = std::fs::read_to_string(root.join(rel)).unwrap();
        let (krate, module) = module_of(rel);
        let ast = match syn::parse_file(&text) {
            Ok(f) => Some(f),
            Err(e) => {
                problems.add(
                    rel,
                    line(e.span()),
                    "parse",
                    "",
                    format!("does not parse ({e}); expected Rust that syn reads"),
                );
                None
            }
        };
        files.push(SrcFile {
            rel: rel.clone(),
            krate,
            module,
            ast,
        });
    }
    let mut table = Table::default();
    for (i, f) in files.iter().enumerate() {
        table
            .modules
            .entry((f.krate, f.module.clone()))
            .or_default()
            .file = i;
    }
    for (i, f) in files.iter().enumerate() {
        if let Some(ast) = &f.ast {
            collect(&mut table, f.krate, &f.module, i, &ast.items);
        }
    }

    // Walk every file.
    let allowed_unsafe = unsafe_allowed_by_architecture(root);
    if let Err(e) = &allowed_unsafe {
        problems.add("../ARCHITECTURE.md", 1, "unsafe", "", e.clone());
    }
    let allowed_unsafe = allowed_unsafe.unwrap_or_default();
    let mut found_unsafe = BTreeSet::new();
    let mut all_refs: Vec<Vec<(Ref, Vec<Canon>)>> = Vec::new();
    for f in &files {
        let test_file = (1..=f.module.len()).any(|n| {
            table
                .test_modules
                .contains(&(f.krate, f.module[..n].to_vec()))
        });
        let mut w = Walker {
            table: &table,
            krate: f.krate,
            module: f.module.clone(),
            blocks: Vec::new(),
            test_depth: usize::from(test_file),
            inline_depth: 0,
            refs: Vec::new(),
            unsafe_at: Vec::new(),
            allows_unsafe_at: Vec::new(),
            methods: Vec::new(),
            misplaced: Vec::new(),
        };
        if let Some(ast) = &f.ast {
            w.visit_file(ast);
        }
        let refs: Vec<(Ref, Vec<Canon>)> = std::mem::take(&mut w.refs)
            .into_iter()
            .map(|r| {
                let c = table.canon(&r.res, 0);
                (r, c)
            })
            .collect();

        // unsafe
        let rel = &f.rel;
        if rel == "lib.rs" || rel == "main.rs" {
            let denies = f.ast.as_ref().is_some_and(|a| {
                a.attrs.iter().any(|at| {
                    (at.path().is_ident("deny") || at.path().is_ident("forbid"))
                        && matches!(&at.meta, syn::Meta::List(l)
                            if token_idents(&l.tokens).iter().any(|w| w == "unsafe_code"))
                })
            });
            if !denies {
                problems.add(
                    rel,
                    1,
                    "unsafe",
                    "deny",
                    "must carry #![deny(unsafe_code)]".into(),
                );
            }
        }
        let uses = w.unsafe_at.first().copied();
        let allows = w.allows_unsafe_at.first().copied();
        let is_root = rel == "lib.rs" || rel == "main.rs";
        if let Some(at) = uses.or(allows.filter(|_| !is_root)) {
            found_unsafe.insert(rel.clone());
            if !allowed_unsafe.contains(rel) {
                problems.add(
                    rel,
                    at,
                    "unsafe",
                    "outside",
                    format!(
                        "`unsafe` outside the files ARCHITECTURE.md names; expected it only in {}",
                        if allowed_unsafe.is_empty() {
                            "no file".to_string()
                        } else {
                            allowed_unsafe
                                .iter()
                                .map(|s| format!("src/{s}"))
                                .collect::<Vec<_>>()
                                .join(", ")
                        }
                    ),
                );
            }
        }
        if let (Some(at), None) = (uses, allows) {
            problems.add(
                rel,
                at,
                "unsafe",
                "allow",
                "`unsafe` without #![allow(unsafe_code)]; expected the file to allow it by name"
                    .into(),
            );
        }
        for (at, what) in &w.misplaced {
            problems.add(
                rel,
                *at,
                "layout",
                what,
                format!("{what}; expected every module in its own file at its default path"),
            );
        }
        // Layering and purity.
        let layer = layer_of(rel).filter(|_| f.krate == Krate::Lib);
        let ok = layer.and_then(|l| layers.get(l));
        if let Some(layer) = layer.filter(|l| PURE.contains(l)) {
            for (at, name, in_test) in &w.methods {
                if !in_test && IO_METHODS.contains(&name.as_str()) {
                    problems.add(
                        rel,
                        *at,
                        "purity",
                        &format!(".{name}()"),
                        format!(
                            "`.{name}()` (file or network IO, as std::path::Path and std::net name it) in the pure layer {layer}; expected no method of that name in a pure layer"
                        ),
                    );
                }
            }
        }
        for (r, canon) in &refs {
            if let (Some(layer), Some(ok), Some(Krate::Lib)) = (layer, ok, r.res.krate)
                && let Some(target) = r.res.segs.first()
                && layers.contains_key(target.as_str())
                && target != layer
                && !ok.contains(&target.as_str())
                && !(target == "testing" && r.in_test)
            {
                problems.add(
                    rel,
                    r.line,
                    "layering",
                    target,
                    format!(
                        "layer {layer} imports crate::{target} (`{}`, which is {}), a layer not below it; expected only {}{}",
                        r.text,
                        r.res.show(),
                        if ok.is_empty() { "nothing".to_string() } else { ok.join(", ") },
                        if layer == "testing" { "" } else { " (and `testing` in #[cfg(test)] code)" },
                    ),
                );
            }
            if let Some(layer) = layer
                && PURE.contains(&layer)
                && !r.in_test
            {
                let mut seen = Vec::new();
                let candidates =
                    std::iter::once(&r.res).chain(canon.iter().filter_map(|c| match c {
                        Canon::External(e) => Some(e),
                        _ => None,
                    }));
                for c in candidates {
                    if c.krate.is_some() {
                        continue;
                    }
                    let Some((key, what)) = impurity(c, r.is_macro) else {
                        continue;
                    };
                    // A glob of an allowed crate only matters where it hits a ban.
                    if c.speculative && key.starts_with("crate ") {
                        continue;
                    }
                    if seen.contains(&key) {
                        continue;
                    }
                    seen.push(key.clone());
                    problems.add(
                        rel,
                        r.line,
                        "purity",
                        &key,
                        format!(
                            "{key} ({what}) in the pure layer {layer}: `{}`{}; expected only the crates {} and none of BANNED (std's IO, clocks, threads, environment, locks, hash maps, printing)",
                            r.text,
                            if r.text.trim_start_matches("use ").trim_end_matches('!') == c.show() {
                                String::new()
                            } else {
                                format!(", which is {}", c.show())
                            },
                            PURE_CRATES.iter().map(|c| c.0).collect::<Vec<_>>().join(", "),
                        ),
                    );
                }
            }
        }
        all_refs.push(refs);
    }
    for rel in allowed_unsafe.difference(&found_unsafe) {
        problems.add(
            rel,
            1,
            "unsafe",
            "listed",
            "ARCHITECTURE.md allows `unsafe` here, but the file has none; expected the list to drop it"
                .into(),
        );
    }

    // Cycles between the files (and subfolders) of each folder.
    for dir in &folders {
        let Some(face) = files.iter().position(|f| f.rel == format!("{dir}/mod.rs")) else {
            continue;
        };
        let (k, pd) = (files[face].krate, files[face].module.clone());
        // The folder's children: "x.rs" files and "x/" folders, by module name.
        let mut children: BTreeMap<String, String> = BTreeMap::new();
        for f in &files {
            if let Some(rest) = f.rel.strip_prefix(&format!("{dir}/")) {
                match rest.split_once('/') {
                    Some((sub, _)) => {
                        children.insert(sub.to_string(), format!("{sub}/"));
                    }
                    None if rest != "mod.rs" => {
                        children.insert(rest.trim_end_matches(".rs").to_string(), rest.to_string());
                    }
                    None => {}
                }
            }
        }
        // Each edge's first evidence, code outside #[cfg(test)] preferred.
        let mut edges: BTreeMap<(String, String), Edge> = BTreeMap::new();
        for (fi, f) in files.iter().enumerate() {
            let Some(rest) = f.rel.strip_prefix(&format!("{dir}/")) else {
                continue;
            };
            let src_node = if rest == "mod.rs" {
                "mod.rs".to_string()
            } else {
                match rest.split_once('/') {
                    Some((sub, _)) => format!("{sub}/"),
                    None => rest.to_string(),
                }
            };
            for (r, canon) in &all_refs[fi] {
                if fi == face && r.reexport {
                    continue;
                }
                let mut targets: Vec<(String, String)> = Vec::new();
                if r.res.krate == Some(k)
                    && r.res.segs.len() > pd.len()
                    && r.res.segs.starts_with(&pd)
                    && let Some(node) = children.get(&r.res.segs[pd.len()])
                {
                    targets.push((node.clone(), format!("uses `{}`", r.text)));
                }
                for c in canon {
                    let (ck, cm, item) = match c {
                        Canon::Item(ck, cm, item) => (*ck, cm, Some(item)),
                        Canon::Module(ck, cm) => (*ck, cm, None),
                        Canon::External(_) => continue,
                    };
                    if ck != k || !cm.starts_with(&pd) {
                        continue;
                    }
                    if cm.len() == pd.len() {
                        if let Some(item) = item {
                            targets.push((
                                "mod.rs".into(),
                                format!("uses `{}`, {item} being defined in {dir}/mod.rs", r.text),
                            ));
                        }
                    } else if let Some(node) = children.get(&cm[pd.len()]) {
                        targets.push((
                            node.clone(),
                            format!("uses `{}` (crate::{})", r.text, cm.join("::")),
                        ));
                    }
                }
                for (t, why) in targets {
                    if t == src_node {
                        continue;
                    }
                    let e = Edge {
                        file: f.rel.clone(),
                        line: r.line,
                        why,
                        test_only: r.in_test,
                    };
                    let slot = edges
                        .entry((src_node.clone(), t))
                        .or_insert_with(|| e.clone());
                    if slot.test_only && !e.test_only {
                        *slot = e;
                    }
                }
            }
        }
        const CAP: usize = 20;
        let cycles = elementary_cycles(&edges, CAP + 1);
        if cycles.len() > CAP {
            problems.add(
                &format!("{dir}/"),
                1,
                "cycle",
                "more",
                format!("more than {CAP} import cycles between the files of {dir}/; the first {CAP} are listed"),
            );
        }
        for cycle in cycles.into_iter().take(CAP) {
            let mut steps = Vec::new();
            let mut test_only = false;
            for w in cycle.windows(2) {
                let e = &edges[&(w[0].clone(), w[1].clone())];
                test_only |= e.test_only;
                let t = if e.test_only {
                    " (in #[cfg(test)] code)"
                } else {
                    ""
                };
                steps.push(format!("src/{}:{} {}{t}", e.file, e.line, e.why));
            }
            let shown: Vec<String> = cycle.iter().map(|n| format!("{dir}/{n}")).collect();
            let first = &edges[&(cycle[0].clone(), cycle[1].clone())];
            problems.add(
                &first.file,
                first.line,
                "cycle",
                &shown.join(" -> "),
                format!(
                    "import cycle {}{}: {}; expected the files of a folder to import each other one way only",
                    shown.join(" -> "),
                    if test_only { ", closed only by test code" } else { "" },
                    steps.join("; ")
                ),
            );
        }
    }
    problems.into_vec()
}

/// Why one child of a folder depends on another: where and how.
#[derive(Clone)]
struct Edge {
    file: String,
    line: usize,
    why: String,
    test_only: bool,
}

/// The elementary cycles of a small graph, each from its least node and
/// back to it, at most `cap` of them.
fn elementary_cycles(edges: &BTreeMap<(String, String), Edge>, cap: usize) -> Vec<Vec<String>> {
    let mut adj: BTreeMap<&str, Vec<&str>> = BTreeMap::new();
    for (a, b) in edges.keys() {
        adj.entry(a).or_default().push(b);
    }
    let nodes: Vec<&str> = adj.keys().copied().collect();
    let mut out = Vec::new();
    fn dfs<'a>(
        start: &'a str,
        n: &'a str,
        adj: &BTreeMap<&'a str, Vec<&'a str>>,
        path: &mut Vec<&'a str>,
        out: &mut Vec<Vec<String>>,
        cap: usize,
    ) {
        for &m in adj.get(n).into_iter().flatten() {
            if out.len() >= cap {
                return;
            }
            if m == start {
                let mut c: Vec<String> = path.iter().map(|s| s.to_string()).collect();
                c.push(start.to_string());
                out.push(c);
            } else if m > start && !path.contains(&m) {
                path.push(m);
                dfs(start, m, adj, path, out, cap);
                path.pop();
            }
        }
    }
    for s in nodes {
        dfs(s, s, &adj, &mut vec![s], &mut out, cap);
    }
    out
}

// ---------------------------------------------------------------------------
// The real tree

fn manifest_dir() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn the_source_tree_keeps_the_architecture() {
    let problems = check(&manifest_dir().join("src"));
    assert!(
        problems.is_empty(),
        "{} problems:\n{}",
        problems.len(),
        problems.join("\n")
    );
}

/// ARCHITECTURE.md's table ("| `core` | config, math |") is LAYERS.
#[test]
fn the_layer_table_is_the_one_in_architecture_md() {
    let doc = std::fs::read_to_string(manifest_dir().join("ARCHITECTURE.md")).unwrap();
    let lib_layers: Vec<&str> = LAYERS
        .iter()
        .map(|l| l.0)
        .filter(|l| *l != "testing")
        .collect();
    let mut table: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    let section = doc
        .lines()
        .skip_while(|l| *l != "## Layers")
        .skip(1)
        .take_while(|l| !l.starts_with("## "));
    for row in section.filter(|l| l.starts_with("| `")) {
        let cells: Vec<&str> = row.split('|').map(str::trim).collect();
        let (layer, may) = (cells[1].trim_matches('`'), cells[2]);
        if layer == BIN_LAYER {
            continue;
        }
        let set: BTreeSet<String> = match may {
            "nothing" => BTreeSet::new(),
            "everything below cli" => lib_layers.iter().map(|s| s.to_string()).collect(),
            _ => may.split(',').map(|s| s.trim().to_string()).collect(),
        };
        table.insert(layer.to_string(), set);
    }
    let ours: BTreeMap<String, BTreeSet<String>> = LAYERS
        .iter()
        .map(|(l, may)| (l.to_string(), may.iter().map(|s| s.to_string()).collect()))
        .collect();
    assert_eq!(
        table, ours,
        "ARCHITECTURE.md's layer table and LAYERS differ"
    );
}

// ---------------------------------------------------------------------------
// The checker, on planted trees

const ALL_LAYERS: &[&str] = &[
    "math", "config", "core", "model", "io", "sim", "report", "daemon", "testing",
];

/// A minimal tree under the target's scratch dir: ARCHITECTURE.md (its
/// `unsafe` line naming `unsafe_in`), src/lib.rs declaring every layer,
/// each layer folder with a documented mod.rs declaring its children,
/// and `files` over it (a given mod.rs is taken as it is).
fn scratch(name: &str, files: &[(&str, &str)], unsafe_in: &[&str]) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join("layering")
        .join(name);
    let _ = std::fs::remove_dir_all(&dir);
    let src = dir.join("src");
    std::fs::create_dir_all(&src).unwrap();
    let listed: Vec<String> = unsafe_in.iter().map(|f| format!("`src/{f}`")).collect();
    std::fs::write(
        dir.join("ARCHITECTURE.md"),
        format!(
            "# Architecture\n\n`unsafe` is allowed only in {}.\n",
            if listed.is_empty() {
                "no file".to_string()
            } else {
                listed.join(", ")
            }
        ),
    )
    .unwrap();
    let mut all: BTreeMap<String, String> = BTreeMap::new();
    all.insert(
        "lib.rs".into(),
        format!(
            "//! A planted tree.\n#![deny(unsafe_code)]\n{}",
            ALL_LAYERS
                .iter()
                .map(|l| format!("pub mod {l};\n"))
                .collect::<String>()
        ),
    );
    all.insert(
        "main.rs".into(),
        "//! The binary.\n#![deny(unsafe_code)]\nmod cli;\nfn main() {}\n".into(),
    );
    for l in ALL_LAYERS.iter().chain(&[BIN_LAYER]) {
        all.insert(format!("{l}/mod.rs"), String::new());
    }
    for (p, t) in files {
        all.insert(p.to_string(), t.to_string());
    }
    // Each folder's mod.rs: given, or a doc and a `pub mod` per child.
    let given: BTreeSet<&str> = files.iter().map(|f| f.0).collect();
    let mut children: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for p in all.keys() {
        let mut parts: Vec<&str> = p.split('/').collect();
        let last = parts.pop().unwrap();
        if parts.is_empty() {
            continue;
        }
        let child = last.trim_end_matches(".rs");
        if child != "mod" {
            children
                .entry(parts.join("/"))
                .or_default()
                .insert(child.to_string());
        }
        for n in 1..parts.len() {
            children
                .entry(parts[..n].join("/"))
                .or_default()
                .insert(parts[n].to_string());
        }
        children.entry(parts.join("/")).or_default();
    }
    for (folder, kids) in &children {
        let m = format!("{folder}/mod.rs");
        if !given.contains(m.as_str()) {
            let decls: String = kids.iter().map(|k| format!("pub mod {k};\n")).collect();
            all.insert(m, format!("//! The `{folder}` folder.\n{decls}"));
        }
    }
    for (p, t) in &all {
        let path = src.join(p);
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(path, t).unwrap();
    }
    src
}

/// One planted violation: its files, the rule it breaks and words each
/// reported problem must carry.
struct Plant {
    name: &'static str,
    files: &'static [(&'static str, &'static str)],
    rule: &'static str,
    says: &'static [&'static str],
}

const PLANTS: &[Plant] = &[
    Plant {
        name: "super-super-leaves-the-layer",
        files: &[
            ("daemon/mod.rs", "//! d\npub struct Server;\n"),
            (
                "core/x.rs",
                "pub fn size() -> usize {\n    std::mem::size_of::<super::super::daemon::Server>()\n}\n",
            ),
        ],
        rule: "layering",
        says: &["core/x.rs:2:", "crate::daemon"],
    },
    Plant {
        name: "std-fs-and-thread-in-core",
        files: &[("core/x.rs", "use std::{fs, thread};\n")],
        rule: "purity",
        says: &["core/x.rs:1:", "std::"],
    },
    Plant {
        name: "rand-pcg-in-model",
        files: &[(
            "model/x.rs",
            "pub fn rng() -> u64 {\n    let _r = rand_pcg::Pcg64::new(1, 2);\n    0\n}\n",
        )],
        rule: "purity",
        says: &["model/x.rs:2:", "crate `rand_pcg`"],
    },
    Plant {
        name: "rand-distr-in-core",
        files: &[(
            "core/x.rs",
            "use rand_distr::Normal;\npub fn n() -> Normal<f64> {\n    todo!()\n}\n",
        )],
        rule: "purity",
        says: &["core/x.rs:1:", "crate `rand_distr`"],
    },
    Plant {
        name: "jiff-clock-read-in-math",
        files: &[(
            "math/x.rs",
            "use jiff::Timestamp;\n\npub fn stamp() -> Timestamp {\n    Timestamp::now()\n}\n",
        )],
        rule: "purity",
        says: &["math/x.rs:4:", "`now` in jiff", "jiff::Timestamp::now"],
    },
    Plant {
        name: "rayon-in-model",
        files: &[(
            "model/x.rs",
            "use rayon::prelude::*;\npub fn sum(v: &[f64]) -> f64 {\n    v.par_iter().sum()\n}\n",
        )],
        rule: "purity",
        says: &["model/x.rs:1:", "crate `rayon`"],
    },
    Plant {
        name: "println-in-core",
        files: &[("core/x.rs", "pub fn say() {\n    println!(\"hi\");\n}\n")],
        rule: "purity",
        says: &["core/x.rs:2:", "`println!`"],
    },
    Plant {
        name: "libc-in-core",
        files: &[("core/x.rs", "pub type Int = libc::c_int;\n")],
        rule: "purity",
        says: &["core/x.rs:1:", "crate `libc`"],
    },
    Plant {
        name: "nix-in-config",
        files: &[("config/x.rs", "use nix::unistd::getpid;\n")],
        rule: "purity",
        says: &["config/x.rs:1:", "crate `nix`"],
    },
    Plant {
        name: "axum-in-core",
        files: &[(
            "core/x.rs",
            "pub fn router() -> axum::Router {\n    axum::Router::new()\n}\n",
        )],
        rule: "purity",
        says: &["core/x.rs:1:", "crate `axum`"],
    },
    Plant {
        name: "hyper-in-model",
        files: &[(
            "model/x.rs",
            "use hyper::StatusCode as Code;\npub const OK: Code = Code::OK;\n",
        )],
        rule: "purity",
        says: &["model/x.rs:1:", "crate `hyper`"],
    },
    Plant {
        name: "std-fs-in-config",
        files: &[(
            "config/x.rs",
            "pub fn read(p: &std::path::Path) -> String {\n    std::fs::read_to_string(p).unwrap_or_default()\n}\n",
        )],
        rule: "purity",
        says: &["config/x.rs:2:", "`std::fs`"],
    },
    Plant {
        name: "hashmap-through-an-alias-in-core",
        files: &[(
            "core/x.rs",
            "use std::collections as c;\n\npub fn m() -> usize {\n    c::HashMap::<u8, u8>::new().len()\n}\n",
        )],
        rule: "purity",
        says: &["core/x.rs:4:", "`std::collections::HashMap`"],
    },
    Plant {
        name: "hashmap-renamed-in-core",
        files: &[(
            "core/x.rs",
            "use std::collections::{BTreeMap, HashMap as Map};\n\npub fn m() -> (Map<u8, u8>, BTreeMap<u8, u8>) {\n    Default::default()\n}\n",
        )],
        rule: "purity",
        says: &["core/x.rs:1:", "`std::collections::HashMap`"],
    },
    Plant {
        name: "core-imports-the-daemon",
        files: &[
            ("daemon/mod.rs", "//! d\npub struct Server;\n"),
            ("core/x.rs", "use crate::daemon::Server;\n"),
        ],
        rule: "layering",
        says: &["core/x.rs:1:", "crate::daemon"],
    },
    Plant {
        name: "a-loop-through-mod-rs",
        files: &[
            (
                "daemon/mod.rs",
                "//! d\nmod control;\n#[derive(Debug)]\npub struct DaemonError;\npub fn run() {\n    control::start().unwrap();\n}\n",
            ),
            (
                "daemon/control.rs",
                "use super::DaemonError;\npub fn start() -> Result<(), DaemonError> {\n    Ok(())\n}\n",
            ),
        ],
        rule: "cycle",
        says: &["daemon/mod.rs", "daemon/control.rs", "DaemonError"],
    },
    Plant {
        name: "a-sibling-loop",
        files: &[
            (
                "io/a.rs",
                "use super::b::B;\npub struct A(pub Option<Box<B>>);\n",
            ),
            ("io/b.rs", "pub struct B(pub crate::io::a::A);\n"),
        ],
        rule: "cycle",
        says: &["io/a.rs -> io/b.rs -> io/a.rs"],
    },
    Plant {
        name: "unsafe-in-an-unlisted-file",
        files: &[(
            "core/x.rs",
            "#![allow(unsafe_code)]\npub fn first(p: *const u8) -> u8 {\n    unsafe { *p }\n}\n",
        )],
        rule: "unsafe",
        says: &["core/x.rs:", "outside the files ARCHITECTURE.md names"],
    },
    Plant {
        name: "a-file-directly-under-src",
        files: &[("stray.rs", "pub fn f() {}\n")],
        rule: "layout",
        says: &["src/stray.rs:1:", "outside any layer folder"],
    },
    // Beyond the brief's list: the holes the text matcher had.
    Plant {
        name: "a-glob-brings-hashset",
        files: &[(
            "model/x.rs",
            "use std::collections::*;\npub fn s() -> HashSet<u8> {\n    HashSet::new()\n}\n",
        )],
        rule: "purity",
        says: &["model/x.rs:2:", "`std::collections::HashSet`"],
    },
    Plant {
        name: "a-reexport-in-math-launders-hashmap",
        files: &[
            (
                "math/mod.rs",
                "//! m\npub use std::collections::HashMap as Map;\n",
            ),
            (
                "core/x.rs",
                "pub fn m() -> crate::math::Map<u8, u8> {\n    todo!()\n}\n",
            ),
        ],
        rule: "purity",
        says: &["`std::collections::HashMap`"],
    },
    Plant {
        name: "a-clock-inside-macro-tokens",
        files: &[(
            "core/x.rs",
            "macro_rules! pick {\n    ($($t:tt)*) => {};\n}\npub fn f() {\n    pick! {\n        _ = ready => { let _t = std::time::Instant::now(); }\n    }\n}\n",
        )],
        rule: "purity",
        says: &["core/x.rs:6:", "`std::time::Instant`"],
    },
    Plant {
        name: "an-instant-in-format-args",
        files: &[(
            "core/x.rs",
            "pub fn f() -> String {\n    format!(\"{:?}\", ::std::time::Instant::now())\n}\n",
        )],
        rule: "purity",
        says: &["core/x.rs:2:", "`std::time::Instant`"],
    },
    Plant {
        name: "the-environment-read-but-not-env-macro",
        files: &[(
            "core/x.rs",
            "pub const NAME: &str = env!(\"CARGO_PKG_NAME\");\npub fn f() -> Option<String> {\n    use std::env;\n    env::var(\"X\").ok()\n}\n",
        )],
        rule: "purity",
        says: &["core/x.rs:3:", "`std::env`"],
    },
    Plant {
        name: "an-atomic-through-core",
        files: &[(
            "math/x.rs",
            "pub static N: core::sync::atomic::AtomicU64 = core::sync::atomic::AtomicU64::new(0);\n",
        )],
        rule: "purity",
        says: &["math/x.rs:1:", "`std::sync::atomic`"],
    },
    Plant {
        name: "non-test-code-using-testing",
        files: &[
            ("testing/mod.rs", "//! t\npub struct Helper;\n"),
            ("sim/x.rs", "pub use crate::testing::Helper;\n"),
        ],
        rule: "layering",
        says: &["sim/x.rs:1:", "crate::testing"],
    },
    Plant {
        name: "a-subfolder-loop",
        files: &[
            (
                "core/canopen/mod.rs",
                "//! c\npub mod sdo;\npub fn master() -> crate::core::plan::Plan {\n    todo!()\n}\n",
            ),
            ("core/canopen/sdo.rs", "pub struct Sdo;\n"),
            (
                "core/plan.rs",
                "pub struct Plan(pub Option<super::canopen::sdo::Sdo>);\n",
            ),
        ],
        rule: "cycle",
        says: &["core/canopen/ -> core/plan.rs -> core/canopen/"],
    },
    Plant {
        name: "a-path-in-an-attribute",
        files: &[(
            "model/x.rs",
            "#[derive(Debug)]\n#[some_derive_helper(parser = std::fs::read)]\npub struct X;\n",
        )],
        rule: "purity",
        says: &["model/x.rs:2:", "`std::fs`"],
    },
    Plant {
        name: "a-path-method-does-io",
        files: &[(
            "config/x.rs",
            "pub fn here(p: &std::path::Path) -> bool {\n    p.exists()\n}\n",
        )],
        rule: "purity",
        says: &["config/x.rs:2:", "`.exists()`"],
    },
    Plant {
        name: "a-path-attribute",
        files: &[
            ("core/mod.rs", "//! c\n#[path = \"x.rs\"]\nmod y;\n"),
            ("core/x.rs", "pub struct X;\n"),
        ],
        rule: "layout",
        says: &["core/mod.rs:2:", "#[path]"],
    },
    Plant {
        name: "an-include",
        files: &[("model/x.rs", "include!(\"y.txt\");\n")],
        rule: "layout",
        says: &["model/x.rs:1:", "include!"],
    },
    Plant {
        name: "extern-crate-self-reaches-up",
        files: &[
            ("daemon/mod.rs", "//! d\npub struct Server;\n"),
            (
                "io/x.rs",
                "extern crate self as me;\npub type S = me::daemon::Server;\n",
            ),
        ],
        rule: "layering",
        says: &["io/x.rs:2:", "crate::daemon"],
    },
    Plant {
        name: "a-mod-rs-without-its-doc",
        files: &[("report/mod.rs", "pub fn f() {}\n")],
        rule: "layout",
        says: &["report/mod.rs:1:", "//!"],
    },
    Plant {
        name: "lib-rs-without-deny",
        files: &[(
            "lib.rs",
            "//! x\npub mod math;\npub mod config;\npub mod core;\npub mod model;\npub mod io;\npub mod sim;\npub mod report;\npub mod daemon;\npub mod testing;\n",
        )],
        rule: "unsafe",
        says: &["src/lib.rs:1:", "#![deny(unsafe_code)]"],
    },
];

#[test]
fn the_checker_catches_each_kind_of_violation() {
    let mut failures = Vec::new();
    for p in PLANTS {
        let problems = check(&scratch(p.name, p.files, &[]));
        let tag = format!("[{}]", p.rule);
        let right = !problems.is_empty()
            && problems
                .iter()
                .all(|m| m.contains(&tag) && p.says.iter().all(|s| m.contains(s)));
        if !right {
            failures.push(format!(
                "{}: expected only {tag} problems saying {:?}, got:\n  {}",
                p.name,
                p.says,
                if problems.is_empty() {
                    "nothing".to_string()
                } else {
                    problems.join("\n  ")
                }
            ));
        }
    }
    // `use std::{fs, thread}` gives both.
    let both = check(&scratch("std-fs-and-thread-both", PLANTS[1].files, &[]));
    if !(both.iter().any(|m| m.contains("`std::fs`"))
        && both.iter().any(|m| m.contains("`std::thread`")))
    {
        failures.push(format!(
            "use std::{{fs, thread}}: expected std::fs and std::thread, got {both:?}"
        ));
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// A tree that keeps every rule, written with what the rules allow: no
/// problem at all.
#[test]
fn the_checker_passes_a_tree_that_keeps_the_rules() {
    let problems = check(&scratch(
        "clean",
        &[
            ("testing/mod.rs", "//! t\npub struct Helper;\n"),
            (
                "core/mod.rs",
                // `first` here is a parameter, not plan.rs's `first`.
                "//! c\nmod frame;\nmod plan;\npub use frame::Frame;\npub use plan::{first, Plan};\n#[derive(Debug)]\npub struct CoreError;\npub fn count(first: u8, plan: u8) -> u8 {\n    first + plan\n}\n",
            ),
            (
                "core/frame.rs",
                "use std::collections::BTreeMap;\nuse std::sync::Arc;\nuse std::time::Duration;\n\
                 pub struct Frame {\n    pub at: Duration,\n    pub map: Arc<BTreeMap<u8, u8>>,\n}\n\
                 pub const NAME: &str = env!(\"CARGO_PKG_NAME\");\n\
                 pub fn swap(a: &mut u8, b: &mut u8) {\n    core::mem::swap(a, b);\n}\n",
            ),
            (
                "core/plan.rs",
                "use super::Frame;\nuse serde::Serialize;\n\
                 #[derive(Debug, Serialize)]\npub struct Plan {\n    pub n: u8,\n}\n\
                 pub fn fail() -> super::CoreError {\n    super::CoreError\n}\n\
                 pub fn first(frames: &[Frame]) -> Option<&Frame> {\n    let plan = 1;\n    let _ = plan;\n    frames.first()\n}\n\
                 #[cfg(test)]\nmod tests {\n    use super::*;\n    use crate::testing::Helper;\n    #[test]\n    fn t() {\n        let _h = Helper;\n        let _ = std::fs::metadata(\".\");\n        println!(\"{:?}\", Plan { n: 1 });\n    }\n}\n",
            ),
            (
                "math/dates.rs",
                "use jiff::Timestamp;\npub fn at(s: i64) -> Timestamp {\n    Timestamp::from_second(s).unwrap()\n}\n",
            ),
            (
                "io/can.rs",
                "//! x\n#![allow(unsafe_code)]\npub fn zero() -> u8 {\n    unsafe { std::mem::zeroed() }\n}\npub fn read() -> std::io::Result<String> {\n    std::fs::read_to_string(\"x\")\n}\n",
            ),
            // control.rs takes State through mod.rs's re-export: no loop.
            (
                "daemon/mod.rs",
                "//! d\nmod control;\nmod state;\npub use control::Control;\npub use state::State;\npub fn run() -> Control {\n    Control(crate::core::Plan { n: 1 }, State)\n}\n",
            ),
            (
                "daemon/control.rs",
                "use super::State;\npub struct Control(pub crate::core::Plan, pub State);\n",
            ),
            ("daemon/state.rs", "pub struct State;\n"),
        ],
        &["io/can.rs"],
    ));
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}

#[test]
fn comments_and_strings_are_not_taken_for_code() {
    let problems = check(&scratch(
        "comments-and-strings",
        &[(
            "core/x.rs",
            "//! Not std::fs, nor unsafe, nor println!(\"x\").\n\
             /// Reads nothing: std::fs::read is what io does. HashMap, rand.\n\
             pub fn f<'a>(x: &'a str) -> String {\n\
             \x20   let csp = \"style-src 'unsafe-inline'; std::fs::read\";\n\
             \x20   let raw = r#\"std::thread::spawn(unsafe {})\"#;\n\
             \x20   /* std::net::TcpStream /* nested std::process */ */\n\
             \x20   let c = 'x';\n\
             \x20   let my_rand_thing = 1;\n\
             \x20   let rand = my_rand_thing; // a binding, not the crate\n\
             \x20   format!(\"{x}{csp}{raw}{c}{rand} std::env::var HashMap\")\n\
             }\n",
        )],
        &[],
    ));
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}
