//! Shared set-up for the report, fit and browser tests: small simulated
//! recordings on disk and a way to run the built binary.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use chainrig::config::LoadedConfig;
use chainrig::io::mcap::WriterOptions;
use chainrig::sim::rig::{Truth, TruthReport};
use chainrig::sim::simulate::simulate_to_mcap;
use chainrig::testing::reference_config_path;

pub const RATE_HZ: f64 = 200.0;

pub struct SmallPlan<'a> {
    pub speeds: &'a [f64],
    pub torques: &'a [f64],
    pub offsets: &'a [f64],
    pub repeats: u32,
    pub run_length_s: f64,
}

/// Both sweeps of the paper, thinned: 3 speeds × 2 torques × 2 offsets.
pub const SMALL: SmallPlan<'static> = SmallPlan {
    speeds: &[40.0, 60.0, 80.0],
    torques: &[5.0, 9.0],
    offsets: &[0.0, 2.0],
    repeats: 3,
    run_length_s: 2.0,
};

/// The reference rig with the given plan at 200 Hz; `edit` may change the
/// config further (another chain, another reading) before it is attached.
pub fn config(
    plan: &SmallPlan,
    edit: impl FnOnce(&mut chainrig::config::RigConfig),
) -> LoadedConfig {
    let mut loaded = LoadedConfig::load(&reference_config_path()).expect("reference config");
    let c = &mut loaded.config;
    c.plan.speeds_rpm = plan.speeds.to_vec();
    c.plan.torques_nm = plan.torques.to_vec();
    c.plan.offsets_deg = plan.offsets.to_vec();
    c.plan.repeats = plan.repeats;
    c.plan.run_length_s = plan.run_length_s;
    c.can.transducer_rate_hz = RATE_HZ;
    edit(c);
    loaded.text = toml::to_string(&loaded.config).unwrap();
    loaded
}

/// Record a simulated campaign to `path`.
pub fn record(loaded: &LoadedConfig, truth: Truth, path: &Path) -> TruthReport {
    let (_, t) = simulate_to_mcap(loaded, truth, path, WriterOptions::default(), "test")
        .expect("simulation records");
    t
}

/// A fresh, empty directory under the target dir for one test's files.
pub fn scratch(name: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

pub fn chainrig(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_chainrig"))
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

pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// comparison.csv as header-keyed rows.
pub fn read_csv(path: &Path) -> Vec<std::collections::BTreeMap<String, String>> {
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

pub fn f(row: &std::collections::BTreeMap<String, String>, key: &str) -> f64 {
    row[key]
        .parse()
        .unwrap_or_else(|_| panic!("{key} = '{}' is not a number", row[key]))
}
