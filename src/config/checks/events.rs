//! `[events]`: another tool's run events mapped onto ours.

use crate::config::parse::ConfigError;
use crate::config::rig::RigConfig;

use super::invalid::Check;

pub(super) fn check(c: &RigConfig, ch: &Check) -> Result<(), ConfigError> {
    let bad = |key: &str, message: String| ch.bad(key, message);
    if let Some(e) = &c.events {
        for (key, v) in [
            ("events.topic", Some(&e.topic)),
            ("events.kind_field", Some(&e.kind_field)),
            ("events.start", Some(&e.start)),
            ("events.end", Some(&e.end)),
            ("events.abort", e.abort.as_ref()),
            ("events.time_field", e.time_field.as_ref()),
            ("events.condition_field", Some(&e.condition_field)),
            ("events.repeat_field", e.repeat_field.as_ref()),
            ("events.speed_rpm_field", Some(&e.speed_rpm_field)),
            ("events.torque_nm_field", Some(&e.torque_nm_field)),
        ] {
            if v.is_some_and(|v| v.trim().is_empty()) {
                return bad(key, "expected a non-empty name".into());
            }
        }
        if e.start == e.end {
            return bad(
                "events.end",
                format!(
                    "expected a kind other than events.start, found \"{}\" for both",
                    e.end
                ),
            );
        }
        if let Some(a) = &e.abort
            && (*a == e.start || *a == e.end)
        {
            return bad(
                "events.abort",
                format!("expected a kind other than events.start and events.end, found \"{a}\""),
            );
        }
    }
    Ok(())
}
