//! The rig's name (recordings are named after it) and its chain's teeth.

use crate::config::parse::ConfigError;
use crate::config::rig::RigConfig;

use super::invalid::Check;

pub(super) fn check(c: &RigConfig, ch: &Check) -> Result<(), ConfigError> {
    let bad = |key: &str, message: String| ch.bad(key, message);
    if !safe_stem(&c.rig.name) {
        return bad(
            "rig.name",
            format!(
                "expected a file-name stem of 1 to 64 letters, digits, '-', '_' or '.', starting with a letter or digit (recordings are named after it), found \"{}\"",
                c.rig.name.escape_debug()
            ),
        );
    }
    if c.chain.n_s1 == 0 || c.chain.n_s2 == 0 {
        return bad("chain.n_s1", "expected tooth counts of at least 1".into());
    }
    Ok(())
}

/// A name that is one path component everywhere: recordings are
/// `<rig.name>-<stamp>.mcap` in the data directory.
fn safe_stem(name: &str) -> bool {
    let b = name.as_bytes();
    (1..=64).contains(&b.len())
        && b[0].is_ascii_alphanumeric()
        && b.iter()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, b'-' | b'_' | b'.'))
        && !name.contains("..")
}
