//! `deploy/chainrig.service`, as systemd itself judges it: every hardening
//! the daemon relies on is there, and `systemd-analyze security --offline`
//! rates the unit's exposure at most 2.0 ("OK"). A machine without
//! `systemd-analyze` fails this test (scripts/test installs it).

use std::process::Command;

const UNIT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/deploy/chainrig.service");

#[test]
fn the_unit_is_hardened_and_systemd_rates_its_exposure_ok() {
    let text = std::fs::read_to_string(UNIT).unwrap();
    let lines: Vec<&str> = text.lines().filter(|l| !l.starts_with('#')).collect();
    for want in [
        "Type=notify",
        "WatchdogSec=2s",
        "LimitNOFILE=4096",
        "LimitMEMLOCK=infinity",
        "LimitRTPRIO=20",
        "PrivateDevices=yes",
        "ProtectKernelTunables=yes",
        "ProtectKernelModules=yes",
        "ProtectKernelLogs=yes",
        "ProtectControlGroups=yes",
        "RestrictNamespaces=yes",
        "SystemCallFilter=@system-service",
        "MemoryDenyWriteExecute=yes",
        "IPAddressAllow=localhost",
        "UMask=0027",
        "CapabilityBoundingSet=",
    ] {
        assert!(lines.contains(&want), "{UNIT} lacks `{want}`");
    }
    assert!(
        !lines.iter().any(|l| l.contains("CAP_NET_ADMIN")),
        "no capabilities: the receive buffer is sized by net.core.rmem_max"
    );
    assert!(
        !lines.iter().any(|l| l.starts_with("RestrictRealtime=yes")),
        "the control thread's SCHED_FIFO needs real-time scheduling allowed"
    );
    // The daemon asks for the priority its config's default names.
    let default = chainrig::config::DaemonSection::default().realtime_priority;
    assert!(
        lines.contains(&format!("LimitRTPRIO={default}").as_str()),
        "LimitRTPRIO must grant daemon.realtime_priority = {default}"
    );
    let out = Command::new("systemd-analyze")
        .args(["security", "--offline=true", UNIT])
        .output()
        .expect("systemd-analyze (Debian's systemd package; scripts/test installs it)");
    let said = String::from_utf8_lossy(&out.stdout);
    let level: f64 = said
        .lines()
        .find_map(|l| {
            l.split("Overall exposure level for chainrig.service: ")
                .nth(1)
        })
        .and_then(|l| l.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no exposure level in:\n{said}"));
    assert!(
        level <= 2.0,
        "exposure {level} (was 6.1 before hardening):\n{said}"
    );
    eprintln!("systemd-analyze security --offline: exposure {level}");
}
