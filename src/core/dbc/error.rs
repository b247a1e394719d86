//! What can go wrong between a DBC file and a bound signal, and the
//! messages that say so: the file always, the line and column of a syntax
//! error, the closest name to a typo, why a signal cannot be decoded.

use std::fmt;

use can_dbc::{DbcError, MultiplexIndicator};

/// Long lists of names in an error message hide the useful part.
const MAX_LISTED_NAMES: usize = 40;

/// A CAN identifier as it appears in error messages.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct CanId {
    /// The identifier without flag bits.
    pub id: u32,
    /// An extended (29-bit) identifier; else standard (11-bit).
    pub is_extended: bool,
}

impl fmt::Display for CanId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.is_extended {
            write!(f, "0x{:08X}, extended", self.id)
        } else {
            write!(f, "0x{:X}", self.id)
        }
    }
}

/// Everything that can go wrong between a DBC file and a bound signal.
///
/// Every variant names the DBC file, because a rig config may reference more
/// than one and the operator has to know which one to fix.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DbcLoadError {
    /// The text is not DBC: can-dbc's parser stopped.
    #[error("{file}{}: DBC syntax error: {message}{}", location(*.line, *.column), quoted_line(.text))]
    Syntax {
        /// The DBC file's name.
        file: String,
        /// 1-based line of the error, when the parser gave one.
        line: Option<usize>,
        /// 1-based column of the error, when the parser gave one.
        column: Option<usize>,
        /// The parser's message.
        message: String,
        /// The offending line of the file, as the parser saw it.
        text: String,
    },
    /// can-dbc read the file but refused it, or the table cannot hold it.
    #[error("{file}: invalid DBC: {message}")]
    Invalid {
        /// The DBC file's name.
        file: String,
        /// What is wrong.
        message: String,
    },
    /// Two messages share one CAN id.
    #[error("{file}: messages {first} and {second} both use CAN id {id}")]
    DuplicateId {
        /// The DBC file's name.
        file: String,
        /// The shared id.
        id: CanId,
        /// The message defined first.
        first: String,
        /// The message defined second.
        second: String,
    },
    /// Two messages share one name.
    #[error("{file}: two messages are named {message} ({first} and {second})")]
    DuplicateMessageName {
        /// The DBC file's name.
        file: String,
        /// The shared name.
        message: String,
        /// The first message's id.
        first: CanId,
        /// The second message's id.
        second: CanId,
    },
    /// A message defines one signal name twice.
    #[error("{file}: message {message} ({id}) defines signal {signal} twice")]
    DuplicateSignal {
        /// The DBC file's name.
        file: String,
        /// The message's name.
        message: String,
        /// The message's id.
        id: CanId,
        /// The repeated signal name.
        signal: String,
    },
    /// A standard id that does not fit in 11 bits (an extended id lacks bit 31).
    #[error(
        "{file}: message {message}: standard CAN id 0x{id:X} does not fit in 11 bits \
         (an extended id is written with bit 31 set, i.e. id + 2147483648)"
    )]
    StandardIdTooLarge {
        /// The DBC file's name.
        file: String,
        /// The message's name.
        message: String,
        /// The id as written in the DBC.
        id: u32,
    },
    /// A bound `Message.Signal` names no message of the DBC.
    #[error("{file}: no message named \"{message}\".{} Messages: {}", did_you_mean(.suggestion), name_list(.available))]
    UnknownMessage {
        /// The DBC file's name.
        file: String,
        /// The message name asked for.
        message: String,
        /// The closest message name, for a typo.
        suggestion: Option<String>,
        /// Every message name of the DBC, in file order.
        available: Box<[String]>,
    },
    /// A bound `Message.Signal` names no signal of its message.
    #[error("{file}: message {message} ({id}) has no signal \"{signal}\".{} Signals: {}", did_you_mean(.suggestion), name_list(.available))]
    UnknownSignal {
        /// The DBC file's name.
        file: String,
        /// The message's name.
        message: String,
        /// The message's id.
        id: CanId,
        /// The signal name asked for.
        signal: String,
        /// The closest signal name of the message, for a typo.
        suggestion: Option<String>,
        /// Every signal name of the message.
        available: Box<[String]>,
    },
    /// `culprit` is the signal that makes the message multiplexed; it differs
    /// from `signal` when a plain signal of a multiplexed message was asked for.
    #[error("{file}: message {message} ({id}): {}; the message uses extended multiplexing (SG_MUL_VAL_, a second switch, or a switch that is itself multiplexed), which chainrig does not decode: only simple multiplexing (one M switch, m<k> signals)", mux_reason(.signal, .culprit, .indicator))]
    Multiplexed {
        /// The DBC file's name.
        file: String,
        /// The message's name.
        message: String,
        /// The message's id.
        id: CanId,
        /// The signal asked for.
        signal: String,
        /// The signal whose multiplexing chainrig cannot decode.
        culprit: String,
        /// `culprit`'s multiplexing indicator as the DBC gives it.
        indicator: MultiplexIndicator,
    },
    /// The signal cannot be decoded (its layout, size or multiplexor switch).
    #[error("{file}: message {message} ({id}): signal {signal}: {reason}")]
    SignalUnusable {
        /// The DBC file's name.
        file: String,
        /// The message's name.
        message: String,
        /// The message's id.
        id: CanId,
        /// The signal's name.
        signal: String,
        /// Why it cannot be decoded.
        reason: String,
    },
}

fn location(line: Option<usize>, column: Option<usize>) -> String {
    match (line, column) {
        (Some(l), Some(c)) => format!(":{l}:{c}"),
        (Some(l), None) => format!(":{l}"),
        _ => String::new(),
    }
}

fn quoted_line(text: &str) -> String {
    if text.trim().is_empty() {
        String::new()
    } else {
        format!(" in `{}`", text.trim_end())
    }
}

fn did_you_mean(suggestion: &Option<String>) -> String {
    match suggestion {
        Some(s) => format!(" Did you mean \"{s}\"?"),
        None => String::new(),
    }
}

fn name_list(names: &[String]) -> String {
    if names.is_empty() {
        return "(none)".to_string();
    }
    let mut out = names
        .iter()
        .take(MAX_LISTED_NAMES)
        .map(String::as_str)
        .collect::<Vec<_>>()
        .join(", ");
    if names.len() > MAX_LISTED_NAMES {
        out.push_str(&format!(" … and {} more", names.len() - MAX_LISTED_NAMES));
    }
    out
}

fn mux_reason(signal: &str, culprit: &str, indicator: &MultiplexIndicator) -> String {
    let what = if *indicator == MultiplexIndicator::Multiplexor {
        "the multiplexor switch"
    } else {
        "multiplexed"
    };
    let indicator = indicator_text(*indicator).unwrap_or_default();
    if signal == culprit {
        format!("signal {signal} is {what} ({indicator})")
    } else {
        format!(
            "signal {signal} shares the message with signal {culprit}, which is {what} ({indicator})"
        )
    }
}

pub(super) fn parse_error(error: DbcError, file: &str) -> DbcLoadError {
    match error {
        DbcError::Pest(pest) => {
            // can-dbc does not re-export pest's `LineColLocation`, so it
            // cannot be matched without depending on pest ourselves. The
            // rendered error starts with ` --> line:col`; should that format
            // ever change, only the position is lost, not the error.
            let (line, column) = rendered_position(&pest.to_string())
                .map_or((None, None), |(l, c)| (Some(l), Some(c)));
            let mut message = pest.variant.message().into_owned();
            // At the top level pest lists every statement rule; that list
            // helps nobody find a missing colon.
            if message.starts_with("expected EOI") {
                message = "not a valid DBC statement (check the keyword, colons, \
                           quotes and numbers on this line)"
                    .to_string();
            }
            let text = pest.line().to_string();
            // Inside a message, a signal that fails ends the message's list
            // of signals, and pest reports where it last backtracked to,
            // not where the line breaks: the line alone, parsed as a
            // signal, says where.
            let (column, message) = match signal_line_error(&text) {
                Some((c, m)) if line.is_some() => (Some(c), m),
                _ => (column, message),
            };
            DbcLoadError::Syntax {
                file: file.to_string(),
                line,
                column,
                message,
                text,
            }
        }
        other => DbcLoadError::Invalid {
            file: file.to_string(),
            message: other.to_string(),
        },
    }
}

/// Where an `SG_` line fails to parse as a signal, and what was expected
/// there: (1-based column, message). pest's plain error names only rules,
/// and the last rule that failed here is the byte order tried before a
/// literal such as `)` went missing; with its error detail on, it tracks
/// the tokens too, at the furthest position reached.
fn signal_line_error(line: &str) -> Option<(usize, String)> {
    use can_dbc_pest::{DbcParser, Parser, Rule};
    if !line.trim_start().starts_with("SG_") {
        return None;
    }
    let text = format!("\n{line}");
    pest::set_error_detail(true);
    let result = DbcParser::parse(Rule::signal, &text);
    pest::set_error_detail(false);
    let attempts = result.err()?.parse_attempts()?;
    let at = attempts.max_position.clamp(1, text.len());
    let column = text.get(1..at)?.chars().count() + 1;
    let mut tokens: Vec<String> = attempts
        .expected_tokens()
        .iter()
        .map(|t| t.to_string())
        // Spaces and comments may come anywhere: naming them helps nobody.
        .filter(|t| !t.trim().is_empty() && t != "//")
        .map(|t| format!("`{t}`"))
        .collect();
    tokens.sort();
    tokens.dedup();
    let rules: Vec<String> = attempts
        .call_stacks()
        .iter()
        .filter_map(|c| c.deepest.get_rule().map(|r| format!("{r:?}")))
        .collect();
    let expected = if tokens.is_empty() {
        rules.join(" or ")
    } else {
        tokens.join(" or ")
    };
    (!expected.is_empty()).then(|| (column, format!("expected {expected}")))
}

/// (line, column) of a rendered pest error, which starts with
/// ` --> line:col`; should that format ever change, only the position is
/// lost, not the error.
fn rendered_position(rendered: &str) -> Option<(usize, usize)> {
    rendered
        .lines()
        .find_map(|l| l.trim_start().strip_prefix("--> "))
        .and_then(|pos| {
            let (rest, col) = pos.rsplit_once(':')?;
            let line = rest.rsplit(':').next()?;
            Some((line.trim().parse().ok()?, col.trim().parse().ok()?))
        })
}

fn indicator_text(indicator: MultiplexIndicator) -> Option<String> {
    match indicator {
        MultiplexIndicator::Plain => None,
        MultiplexIndicator::Multiplexor => Some("M".to_string()),
        MultiplexIndicator::MultiplexedSignal(n) => Some(format!("m{n}")),
        MultiplexIndicator::MultiplexorAndMultiplexedSignal(n) => Some(format!("m{n}M")),
    }
}
