//! The built `chainrig` binary and the files around it: scratch
//! directories, the committed fixtures, CSV output, and the official
//! Python MCAP reader (`scripts/py/interop.py`).

use std::collections::BTreeMap;
use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

pub const EXE: &str = env!("CARGO_BIN_EXE_chainrig");

/// `d`, emptied or made.
pub fn fresh(d: PathBuf) -> PathBuf {
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A fresh, empty directory under the target dir for one test's files.
pub fn scratch(name: &str) -> PathBuf {
    fresh(PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name))
}

/// A committed file of `fixtures/`.
pub fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures")
        .join(name)
}

pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Run from the repository root, so that `fixtures/…` and `rig-configs/…`
/// resolve.
pub fn chainrig(args: &[&str]) -> Output {
    Command::new(EXE)
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("the chainrig binary runs")
}

/// Run and require success, returning stdout.
pub fn chainrig_ok(args: &[&str]) -> String {
    let out = chainrig(args);
    assert!(
        out.status.success(),
        "chainrig {args:?} failed: {}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

/// Run and require failure, returning stderr.
pub fn chainrig_err(args: &[&str]) -> String {
    let out = chainrig(args);
    assert!(
        !out.status.success(),
        "chainrig {args:?} should have failed; stdout: {}",
        String::from_utf8_lossy(&out.stdout)
    );
    String::from_utf8(out.stderr).unwrap()
}

/// The committed fixtures, side by side, with the fitted model drawn.
pub fn report_on_fixtures(out: &Path) {
    chainrig_ok(&[
        "report",
        "fixtures/speed-sweep.mcap",
        "fixtures/torque-sweep.mcap",
        "--fit",
        "--out",
        s(out),
    ]);
}

/// The plots of [`report_on_fixtures`]' report.html, in page order.
pub const FIXTURE_PLOTS: [&str; 8] = [
    "eta-speed-5",
    "delta-speed-5",
    "eta-torque-60",
    "delta-torque-60",
    "bearing-1-input",
    "bearing-1-input-residuals",
    "bearing-1-output",
    "bearing-1-output-residuals",
];

/// A CSV file as header-keyed rows.
pub fn read_csv(path: &Path) -> Vec<BTreeMap<String, String>> {
    let mut r = csv::Reader::from_path(path).unwrap();
    let head: Vec<String> = r.headers().unwrap().iter().map(String::from).collect();
    r.records()
        .map(|rec| {
            let rec = rec.unwrap();
            head.iter()
                .cloned()
                .zip(rec.iter().map(String::from))
                .collect()
        })
        .collect()
}

pub fn f(row: &BTreeMap<String, String>, key: &str) -> f64 {
    row[key]
        .parse()
        .unwrap_or_else(|_| panic!("{key} = '{}' is not a number", row[key]))
}

/// The venv's python, made (or brought up to date with
/// requirements.txt) by `scripts/py/venv.sh` once per test binary.
pub fn python() -> PathBuf {
    static CHECKED: std::sync::Mutex<bool> = std::sync::Mutex::new(false);
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let venv_python = std::env::var_os("CHAINRIG_PY_VENV")
        .map(PathBuf::from)
        .unwrap_or_else(|| root.join("target/py-venv"))
        .join("bin/python");
    let mut checked = CHECKED.lock().unwrap_or_else(|e| e.into_inner());
    if !*checked {
        *checked = true;
        let status = Command::new("bash")
            .arg(root.join("scripts/py/venv.sh"))
            .status()
            .expect("cannot run bash for scripts/py/venv.sh");
        assert!(
            status.success(),
            "scripts/py/venv.sh failed: the interop test needs python3 with venv and PyPI"
        );
    }
    venv_python
}

/// `scripts/py/mdf4_check.py` (asammdf) with `args`; it must succeed.
pub fn mdf4_check<A: AsRef<OsStr>>(args: impl IntoIterator<Item = A>) {
    let out = Command::new(python())
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/py/mdf4_check.py"))
        .args(args)
        .output()
        .expect("cannot run the asammdf script");
    assert!(
        out.status.success(),
        "mdf4_check.py failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// `scripts/py/interop.py` (the official MCAP and ROS 2 libraries) with
/// `args`; the caller judges the outcome.
pub fn interop<A: AsRef<OsStr>>(args: impl IntoIterator<Item = A>) -> Output {
    Command::new(python())
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/py/interop.py"))
        .args(args)
        .output()
        .expect("cannot run the interop script")
}

/// `scripts/py/validate_schemas.py` (Python's `jsonschema` through the
/// official `mcap` reader) on `paths`: whether every JSON message fits the
/// schema its recording carries, and the script's summary.
pub fn validate_schemas(paths: &[PathBuf]) -> (bool, serde_json::Value) {
    let out = Command::new(python())
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/py/validate_schemas.py"))
        .args(paths)
        .output()
        .expect("cannot run the schema validator");
    let summary = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "the validator printed no summary ({e}):\n{}\n{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        )
    });
    (out.status.success(), summary)
}
