//! `chainrig multibody` from the command line: a grid's CSV is the same
//! bytes for one thread or two, and three shards merged give the unsharded
//! file byte for byte; bad options are refused with the option named.

use std::path::PathBuf;
use std::process::Command;

fn chainrig() -> Command {
    Command::new(env!("CARGO_BIN_EXE_chainrig"))
}

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("chainrig-mb-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A cheap grid: 3 speeds of the seed drive, short averaging.
fn grid(extra: &[&str], out: &PathBuf) {
    let mut c = chainrig();
    c.args([
        "multibody",
        "--preset",
        "seed",
        "--speeds",
        "4000,5000,6000",
        "--torques",
        "240",
    ])
    .args(["--average-s", "0.1", "--quiet", "--out"])
    .arg(out)
    .args(extra);
    let o = c.output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn grid_is_identical_for_any_thread_count_and_three_shards_merge_to_it() {
    let d = dir("shards");
    let one = d.join("one.csv");
    let two = d.join("two.csv");
    grid(&["--threads", "1"], &one);
    grid(&["--threads", "2"], &two);
    let a = std::fs::read(&one).unwrap();
    assert_eq!(a, std::fs::read(&two).unwrap(), "1 and 2 threads differ");
    let text = String::from_utf8(a.clone()).unwrap();
    assert_eq!(text.lines().count(), 4, "{text}");
    // η of every point is a plausible seed-drive value.
    let mut rows = csv::Reader::from_reader(text.as_bytes());
    let col = rows
        .headers()
        .unwrap()
        .iter()
        .position(|h| h == "efficiency_percent")
        .unwrap();
    for r in rows.records() {
        let eta: f64 = r.unwrap()[col].parse().unwrap();
        assert!((97.0..99.0).contains(&eta), "η {eta}");
    }
    let mut shards = Vec::new();
    for k in 1..=3 {
        let p = d.join(format!("shard-{k}.csv"));
        grid(&["--shard", &format!("{k}/3"), "--threads", "1"], &p);
        shards.push(p);
    }
    let merged = d.join("merged.csv");
    // Shards in a scrambled order: the merge sorts by index.
    let o = chainrig()
        .args(["multibody", "merge", "--out"])
        .arg(&merged)
        .args([&shards[2], &shards[0], &shards[1]])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(
        std::fs::read(&merged).unwrap(),
        a,
        "merged shards differ from the unsharded run"
    );

    // A missing shard is named.
    let o = chainrig()
        .args(["multibody", "merge", "--out"])
        .arg(d.join("bad.csv"))
        .args([&shards[0], &shards[2]])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("point 1 is missing"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn bad_options_are_refused_with_the_option_named() {
    let cases: [(&[&str], &str); 5] = [
        (&["--shard", "4/3"], "--shard '4/3': expected 1 <= K <= N"),
        (&["--shard", "x"], "--shard 'x': expected K/N"),
        (&["--param", "q=1"], "unknown parameter 'q'"),
        (
            &["--out", "x.txt"],
            "expected a file ending in .csv or .json",
        ),
        (&["--dt-s", "1e-3"], "is unstable: k_c_si limits the step"),
    ];
    for (args, want) in cases {
        let o = chainrig()
            .args(["multibody", "--quiet"])
            .args(args)
            .output()
            .unwrap();
        assert!(!o.status.success(), "{args:?} succeeded");
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(e.contains(want), "{args:?}: {e}");
    }
}

#[test]
fn the_report_draws_the_multibody_model_beside_zhang_tak_and_says_what_it_carries() {
    let d = dir("report");
    // A multibody CSV as `chainrig multibody --preset reference-rig` writes
    // it (its columns; values from such a run at 40–80 rpm, 5 and 9 N·m).
    let table = d.join("rig-multibody.csv");
    let mut csv = String::from("index,speed_rpm,torque_nm,efficiency_percent,power_in_w\n");
    for (i, (n, t, e)) in [
        (40, 5, 99.254),
        (40, 9, 99.259),
        (60, 5, 99.243),
        (60, 9, 99.252),
        (80, 5, 99.244),
        (80, 9, 99.250),
    ]
    .iter()
    .enumerate()
    {
        csv.push_str(&format!("{i},{n},{t},{e},0\n"));
    }
    std::fs::write(&table, csv).unwrap();
    let fixture = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fixtures/torque-sweep.mcap");
    let out = d.join("out");
    let o = chainrig()
        .arg("report")
        .arg(&fixture)
        .args(["--model-kind", "multibody", "--model-table"])
        .arg(&table)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(
        html.contains("multibody model γ = 0° (rig-multibody.csv)"),
        "no multibody curve"
    );
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        md.contains("sides with the `per-revolution` preset"),
        "{md}"
    );
    // kind = multibody without its predictions is refused with the fix named.
    let o = chainrig()
        .arg("report")
        .arg(&fixture)
        .args(["--model-kind", "multibody", "--out"])
        .arg(d.join("x"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("needs its predictions: --model-table FILE")
    );
    std::fs::remove_dir_all(&d).ok();
}
