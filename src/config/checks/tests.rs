//! The checks on the reference config and on one bad setting at a time:
//! each error names the file, the key and what was expected.

use crate::config::LoadedConfig;
use crate::config::rig::*;
use crate::testing::reference_config_path;

const REFERENCE: &str = include_str!("../../../rig-configs/reference-rig.toml");

#[test]
fn reference_config_loads_with_its_dbc_and_calibration() {
    let l = LoadedConfig::reference();
    assert_eq!(l.config.rig.name, "reference-rig");
    assert_eq!(l.config.plan.repeats, 7);
    assert_eq!(l.config.plan.run_length_s, 20.0);
    assert!(l.bearings.is_some());
    assert_eq!(l.dbc_name, "reference-rig.dbc");
}

#[test]
fn errors_name_file_key_line_and_what_was_expected() {
    // (text replaced, replacement, what the message must say); every
    // message starts with the file name.
    let cases = [
        ("repeats = 7", "repeats = \"seven\"", "key `plan.repeats`"),
        (
            "repeats = 7",
            "repeats = 0",
            "key `plan.repeats`: expected at least 1",
        ),
        ("mu1 = 0.11", "mu_1 = 0.11", "unknown field `mu_1`"),
        (
            "speeds_rpm = [40.0,",
            "speeds_rpm = [4000.0,",
            "key `plan.speeds_rpm[0]`: expected 0 < speed <= limits.max_speed_rpm (1700)",
        ),
        (
            "accuracy_of = \"full_scale\"",
            "accuracy_of = \"fs\"",
            "unknown variant `fs`",
        ),
        ("[plan]", "[plan\n", "rig.toml:"),
    ];
    for (from, to, want) in cases {
        let e = RigConfig::from_toml_str(&REFERENCE.replace(from, to), "rig.toml")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("rig.toml:"), "{e}");
        assert!(e.contains(want), "{e} lacks {want}");
    }
    // Parse errors carry the line of the offending key.
    let e = RigConfig::from_toml_str(
        &REFERENCE.replace("repeats = 7", "repeats = \"seven\""),
        "rig.toml",
    )
    .unwrap_err();
    let line = REFERENCE
        .lines()
        .position(|l| l.starts_with("repeats = 7"))
        .unwrap()
        + 1;
    assert!(
        e.to_string().starts_with(&format!("rig.toml:{line}:")),
        "{e}"
    );
}

#[test]
fn accuracy_is_read_as_a_rectangular_limit() {
    let s = DataSheet {
        model: String::new(),
        rated_capacity: 20.0,
        accuracy_percent: 0.1,
        accuracy_of: AccuracyOf::FullScale,
    };
    // 0.1 % of 20 N·m = 0.02 N·m, /√3.
    assert!((s.standard_uncertainty(5.0) - 0.02 / 3f64.sqrt()).abs() < 1e-15);
    let r = DataSheet {
        accuracy_of: AccuracyOf::Reading,
        ..s
    };
    assert!((r.standard_uncertainty(-5.0) - 0.005 / 3f64.sqrt()).abs() < 1e-15);
}

fn reference_text() -> String {
    std::fs::read_to_string(reference_config_path()).unwrap()
}

fn error_of(edit: impl Fn(String) -> String) -> String {
    RigConfig::from_toml_str(&edit(reference_text()), "rig.toml")
        .unwrap_err()
        .to_string()
}

#[test]
fn the_reference_config_has_the_daemon_and_safety_sections() {
    let c = RigConfig::from_toml_str(&reference_text(), "rig.toml").unwrap();
    assert_eq!(c.safety.command_rate_hz, 50.0);
    assert_eq!(c.daemon.listen, "127.0.0.1:8080");
    assert_eq!(c.daemon.token_file, None);
}

#[test]
fn bad_daemon_and_safety_settings_name_the_file_the_key_and_what_was_expected() {
    let m = error_of(|t| t.replace("command_rate_hz = 50.0", "command_rate_hz = 4.0"));
    assert!(
        m.contains("rig.toml")
            && m.contains("safety.command_rate_hz")
            && m.contains("at least 10 Hz"),
        "{m}"
    );
    let m = error_of(|t| t.replace("listen = \"127.0.0.1:8080\"", "listen = \"localhost\""));
    assert!(
        m.contains("daemon.listen") && m.contains("expected an address and port"),
        "{m}"
    );
    let m = error_of(|t| t.replace("stale_abort_ms = 100.0", "stale_abort_ms = -1.0"));
    assert!(
        m.contains("safety.stale_abort_ms") && m.contains("positive"),
        "{m}"
    );
    let m = error_of(|t| t.replace("bitrate_bit_s = 1000000.0", "bitrate = 1000000.0"));
    assert!(m.contains("rig.toml") && m.contains("bitrate"), "{m}");
    let m = error_of(|t| {
        t.replace(
            "command_gap_abort_ms = 100.0",
            "command_gap_abort_ms = 250.0",
        )
    });
    assert!(
        m.contains("safety.command_gap_abort_ms")
            && m.contains("under the actuators' 200 ms watchdog"),
        "{m}"
    );
    let m = error_of(|t| {
        t.replace(
            "allowed_hosts = []",
            "allowed_hosts = [\"http://rig:8080\"]",
        )
    });
    assert!(
        m.contains("daemon.allowed_hosts") && m.contains("http://rig:8080"),
        "{m}"
    );
}

#[test]
fn a_rig_name_that_is_not_a_safe_file_name_stem_is_refused() {
    for bad in ["../../x", "a/b", "", ".hidden", "x..y", "rig name", "ünï"] {
        let m = error_of(|t| t.replace("name = \"reference-rig\"", &format!("name = \"{bad}\"")));
        assert!(
            m.contains("rig.toml") && m.contains("rig.name") && m.contains("file-name stem"),
            "{bad}: {m}"
        );
    }
    for good in ["rig-2", "Stand_B.v2", "a"] {
        let text =
            reference_text().replace("name = \"reference-rig\"", &format!("name = \"{good}\""));
        RigConfig::from_toml_str(&text, "rig.toml").unwrap();
    }
}
