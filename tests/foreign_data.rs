//! Other tools' data in: a ROS 2 campaign written by the official Python
//! `mcap` writer in another recorder's shape (frames on /from_can_bus, its
//! own JSON run events), replayed as a new user would: first without a
//! mapping (an error that says why, with numbers), then with
//! `--run-length-s`, then with an `[events]` mapping. And the embedded
//! defaults, from an empty folder.

mod support;

use std::path::{Path, PathBuf};
use std::process::Command;

use chainrig::config::{LoadedConfig, RigConfig};
use chainrig::core::pipeline::SegmentMode;
use chainrig::io::replay::{ReplayHooks, ReplayOptions, Replayed, replay_file};
use support::cli::{EXE, interop, s, scratch};

/// The other tool's event mapping, as the README shows it.
const EVENTS: &str = r#"
[events]
topic = "/rig/events"
kind_field = "event"
start = "run_start"
end = "run_end"
time_field = "t_ns"
time_unit = "ns"
condition_field = "condition"
repeat_field = "repeat"
speed_rpm_field = "speed_rpm"
torque_nm_field = "torque_nm"
"#;

/// One condition of the generated campaign: the other tool's id, the
/// speed, and both torques in the DBC's 0.0001 N·m steps.
struct Cond {
    id: u32,
    speed_rpm: f64,
    out_raw: i32,
    in_raw: i32,
}

impl Cond {
    /// Both shafts turn at the same speed (32/32 sprockets), so the energy
    /// ratio is the torque ratio of the integers on the bus.
    fn efficiency(&self) -> f64 {
        f64::from(self.out_raw) / f64::from(self.in_raw)
    }
}

/// 5 speeds × 2 torques, efficiencies 0.90 … 0.99.
fn conditions() -> Vec<Cond> {
    let mut v = Vec::new();
    for (i, speed) in [120.0, 180.0, 240.0, 300.0, 360.0].into_iter().enumerate() {
        for (j, out_raw) in [50_000, 90_000].into_iter().enumerate() {
            let k = (2 * i + j) as u32;
            let eta = 0.90 + 0.01 * f64::from(k);
            v.push(Cond {
                id: 55 + k,
                speed_rpm: speed,
                out_raw,
                in_raw: (f64::from(out_raw) / eta).round() as i32,
            });
        }
    }
    v
}

/// Writes the recording with the Python writer: `plateau_s` per condition.
fn write_campaign(path: &Path, conds: &[(&Cond, f64)], repeats: u32) {
    write_campaign_with(path, conds, repeats, serde_json::json!({}));
}

/// [`write_campaign`] with more of the writer's spec (`extra`'s keys).
fn write_campaign_with(
    path: &Path,
    conds: &[(&Cond, f64)],
    repeats: u32,
    extra: serde_json::Value,
) {
    let mut spec = serde_json::json!({
        "lead_s": 3.0,
        "gap_s": 1.0,
        "repeats": repeats,
        "run_margin_s": 0.5,
        "conditions": conds
            .iter()
            .map(|(c, p)| serde_json::json!([c.id, c.speed_rpm, c.out_raw, c.in_raw, p]))
            .collect::<Vec<_>>(),
    });
    for (k, v) in extra.as_object().unwrap() {
        spec[k] = v.clone();
    }
    let out = interop(["write-campaign", s(path), "--spec", &spec.to_string()]);
    assert!(
        out.status.success(),
        "write-campaign: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// The reference rig without a bearing calibration (the generator's
/// shafts have no drag, so η is the torque ratio), with `extra` appended.
fn config_dir(dir: &Path, extra: &str) -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("rig-configs");
    std::fs::copy(
        root.join("reference-rig.dbc"),
        dir.join("reference-rig.dbc"),
    )
    .unwrap();
    let text = std::fs::read_to_string(root.join("reference-rig.toml")).unwrap();
    let line = "calibration = \"reference-rig-bearings.toml\"\n";
    assert!(text.contains(line));
    let p = dir.join(if extra.is_empty() {
        "plain.toml"
    } else {
        "mapped.toml"
    });
    std::fs::write(&p, text.replace(line, "") + extra).unwrap();
    p
}

fn run(args: &[&str]) -> (bool, String, String) {
    run_in(None, args)
}

/// The binary with `args`, in `dir` if given: success, stdout, stderr.
fn run_in(dir: Option<&std::path::Path>, args: &[&str]) -> (bool, String, String) {
    let mut cmd = Command::new(EXE);
    cmd.args(args).env("RUST_BACKTRACE", "0");
    if let Some(d) = dir {
        cmd.current_dir(d);
    }
    let out = cmd.output().unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// The number after `flag ` in `text`.
fn number_after(text: &str, flag: &str) -> f64 {
    let at = text
        .find(flag)
        .unwrap_or_else(|| panic!("no {flag} in {text}"))
        + flag.len();
    text[at..]
        .split_whitespace()
        .next()
        .unwrap()
        .parse()
        .unwrap()
}

#[test]
fn another_tools_70_run_campaign_replays_with_its_own_events() {
    let dir = scratch("foreign-campaign");
    let rec = dir.join("other-tool.mcap");
    let conds = conditions();
    let plan: Vec<(&Cond, f64)> = conds.iter().map(|c| (c, 4.0)).collect();
    write_campaign(&rec, &plan, 7);
    let plain = config_dir(&dir, "");
    let mapped = config_dir(&dir, EVENTS);

    // 1. As the issue found it: the default run length (20 s) does not fit
    // in 4 s plateaus, and the events are in a shape of their own. An
    // error, with the numbers.
    let (ok, _, err) = run(&["replay", s(&rec), "--config", s(&plain), "--quiet"]);
    assert!(!ok, "zero runs must fail:\n{err}");
    assert!(
        err.contains("no runs found (pass --allow-empty to accept that)"),
        "{err}"
    );
    assert!(
        err.contains(
            "/rig/events: 140 of 140 event messages are in a shape chainrig does not read: \
             expected the fields type (\"run_start\", \"run_end\", …), t_ns, condition {index, speed_rpm, torque_nm}, repeat; \
             found event, t_ns, run, condition, repeat, speed_rpm, torque_nm; map them with an [events] section"
        ),
        "{err}"
    );
    // The plateaus are 4 s of frames, 8 whole blocks of 0.5 s, the first
    // of which sets the level.
    let plateaus = "70 plateaus lasted 4.0 to 4.0 s, shorter than the 22.5 s one run needs \
                    (a 0.5 s block to find the level, steady.settle_s = 2.0 s, run length 20.0 s): \
                    pass --run-length-s 1.5 (or less)";
    assert!(err.contains(plateaus), "{err}");
    let fits = number_after(&err, "--run-length-s");
    assert_eq!(fits, 4.0 - 0.5 - 2.0);
    // --allow-empty accepts it.
    let (ok, _, _) = run(&[
        "replay",
        s(&rec),
        "--config",
        s(&plain),
        "--quiet",
        "--allow-empty",
    ]);
    assert!(ok);

    // 2. The flag the message names finds the 70 runs by steady state,
    // and still warns that the events were not read.
    let (ok, _, err) = run(&[
        "replay",
        s(&rec),
        "--config",
        s(&plain),
        "--run-length-s",
        &fits.to_string(),
    ]);
    assert!(ok, "{err}");
    assert!(
        err.contains(
            "warning: 70 run(s) found without the recording's events: /rig/events: 140 of 140"
        ),
        "{err}"
    );
    let opts = |config: &Path, mode, run_length_s| ReplayOptions {
        config: Some(chainrig::io::config_files::load_config(config).unwrap()),
        mode,
        threads: 2,
        run_length_s,
        ..ReplayOptions::default()
    };
    let Replayed {
        report: steady,
        explanation: why,
    } = replay_file(
        &rec,
        opts(&plain, SegmentMode::Auto, Some(fits)),
        ReplayHooks::default(),
    )
    .unwrap();
    assert_eq!((steady.runs.len(), why.short.count), (70, 0));
    for (i, r) in steady.runs.iter().enumerate() {
        let truth = &conds[i / 7];
        assert!(r.valid, "run {i}: {:?}", r.flags);
        // A block at the plateau's edge may hold a few standstill samples
        // and still be in band: the mean speed is then within the band, and
        // η (zero power in both shafts there) exact.
        assert!(
            (r.speed_in_rpm - truth.speed_rpm).abs() < 0.01 * truth.speed_rpm,
            "run {i}: {} rpm",
            r.speed_in_rpm
        );
        assert!(
            (r.efficiency - truth.efficiency()).abs() < 1e-6,
            "run {i}: η {} against {}",
            r.efficiency,
            truth.efficiency()
        );
    }

    // 3. With the [events] mapping, default segmentation and --segment
    // events both read the other tool's runs: 70, with its condition ids
    // and repeats, 3 s each.
    for mode in [SegmentMode::Auto, SegmentMode::Events] {
        let Replayed {
            report,
            explanation: why,
        } = replay_file(&rec, opts(&mapped, mode, None), ReplayHooks::default()).unwrap();
        assert_eq!(why.reasons(), Vec::<String>::new(), "{mode:?}");
        assert_eq!((why.events_seen, why.run_starts), (140, 70));
        assert_eq!(report.runs.len(), 70, "{mode:?}");
        assert_eq!(report.conditions.len(), 10);
        for (i, r) in report.runs.iter().enumerate() {
            let truth = &conds[i / 7];
            assert_eq!(
                (r.condition.index, r.repeat, r.valid),
                (truth.id, (i % 7) as u32, true),
                "{mode:?} run {i}: {:?}",
                r.flags
            );
            // Between the events, cut to whole input revolutions: at most
            // one revolution shorter than the 3 s the events bracket.
            let d = r.t_end_s - r.t_start_s;
            let rev_s = 60.0 / truth.speed_rpm;
            assert!(d <= 3.0 + 1e-3 && d >= 3.0 - rev_s - 1e-3, "run {i}: {d} s");
            assert!(
                (r.efficiency - truth.efficiency()).abs() < 1e-6,
                "{mode:?} run {i}: η {} against {}",
                r.efficiency,
                truth.efficiency()
            );
        }
        for (c, truth) in report.conditions.iter().zip(&conds) {
            assert_eq!(c.condition.index, truth.id);
            assert_eq!(c.runs_valid, 7);
            assert!((c.efficiency_mean - truth.efficiency()).abs() < 1e-6);
        }
    }
    for segment in ["auto", "events"] {
        let (ok, _, err) = run(&[
            "replay",
            s(&rec),
            "--config",
            s(&mapped),
            "--segment",
            segment,
        ]);
        assert!(ok, "{err}");
        assert!(
            err.contains("70 runs (70 valid), 10 conditions, segmentation: events"),
            "{err}"
        );
        assert!(!err.contains("warning"), "{err}");
    }
}

/// A peer's campaign as its recorder writes it: the bus silent for 5 s
/// between runs, each run's start 1 ms before its first frame, and the
/// torque set point on the input shaft. Through `[events]` with
/// `torque_shaft = "input"` every run is valid with the exact η; by
/// steady state, the hint's run length finds every run, the last included.
#[test]
fn a_peer_campaign_with_silence_between_runs_and_input_set_points_replays_valid() {
    let dir = scratch("peer-campaign");
    let rec = dir.join("peer.mcap");
    let conds = conditions();
    let plan: Vec<(&Cond, f64)> = conds.iter().map(|c| (c, 6.0)).collect();
    let repeats = 2;
    let runs = conds.len() * repeats as usize;
    write_campaign_with(
        &rec,
        &plan,
        repeats,
        serde_json::json!({"gap_s": 5.0, "silent_gaps": true, "start_offset_s": -0.001, "set_point": "input"}),
    );
    let input = config_dir(&dir, &format!("{EVENTS}torque_shaft = \"input\"\n"));
    let (ok, _, err) = run(&["replay", s(&rec), "--config", s(&input)]);
    assert!(ok, "{err}");
    assert!(
        err.contains(&format!(
            "{runs} runs ({runs} valid), 10 conditions, segmentation: events"
        )),
        "{err}"
    );
    assert!(!err.contains("warning"), "{err}");
    let opts = |config: &Path, mode, run_length_s| ReplayOptions {
        config: Some(chainrig::io::config_files::load_config(config).unwrap()),
        mode,
        threads: 1,
        run_length_s,
        ..ReplayOptions::default()
    };
    let Replayed { report, .. } = replay_file(
        &rec,
        opts(&input, SegmentMode::Auto, None),
        ReplayHooks::default(),
    )
    .unwrap();
    assert_eq!(report.runs.len(), runs);
    for (i, r) in report.runs.iter().enumerate() {
        let truth = &conds[i / repeats as usize];
        assert!(r.valid, "run {i}: {:?}", r.flags);
        assert!(
            (r.efficiency - truth.efficiency()).abs() < 1e-6,
            "run {i}: η {} against {}",
            r.efficiency,
            truth.efficiency()
        );
    }
    // The same events held to the output torque: the input set point is
    // η⁻¹ times the output torque, outside the 2 % band wherever η < 0.98.
    let output = config_dir(&dir, EVENTS);
    let Replayed { report, .. } = replay_file(
        &rec,
        opts(&output, SegmentMode::Auto, None),
        ReplayHooks::default(),
    )
    .unwrap();
    for (i, r) in report.runs.iter().enumerate() {
        let truth = &conds[i / repeats as usize];
        let out_of_band = r.flags.iter().any(|f| f.as_str() == "out_of_band");
        if truth.efficiency() < 0.975 {
            assert!(out_of_band, "run {i}: {:?}", r.flags);
        }
        if truth.efficiency() > 0.985 {
            assert!(!out_of_band, "run {i}: {:?}", r.flags);
        }
    }
    // By steady state: the default 20 s runs fit no 6 s plateau, and the
    // hint counts all of them, the one the file ends in too.
    let plain = config_dir(&dir, "");
    let (ok, _, err) = run(&["replay", s(&rec), "--config", s(&plain), "--quiet"]);
    assert!(!ok, "{err}");
    let plateaus =
        format!("{runs} plateaus lasted 6.0 to 6.0 s, shorter than the 22.5 s one run needs");
    assert!(err.contains(&plateaus), "{err}");
    let fits = number_after(&err, "--run-length-s");
    // 12 blocks of 0.5 s: one sets the level, 4 settle, 7 remain.
    assert_eq!(fits, 3.5);
    let Replayed {
        report,
        explanation,
    } = replay_file(
        &rec,
        opts(&plain, SegmentMode::SteadyState, Some(fits)),
        ReplayHooks::default(),
    )
    .unwrap();
    assert_eq!((report.runs.len(), explanation.short.count), (runs, 0));
    for (i, r) in report.runs.iter().enumerate() {
        let truth = &conds[i / repeats as usize];
        assert!(r.valid, "run {i}: {:?}", r.flags);
        assert!((r.efficiency - truth.efficiency()).abs() < 1e-6, "run {i}");
    }
    // Without a mapping, the events are not read and said so, but they
    // are not runs missed: no "suggests more".
    let (ok, _, err) = run(&[
        "replay",
        s(&rec),
        "--config",
        s(&plain),
        "--run-length-s",
        "3.5",
    ]);
    assert!(ok, "{err}");
    assert!(
        err.contains(&format!(
            "warning: {runs} run(s) found without the recording's events: /rig/events: {} of {}",
            2 * runs,
            2 * runs
        )),
        "{err}"
    );
    assert!(!err.contains("suggests more"), "{err}");

    // A mapping that does not fit the recording is an error naming why.
    let wrong = |name: &str, events: String, expect: &[&str]| {
        let cfg = config_dir(&dir, &events);
        let named = dir.join(name);
        std::fs::rename(&cfg, &named).unwrap();
        let (ok, _, err) = run(&["replay", s(&rec), "--config", s(&named), "--quiet"]);
        assert!(!ok, "{name}: {err}");
        assert!(
            err.contains("peer.mcap: the rig config's [events] mapping does not fit the recording"),
            "{name}: {err}"
        );
        for e in expect {
            assert!(err.contains(e), "{name}: {err}");
        }
    };
    wrong(
        "topic.toml",
        EVENTS.replace("topic = \"/rig/events\"", "topic = \"/peer/events\""),
        &[
            "[events] topic = \"/peer/events\": the recording has no messages on that topic (its JSON topics are /rig/events)",
        ],
    );
    wrong(
        "kind.toml",
        EVENTS.replace("start = \"run_start\"", "start = \"begin\""),
        &[&format!(
            "[events] start = \"begin\": none of the {} messages on /rig/events has event = \"begin\"; \
             the kinds found are \"run_start\" ({runs}), \"run_end\" ({runs})",
            2 * runs
        )],
    );
    wrong(
        "unit.toml",
        EVENTS.replace("time_unit = \"ns\"", "time_unit = \"ms\""),
        &[
            "[events] time_field = \"t_ns\", time_unit = \"ms\": the run events fall at",
            "with time_unit = \"ns\" they fall inside it",
        ],
    );
}

#[test]
fn fewer_runs_than_plateaus_warns_with_their_lengths() {
    let dir = scratch("foreign-short");
    let rec = dir.join("mixed.mcap");
    let conds = conditions();
    // One 7 s plateau fits a 3 s run, one 4 s plateau does not.
    write_campaign(&rec, &[(&conds[0], 7.0), (&conds[3], 4.0)], 1);
    let plain = config_dir(&dir, "");
    let (ok, _, err) = run(&[
        "replay",
        s(&rec),
        "--config",
        s(&plain),
        "--run-length-s",
        "3",
        "--settle-s",
        "1",
    ]);
    assert!(ok, "{err}");
    assert!(
        err.contains(
            "warning: 1 run(s) found, the recording suggests more: 1 plateaus lasted 4.0 to 4.0 s, \
             shorter than the 4.5 s one run needs (a 0.5 s block to find the level, steady.settle_s = 1.0 s, \
             run length 3.0 s): pass --run-length-s 2.5 (or less)"
        ),
        "{err}"
    );
    let (ok, _, err) = run(&[
        "replay",
        s(&rec),
        "--config",
        s(&plain),
        "--run-length-s=-1",
    ]);
    assert!(
        !ok && err.contains("--run-length-s: expected a positive number of seconds, found -1"),
        "{err}"
    );
}

#[test]
fn events_mapping_errors_name_the_key() {
    let base = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("rig-configs/reference-rig.toml"),
    )
    .unwrap();
    let check = |events: &str, key: &str, what: &str| {
        let e = RigConfig::from_toml_str(&format!("{base}{events}"), "rig.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("rig.toml") && e.contains(key) && e.contains(what),
            "{e}"
        );
    };
    check(
        &EVENTS.replace("end = \"run_end\"", "end = \"run_start\""),
        "events.end",
        "expected a kind other than events.start, found \"run_start\" for both",
    );
    check(
        &EVENTS.replace("time_unit = \"ns\"", "time_unit = \"minutes\""),
        "events.time_unit",
        "minutes",
    );
    check(&EVENTS.replace("kind_field", "kind"), "events", "kind");
    check(
        &EVENTS.replace("condition_field = \"condition\"", "condition_field = \" \""),
        "events.condition_field",
        "expected a non-empty name",
    );
    // The mapping loads as written.
    let c = RigConfig::from_toml_str(&format!("{base}{EVENTS}"), "rig.toml").unwrap();
    assert_eq!(c.events.unwrap().speed_rpm_field, "speed_rpm");
}

#[test]
fn simulate_model_and_init_work_from_an_empty_folder() {
    let dir = scratch("empty-folder");
    let in_dir = |args: &[&str]| run_in(Some(&dir), args);
    // simulate with the compiled-in reference rig: 2 runs recorded, and the
    // attached config is the reference one.
    let (ok, _, err) = in_dir(&[
        "simulate",
        "--out",
        "x.mcap",
        "--speeds",
        "60",
        "--offsets",
        "0",
        "--repeats",
        "2",
        "--run-length-s",
        "2",
        "--rate-hz",
        "200",
    ]);
    assert!(ok, "{err}");
    assert!(
        err.contains("wrote x.mcap: 2 runs in 1 conditions"),
        "{err}"
    );
    let report = chainrig::io::replay::replay_file(
        &dir.join("x.mcap"),
        Default::default(),
        ReplayHooks::default(),
    )
    .unwrap()
    .report;
    assert_eq!(report.runs.len(), 2);
    assert_eq!(report.summary.rig.as_deref(), Some("reference-rig"));
    assert!(
        report.summary.bearing_calibration.is_some(),
        "the compiled-in calibration applies"
    );
    // model: the paper's grid from the compiled-in config.
    let (ok, out, err) = in_dir(&[
        "model",
        "--speeds",
        "60",
        "--torques",
        "5",
        "--offsets",
        "0",
        "--quiet",
        "--out",
        "m.csv",
    ]);
    assert!(ok, "{out}{err}");
    // init writes the three files, which load; a second init refuses and names them.
    let (ok, _, err) = in_dir(&["init", "newrig"]);
    assert!(ok, "{err}");
    let loaded =
        chainrig::io::config_files::load_config(&dir.join("newrig/reference-rig.toml")).unwrap();
    assert_eq!(loaded.config, LoadedConfig::reference().config);
    let (ok, _, err) = in_dir(&["init", "newrig"]);
    assert!(!ok);
    for f in [
        "reference-rig.toml",
        "reference-rig.dbc",
        "reference-rig-bearings.toml",
    ] {
        assert!(err.contains(&format!("newrig/{f}")), "{err}");
    }
    assert!(err.contains("refusing to overwrite"), "{err}");
    // --config still overrides: a config that does not exist is an error naming it.
    let (ok, _, err) = in_dir(&["simulate", "--out", "y.mcap", "--config", "nope.toml"]);
    assert!(!ok && err.contains("nope.toml"), "{err}");
}

/// The reference DBC as a production one would have it: the input torque
/// message carries a page switch, the torque on page 0 and a temperature
/// on page 1, with the counter and status plain.
fn multiplexed_dbc() -> String {
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("rig-configs/reference-rig.dbc"),
    )
    .unwrap();
    let head = "BO_ 257 TorqueIn: 8 InputTorqueSensor\n";
    let old = " SG_ Torque : 0|32@1- (0.0001,0) [-214748.3648|214748.3647] \"N.m\" Chainrig\n";
    assert!(
        text.contains(&format!("{head}{old}")),
        "the reference DBC changed"
    );
    text.replacen(
        &format!("{head}{old}"),
        &format!(
            "{head} SG_ Page M : 48|8@1+ (1,0) [0|255] \"\" Chainrig\n\
             \x20SG_ Torque m0 : 0|32@1- (0.0001,0) [-214748.3648|214748.3647] \"N.m\" Chainrig\n\
             \x20SG_ Temperature m1 : 0|16@1- (0.1,0) [-3276.8|3276.7] \"degC\" Chainrig\n"
        ),
        1,
    )
}

#[test]
fn a_multiplexed_production_dbc_decodes_the_rig() {
    use chainrig::core::dbc::DecodeTable;
    use chainrig::core::frame::Frame;
    use chainrig::core::samples::Decoder;

    let dir = scratch("foreign-mux");
    let plain = support::rig::Plan {
        speeds: &[60.0],
        torques: &[5.0, 9.0],
        offsets: &[0.0],
        repeats: 2,
        ..support::rig::SMALL
    }
    .loaded();
    let rec = dir.join("campaign.mcap");
    support::rig::record(&plain, chainrig::sim::rig::Truth::realistic(7, 200.0), &rec);
    let mut muxed = plain.clone();
    muxed.dbc_text = multiplexed_dbc();
    let replay = |loaded: &LoadedConfig| {
        chainrig::io::replay::replay_file(
            &rec,
            ReplayOptions {
                config: Some(loaded.clone()),
                threads: 1,
                ..ReplayOptions::default()
            },
            ReplayHooks::default(),
        )
        .unwrap()
        .report
    };
    // The rig sends page 0 only: the role bound to the m0 signal, and the
    // plain counter and status beside it, decode exactly as before.
    let (a, b) = (replay(&plain), replay(&muxed));
    assert_eq!(a.runs.len(), 4);
    assert_eq!(a.runs, b.runs);
    assert_eq!(a.summary.frames, b.summary.frames);

    // A page-1 frame updates no torque: the role keeps its page-0 value
    // until the next page-0 frame.
    let table = DecodeTable::from_dbc_str(&muxed.dbc_text, "mux.dbc").unwrap();
    let mut d = Decoder::new(table, &muxed.config, "rig.toml").unwrap();
    let frame = |t: u64, id: u32, data: [u8; 8]| Frame {
        timestamp_ns: t,
        id,
        dlc: 8,
        data,
        ..Frame::default()
    };
    let torque = |nm_e4: i32, page: u8, counter: u8| {
        let b = nm_e4.to_le_bytes();
        [b[0], b[1], b[2], b[3], counter, 0, page, 0]
    };
    let speed = |counter: u8| {
        let b = 60_000i32.to_le_bytes();
        [b[0], b[1], b[2], b[3], 0, 0, counter, 0]
    };
    let mut cycle = |k: u8, torque_in: [u8; 8]| {
        let t = u64::from(k) * 1_000_000;
        let mut out = None;
        for (id, data) in [
            (0x101, torque_in),
            (0x102, torque(40_000, 0, k)),
            (0x111, speed(k)),
            (0x112, speed(k)),
        ] {
            out = d.on_frame(&frame(t, id, data)).or(out);
        }
        out.expect("every message of the cycle arrived")
    };
    assert_eq!(cycle(0, torque(52_000, 0, 0)).torque_in_nm, 5.2);
    // Page 1 carries 23.5 °C where page 0 has the torque.
    assert_eq!(cycle(1, torque(235, 1, 1)).torque_in_nm, 5.2);
    assert_eq!(cycle(2, torque(53_000, 0, 2)).torque_in_nm, 5.3);
    assert_eq!(
        d.stats().by_id[&0x101].lost,
        0,
        "the plain counter counts every page"
    );
}

#[test]
fn daemon_virtual_rig_runs_from_an_empty_folder_without_config() {
    use support::daemon::{Proc, free_port, http, signal};
    let dir = scratch("empty-folder-daemon");
    let port = free_port();
    let log = std::fs::File::create(dir.join("daemon.log")).unwrap();
    // No --data-dir: the demo records in the user's state directory, never
    // in the compiled-in config's /var/lib/chainrig.
    let state = dir.join("state");
    let mut child: Proc = Command::new(EXE)
        .args([
            "daemon",
            "--virtual-rig",
            "--listen",
            &format!("127.0.0.1:{port}"),
        ])
        .env("XDG_STATE_HOME", &state)
        .current_dir(&dir)
        .stdin(std::process::Stdio::null())
        .stdout(log.try_clone().unwrap())
        .stderr(log)
        .spawn()
        .unwrap()
        .into();
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(20);
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(
            std::time::Instant::now() < deadline && child.try_wait().unwrap().is_none(),
            "the daemon never listened:\n{}",
            std::fs::read_to_string(dir.join("daemon.log")).unwrap_or_default()
        );
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let (status, body) = http(port, "GET", "/status", None);
    assert_eq!(status, 200, "{body}");
    // The compiled-in reference plan: 5 speeds × 2 offsets × 7 repeats.
    assert!(
        body.contains("\"rig\":\"reference-rig\"") && body.contains("\"runs_total\":70"),
        "{body}"
    );
    // No token file: one made for the run, printed with the dashboard's
    // address; control takes it and refuses anything else.
    let text = std::fs::read_to_string(dir.join("daemon.log")).unwrap();
    let data = state.join("chainrig/virtual-rig");
    assert!(
        text.contains(&format!("data in {}", data.display())),
        "{text}"
    );
    let prefix = format!("open the dashboard at http://127.0.0.1:{port}/#token=");
    let token: String = text
        .split(&prefix)
        .nth(1)
        .unwrap_or_else(|| panic!("no dashboard address in {text}"))
        .chars()
        .take_while(char::is_ascii_hexdigit)
        .collect();
    assert_eq!(token.len(), 64, "{text}");
    assert_eq!(http(port, "POST", "/plan/pause", None).0, 401);
    assert_eq!(
        http(port, "POST", "/plan/pause", Some("0".repeat(64).as_str())).0,
        401
    );
    let (status, body) = http(port, "POST", "/plan/pause", Some(&token));
    assert_ne!(status, 401, "{body}");
    // The page at that address takes the token from the fragment and
    // drops it from the address bar.
    let mut browser =
        support::browser::Browser::launch(&dir.join("profile"), std::time::Duration::from_secs(60));
    let mut page = browser.open(&format!("http://127.0.0.1:{port}/#token={token}"));
    let got = page.wait_for(
        "the token in its box",
        &format!(
            "document.getElementById('token').value === '{token}' && location.hash === '' \
             && localStorage.getItem('chainrig-token') === '{token}'"
        ),
    );
    assert_eq!(got, serde_json::Value::Bool(true));
    drop(page);
    browser.close();
    signal(&child, libc::SIGTERM);
    assert!(child.wait().unwrap().success());
    assert!(data.is_dir());
    // Without --virtual-rig the config is still required.
    let (ok, _, err) = run(&["daemon", "--data-dir", s(&dir.join("data"))]);
    assert!(!ok && err.contains("--config"), "{err}");
}
