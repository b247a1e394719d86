//! TOML with errors a user can act on: the file, the key as a dotted path,
//! the line and column when the parser knows them, what was expected, and
//! for a typo the closest known key or variant.

use thiserror::Error;

use crate::config::suggest::closest;

/// A config, DBC or calibration that cannot be used: each names the file,
/// and where it can the key, the line and what was expected.
#[derive(Debug, Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{file}: cannot read: {source}")]
    Read {
        /// The file, as given.
        file: String,
        /// The IO error reading it.
        #[source]
        source: std::io::Error,
    },
    /// The text is not TOML, or a key is unknown or of the wrong type.
    #[error("{file}:{line}:{column}: key `{key}`: {message}")]
    Parse {
        /// The file, as given.
        file: String,
        /// 1-based line (0 when the parser gave no position).
        line: usize,
        /// 1-based column (0 when the parser gave no position).
        column: usize,
        /// The key as a dotted path, or `(top level)`.
        key: String,
        /// The parser's message, with a suggestion for a typo.
        message: String,
    },
    /// A value that parsed but is out of range or inconsistent.
    #[error("{file}: key `{key}`: {message}")]
    Invalid {
        /// The file, as given.
        file: String,
        /// The key as a dotted path.
        key: String,
        /// What was expected, and what was found.
        message: String,
    },
}

/// Line and column (1-based) of a byte offset.
pub fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(text.len());
    let before = &text[..offset];
    let line = before.matches('\n').count() + 1;
    let column = before.rfind('\n').map_or(offset, |nl| offset - nl - 1) + 1;
    (line, column)
}

/// Deserialize TOML with the failing key's dotted path in the error.
pub fn parse_toml<T: serde::de::DeserializeOwned>(
    text: &str,
    file: &str,
) -> Result<T, ConfigError> {
    let de =
        toml::Deserializer::parse(text).map_err(|e| toml_error(text, file, String::new(), &e))?;
    serde_path_to_error::deserialize(de).map_err(|e| {
        let key = e.path().to_string();
        let key = if key == "." { String::new() } else { key };
        toml_error(text, file, key, e.inner())
    })
}

fn toml_error(text: &str, file: &str, key: String, e: &toml::de::Error) -> ConfigError {
    let (line, column) = e.span().map_or((0, 0), |s| line_col(text, s.start));
    ConfigError::Parse {
        file: file.to_string(),
        line,
        column,
        key: if key.is_empty() {
            "(top level)".into()
        } else {
            key
        },
        message: with_suggestion(e.message()),
    }
}

/// serde names the unknown key or variant and lists the known ones; say
/// which known one the typo most likely meant.
fn with_suggestion(message: &str) -> String {
    let quoted = |s: &str| -> Vec<String> {
        s.split('`')
            .skip(1)
            .step_by(2)
            .map(str::to_string)
            .collect()
    };
    let Some(rest) = message
        .strip_prefix("unknown field ")
        .or_else(|| message.strip_prefix("unknown variant "))
    else {
        return message.to_string();
    };
    let names = quoted(rest);
    let Some((wanted, known)) = names.split_first() else {
        return message.to_string();
    };
    match closest(wanted, known) {
        Some(k) => format!("{message}; did you mean `{k}`?"),
        None => message.to_string(),
    }
}
