//! What a plan asks of the operator, in words: the chain off before the
//! bearing calibration, the chain back on (with the first offset) before a
//! test plan, and each later offset. The virtual rig's own plans say the
//! same, so a simulated recording reads like a live one.

/// The calibration plan's prompt: the sweep measures the bearings alone.
pub const CHAIN_OFF_PROMPT: &str = "Take the chain off and confirm: bearing calibration sweep";

/// The test plan's first prompt. A calibration sweep leaves the chain off,
/// so every test plan has the operator confirm it is fitted before its
/// first condition, as the sweep has them confirm it is off.
pub fn chain_on_prompt(offset_deg: f64) -> String {
    format!("Fit the chain, set the lateral offset to {offset_deg}° and confirm: test plan")
}

/// A later condition of a test plan at another offset (moved by hand).
pub fn offset_prompt(offset_deg: f64) -> String {
    format!("Set the lateral offset to {offset_deg}° and confirm")
}
