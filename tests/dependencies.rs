//! Every dependency in Cargo.toml is used: a crate named in [dependencies]
//! is named somewhere under src/, one in [dev-dependencies] under tests/,
//! benches/ or src/ (unit tests). A dependency nobody uses costs every
//! build its compile time and every reader a question.

use std::path::Path;

fn files(dir: &Path, out: &mut Vec<String>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries {
        let p = e.unwrap().path();
        if p.is_dir() {
            files(&p, out);
        } else if p.extension().is_some_and(|e| e == "rs") {
            out.push(std::fs::read_to_string(&p).unwrap());
        }
    }
}

/// The crate names of a `[section]` of Cargo.toml, as Rust code spells them.
fn section(manifest: &toml::Table, name: &str) -> Vec<String> {
    manifest
        .get(name)
        .and_then(|v| v.as_table())
        .map(|t| {
            t.iter()
                // A `package = "..."` rename: the key is what code names.
                .map(|(k, _)| k.replace('-', "_"))
                .collect()
        })
        .unwrap_or_default()
}

fn named(code: &[String], krate: &str) -> bool {
    let path = format!("{krate}::");
    code.iter().any(|c| {
        c.match_indices(&path).any(|(i, _)| {
            i == 0 || {
                let b = c.as_bytes()[i - 1];
                !(b.is_ascii_alphanumeric() || b == b'_')
            }
        }) || c.contains(&format!("extern crate {krate}"))
    })
}

#[test]
fn every_dependency_is_named_by_the_code_that_may_use_it() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let manifest: toml::Table =
        toml::from_str(&std::fs::read_to_string(root.join("Cargo.toml")).unwrap()).unwrap();
    let mut src = Vec::new();
    files(&root.join("src"), &mut src);
    let mut all = src.clone();
    files(&root.join("tests"), &mut all);
    files(&root.join("benches"), &mut all);
    let mut unused = Vec::new();
    for k in section(&manifest, "dependencies") {
        if !named(&src, &k) {
            unused.push(format!("[dependencies] {k}: named nowhere under src/"));
        }
    }
    for k in section(&manifest, "dev-dependencies") {
        if !named(&all, &k) {
            unused.push(format!(
                "[dev-dependencies] {k}: named nowhere under tests/, benches/ or src/"
            ));
        }
    }
    assert!(
        unused.is_empty(),
        "remove them from Cargo.toml:\n{}",
        unused.join("\n")
    );
}

#[test]
fn a_crate_is_named_by_its_path_not_by_a_longer_name() {
    let code = ["use rand_pcg::Pcg64;\nlet x = my_rand::f();".to_string()];
    assert!(!named(&code, "rand"));
    assert!(named(&code, "rand_pcg"));
    assert!(named(&["let t = ::toml::from_str(s);".to_string()], "toml"));
}
