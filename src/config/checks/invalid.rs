//! How a check says what is wrong: the file, the key and what was expected.

use crate::config::parse::ConfigError;

/// The file being checked, for every error's message.
pub(super) struct Check<'a> {
    pub(super) file: &'a str,
}

impl Check<'_> {
    pub(super) fn bad(&self, key: &str, message: String) -> Result<(), ConfigError> {
        Err(ConfigError::Invalid {
            file: self.file.into(),
            key: key.into(),
            message,
        })
    }

    pub(super) fn positive(&self, key: &str, v: f64) -> Result<(), ConfigError> {
        if v.is_finite() && v > 0.0 {
            Ok(())
        } else {
            self.bad(key, format!("expected a positive number, found {v}"))
        }
    }
}
