//! Every bad input gets a clear error naming the file, the key or line, and
//! what was expected. One row per case; each asserts its message.

mod support;

use chainrig::config::BearingCalibration;
use chainrig::config::{LoadedConfig, RigConfig};
use chainrig::core::pipeline::SegmentMode;
use chainrig::core::session::Session;
use chainrig::io::candump::parse_line;

const CONFIG: &str = include_str!("../rig-configs/reference-rig.toml");
const DBC: &str = include_str!("../rig-configs/reference-rig.dbc");
const BEARINGS: &str = include_str!("../rig-configs/reference-rig-bearings.toml");

fn config_error(text: String) -> String {
    RigConfig::from_toml_str(&text, "rig.toml")
        .unwrap_err()
        .to_string()
}

fn calibration_error(text: String) -> String {
    BearingCalibration::from_toml_str(&text, "cal.toml")
        .unwrap_err()
        .to_string()
}

/// Bind a DBC (and optionally an edited config) the way replay does.
fn binding_error(config: String, dbc: String) -> String {
    let loaded = LoadedConfig::from_parts("rig.toml".into(), config, "rig.dbc".into(), dbc, None);
    match loaded {
        Err(e) => e.to_string(),
        Ok(l) => match Session::new(&l, SegmentMode::Auto, false) {
            Err(e) => e.to_string(),
            Ok(_) => "no error".into(),
        },
    }
}

fn candump_error(line: &str) -> String {
    parse_line(line, "dump.log", 3).unwrap_err().to_string()
}

#[test]
fn every_bad_input_is_refused_with_its_message() {
    let c = |from: &str, to: &str| {
        assert!(
            CONFIG.contains(from),
            "fixture text `{from}` not in the config"
        );
        CONFIG.replacen(from, to, 1)
    };
    let b = |from: &str, to: &str| {
        assert!(
            BEARINGS.contains(from),
            "fixture text `{from}` not in the calibration"
        );
        BEARINGS.replacen(from, to, 1)
    };
    let d = |from: &str, to: &str| {
        assert!(DBC.contains(from), "fixture text `{from}` not in the DBC");
        DBC.replacen(from, to, 1)
    };
    let line_of = |needle: &str| CONFIG.lines().position(|l| l.contains(needle)).unwrap() + 1;
    let cases: Vec<(&str, String, Vec<String>)> = vec![
        // Rig configs.
        ("typo in a key", config_error(c("mu1 = ", "mu_1 = ")), vec!["rig.toml:".into(), "key `chain.mu_1`".into(), "did you mean `mu1`?".into()]),
        ("typo in a section", config_error(c("[steady]", "[stedy]")), vec!["unknown field `stedy`".into(), "did you mean `steady`?".into()]),
        ("string for a number", config_error(c("repeats = 7", "repeats = \"7\"")), vec![format!("rig.toml:{}:", line_of("repeats = 7")), "key `plan.repeats`".into()]),
        ("zero repeats", config_error(c("repeats = 7", "repeats = 0")), vec!["key `plan.repeats`: expected at least 1 repeat, found 0".into()]),
        ("negative run length", config_error(c("run_length_s = 20.0", "run_length_s = -1.0")), vec!["key `plan.run_length_s`: expected a positive number, found -1".into()]),
        ("speed over the limit", config_error(c("speeds_rpm = [40.0,", "speeds_rpm = [40.0, 1800.0,")), vec!["key `plan.speeds_rpm[1]`: expected 0 < speed <= limits.max_speed_rpm (1700), found 1800".into()]),
        ("calibration speed over the limit", config_error(c("speeds_rpm = [50.0, 75.6,", "speeds_rpm = [50.0, 1900.0,")), vec!["key `calibration.speeds_rpm[1]`: expected 0 < speed <= limits.max_speed_rpm (1700), found 1900".into()]),
        ("calibration with one speed", config_error(c("speeds_rpm = [50.0, 75.6, 101.1, 126.7, 152.2, 177.8, 203.3, 228.9, 254.4, 280.0]", "speeds_rpm = [50.0]")), vec!["key `calibration.speeds_rpm`: expected at least 2 speeds to fit a drag law, found 1".into()]),
        ("zero calibration hold", config_error(c("hold_s = 5.0", "hold_s = 0.0")), vec!["key `calibration.hold_s`: expected a positive number, found 0".into()]),
        ("torque over the limit", config_error(c("torques_nm = [5.0]", "torques_nm = [15.0]")), vec!["key `plan.torques_nm[0]`: expected 0 < torque <= limits.max_torque_nm (13), found 15".into()]),
        ("empty offsets", config_error(c("offsets_deg = [0.0, 2.0]", "offsets_deg = []")), vec!["key `plan.offsets_deg`: expected a non-empty list".into()]),
        ("no interfaces", config_error(c("interfaces = [\"can0\"]", "interfaces = []")), vec!["key `can.interfaces`: expected at least one interface name".into()]),
        ("zero rate", config_error(c("transducer_rate_hz = 1000.0", "transducer_rate_hz = 0.0")), vec!["key `can.transducer_rate_hz`: expected a positive number, found 0".into()]),
        ("bad accuracy basis", config_error(c("accuracy_of = \"full_scale\"", "accuracy_of = \"fullscale\"")), vec!["key `transducers.torque_in.accuracy_of`".into(), "unknown variant `fullscale`".into(), "did you mean `full_scale`?".into()]),
        ("negative accuracy", config_error(c("accuracy_percent = 0.1", "accuracy_percent = -0.1")), vec!["key `transducers.torque_in.accuracy_percent`: expected a percentage >= 0".into()]),
        ("zero rated capacity", config_error(c("rated_capacity = 20.0", "rated_capacity = 0.0")), vec!["key `transducers.torque_in.rated_capacity`: expected a positive number".into()]),
        ("missing section", config_error(c("[limits]\nmax_speed_rpm = 1700.0\nmax_torque_nm = 13.0\n", "")), vec!["missing field `limits`".into()]),
        ("missing key", config_error(c("max_torque_nm = 13.0\n", "")), vec!["key `limits`".into(), "missing field `max_torque_nm`".into()]),
        ("zero teeth", config_error(c("n_s1 = 32", "n_s1 = 0")), vec!["key `chain.n_s1`: expected tooth counts of at least 1".into()]),
        ("negative teeth", config_error(c("n_s1 = 32", "n_s1 = -32")), vec!["key `chain.n_s1`".into()]),
        ("unknown preset", config_error(c("preset = \"zhang-tak-2020\"", "preset = \"zhang-tak\"")), vec!["key `model.preset`".into(), "zhang-tak-2020".into()]),
        ("TOML syntax", config_error(c("[plan]", "[plan")), vec!["rig.toml:".into()]),
        ("bad block length", config_error(c("block_s = 0.5", "block_s = 0.0")), vec!["key `steady.block_s`: expected a positive number".into()]),
        ("bad stale timeout", config_error(c("stale_timeout_ms = 50.0", "stale_timeout_ms = -5.0")), vec!["key `validity.stale_timeout_ms`".into()]),
        // DBCs and signal roles.
        ("DBC syntax", binding_error(CONFIG.into(), d("BO_ 257 TorqueIn: 8", "BO_ 257 TorqueIn 8")), vec!["rig.dbc:".into(), "syntax".into()]),
        ("role names a missing signal", binding_error(c("signal = \"TorqueIn.Torque\"", "signal = \"TorqueIn.Torq\""), DBC.into()), vec!["Torq".into(), "Did you mean \"Torque\"?".into()]),
        ("role names a missing message", binding_error(c("signal = \"TorqueIn.Torque\"", "signal = \"TorqeIn.Torque\""), DBC.into()), vec!["TorqeIn".into(), "TorqueIn".into()]),
        ("role without a dot", binding_error(c("signal = \"TorqueIn.Torque\"", "signal = \"Torque\""), DBC.into()), vec!["key `signals.torque_in.signal`: expected `Message.Signal`, found \"Torque\"".into()]),
        ("extended multiplexing", binding_error(CONFIG.into(), d(" SG_ Counter : 32|8@1+ (1,0) [0|255] \"\" Chainrig\n SG_ Status : 40|8@1+", " SG_ Counter M : 32|8@1+ (1,0) [0|255] \"\" Chainrig\n SG_ Status m1M : 40|8@1+")), vec!["message TorqueIn (0x101)".into(), "extended multiplexing (SG_MUL_VAL_".into(), "only simple multiplexing".into()]),
        ("signal beyond the DLC", binding_error(CONFIG.into(), d("BO_ 257 TorqueIn: 8", "BO_ 257 TorqueIn: 4")), vec!["TorqueIn".into(), "exceed".into()]),
        // Bearing calibrations.
        ("calibration format", calibration_error(b("chainrig-bearings/1", "chainrig-bearings/9")), vec!["cal.toml: key `format`: expected \"chainrig-bearings/1\", found \"chainrig-bearings/9\"".into()]),
        ("calibration date", calibration_error(b("date = \"2026-12-01\"", "date = \"12/01/2026\"")), vec!["cal.toml: key `date`: expected a date YYYY-MM-DD".into()]),
        ("calibration missing shaft", calibration_error(BEARINGS[..BEARINGS.find("[output]").unwrap()].to_string()), vec!["missing field `output`".into()]),
        ("calibration covariance shape", calibration_error(b("covariance = [[", "covariance = [[1.0], [")), vec!["key `input.covariance`: expected a 2×2 matrix".into()]),
        ("calibration speed range", calibration_error(b("speed_min_rpm = 50.0", "speed_min_rpm = 500.0")), vec!["key `input.speed_max_rpm`: expected 0 <= speed_min_rpm < speed_max_rpm".into()]),
        ("calibration unknown form", calibration_error(b("form = \"polynomial\"", "form = \"poly\"")), vec!["key `input.form`".into(), "unknown variant `poly`".into()]),
        // candump logs.
        ("candump no timestamp", candump_error("can0 101#00"), vec!["dump.log:3: no `(timestamp)` at the start".into()]),
        ("candump FD frame", candump_error("(1.0) can0 101##100"), vec!["dump.log:3: CAN FD frame".into()]),
        ("candump odd hex", candump_error("(1.0) can0 101#ABC"), vec!["dump.log:3: data `ABC` is not 0..8 whole bytes".into()]),
    ];
    assert!(cases.len() >= 30, "{} cases", cases.len());
    let mut failures = Vec::new();
    for (name, message, wants) in &cases {
        for w in wants {
            if !message.contains(w.as_str()) {
                failures.push(format!("{name}: «{message}» lacks «{w}»"));
            }
        }
    }
    assert!(failures.is_empty(), "\n{}", failures.join("\n"));
}

#[test]
fn a_calibration_of_another_rig_is_refused() {
    let dir = support::cli::scratch("bad-calibration-rig");
    std::fs::write(dir.join("rig.toml"), CONFIG).unwrap();
    std::fs::write(dir.join("reference-rig.dbc"), DBC).unwrap();
    std::fs::write(
        dir.join("reference-rig-bearings.toml"),
        BEARINGS.replace("rig = \"reference-rig\"", "rig = \"rig-b\""),
    )
    .unwrap();
    let e = chainrig::io::config_files::load_config(&dir.join("rig.toml"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("reference-rig-bearings.toml: key `rig`: expected \"reference-rig\""),
        "{e}"
    );
    assert!(e.contains("found \"rig-b\""), "{e}");
}

#[test]
fn bad_recordings_name_the_file() {
    let dir = support::cli::scratch("bad-recordings");
    let not_mcap = dir.join("notes.mcap");
    std::fs::write(&not_mcap, "this is not an MCAP file\n").unwrap();
    let e = chainrig::io::replay::replay_file(
        &not_mcap,
        Default::default(),
        chainrig::io::replay::ReplayHooks::default(),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("notes.mcap"), "{e}");
    let missing = dir.join("missing.mcap");
    let e = chainrig::io::replay::replay_file(
        &missing,
        Default::default(),
        chainrig::io::replay::ReplayHooks::default(),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("missing.mcap"), "{e}");
}
