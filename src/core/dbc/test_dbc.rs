//! DBC texts for the tests: the reference rig's, and a one-message probe
//! file built from signal lines.

use crate::core::dbc::DecodeTable;

const REFERENCE: &str = include_str!("../../../rig-configs/reference-rig.dbc");

pub(super) fn reference() -> DecodeTable {
    DecodeTable::from_dbc_str(REFERENCE, "reference-rig.dbc").expect("reference DBC loads")
}

pub(super) fn header() -> String {
    "VERSION \"\"\n\nNS_ :\n\nBS_:\n\nBU_: Node\n\n".to_string()
}

/// A DBC with one message `Probe` (0x123) holding the given signal lines.
pub(super) fn probe_dbc(dlc: u64, signal_lines: &[String], extra: &str) -> String {
    let mut text = header();
    text.push_str(&format!("BO_ 291 Probe: {dlc} Node\n"));
    for line in signal_lines {
        text.push_str(&format!(" {line}\n"));
    }
    text.push('\n');
    text.push_str(extra);
    text
}

pub(super) fn signal_line(
    name: &str,
    start: u64,
    size: u64,
    motorola: bool,
    signed: bool,
    factor: f64,
    offset: f64,
) -> String {
    format!(
        "SG_ {name} : {start}|{size}@{}{} ({factor:?},{offset:?}) [0|0] \"u\" Node",
        if motorola { 0 } else { 1 },
        if signed { '-' } else { '+' },
    )
}
