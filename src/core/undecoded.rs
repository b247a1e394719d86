//! Frames `chainrig decode` read but could not turn into any row, counted
//! so that the command can say which and how many: ids the DBC does not
//! define, and multiplexer values none of a message's signals carry.

use std::collections::BTreeMap;
use std::fmt;

use crate::core::dbc::CanId;

/// Distinct keys kept per kind; past them frames are only counted, so a
/// bus of random ids cannot grow the table without bound.
const MAX_KEYS: usize = 4096;
/// Keys a warning names, most frames first.
const NAMED: usize = 10;

/// The frames no signal was decoded from, by cause.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct UndecodedFrames {
    /// Frames by id the DBC has no message for.
    pub unknown_ids: BTreeMap<CanId, u64>,
    /// Frames of ids past [`MAX_KEYS`] distinct ones.
    pub unknown_ids_other: u64,
    /// Frames by (message, switch signal, switch value) that no `m<k>`
    /// signal of the message carries.
    pub unknown_mux: BTreeMap<(String, String, u64), u64>,
    /// Frames of mux keys past [`MAX_KEYS`] distinct ones.
    pub unknown_mux_other: u64,
}

impl UndecodedFrames {
    /// One frame of an id the DBC does not define.
    pub fn unknown_id(&mut self, id: CanId) {
        let n = self.unknown_ids.len();
        match self.unknown_ids.get_mut(&id) {
            Some(c) => *c += 1,
            None if n < MAX_KEYS => {
                self.unknown_ids.insert(id, 1);
            }
            None => self.unknown_ids_other += 1,
        }
    }

    /// One frame whose switch reads `value`, which no signal has.
    pub fn unknown_mux(&mut self, message: &str, switch: &str, value: u64) {
        let n = self.unknown_mux.len();
        let key = (message.to_string(), switch.to_string(), value);
        match self.unknown_mux.get_mut(&key) {
            Some(c) => *c += 1,
            None if n < MAX_KEYS => {
                self.unknown_mux.insert(key, 1);
            }
            None => self.unknown_mux_other += 1,
        }
    }

    /// The warnings to print: one line per cause that occurred.
    pub fn warnings(&self, dbc: &str) -> Vec<String> {
        let mut out = Vec::new();
        if !self.unknown_ids.is_empty() {
            out.push(UnknownIds { frames: self, dbc }.to_string());
        }
        if !self.unknown_mux.is_empty() {
            out.push(UnknownMux(self).to_string());
        }
        out
    }
}

/// The most frequent entries first, then by key.
fn ranked<K: Clone + Ord>(m: &BTreeMap<K, u64>) -> Vec<(K, u64)> {
    let mut v: Vec<(K, u64)> = m.iter().map(|(k, n)| (k.clone(), *n)).collect();
    v.sort_by(|a, b| b.1.cmp(&a.1).then_with(|| a.0.cmp(&b.0)));
    v
}

fn rest(shown: usize, total_keys: usize, other: u64) -> String {
    let more = total_keys.saturating_sub(shown);
    match (more, other) {
        (0, 0) => String::new(),
        (m, 0) => format!(" and {m} more"),
        (m, o) => format!(" and {m} more, and {o} frame(s) of ids not tallied"),
    }
}

struct UnknownIds<'a> {
    frames: &'a UndecodedFrames,
    dbc: &'a str,
}

impl fmt::Display for UnknownIds<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let all = ranked(&self.frames.unknown_ids);
        let total: u64 = all.iter().map(|(_, n)| n).sum::<u64>() + self.frames.unknown_ids_other;
        let named: Vec<String> = all
            .iter()
            .take(NAMED)
            .map(|(id, n)| format!("{id} ({n})"))
            .collect();
        write!(
            f,
            "{total} frame(s) of {} id(s) that {} does not define were not decoded: {}{}",
            all.len(),
            self.dbc,
            named.join(", "),
            rest(named.len(), all.len(), self.frames.unknown_ids_other)
        )
    }
}

struct UnknownMux<'a>(&'a UndecodedFrames);

impl fmt::Display for UnknownMux<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let all = ranked(&self.0.unknown_mux);
        let total: u64 = all.iter().map(|(_, n)| n).sum::<u64>() + self.0.unknown_mux_other;
        let named: Vec<String> = all
            .iter()
            .take(NAMED)
            .map(|((m, s, v), n)| format!("{m}.{s} = {v} ({n})"))
            .collect();
        write!(
            f,
            "{total} frame(s) carry a multiplexer value no signal of their message has; their \
             multiplexed signals were not decoded: {}{}",
            named.join(", "),
            rest(named.len(), all.len(), self.0.unknown_mux_other)
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_per_id_and_value_most_frequent_first() {
        let mut u = UndecodedFrames::default();
        let std = |id| CanId {
            id,
            is_extended: false,
        };
        for _ in 0..3 {
            u.unknown_id(std(0x555));
        }
        u.unknown_id(std(0x7));
        u.unknown_id(CanId {
            id: 0x1234_5678,
            is_extended: true,
        });
        u.unknown_mux("Msg", "Mux", 9);
        u.unknown_mux("Msg", "Mux", 9);
        let w = u.warnings("bus.dbc");
        assert_eq!(
            w,
            [
                "5 frame(s) of 3 id(s) that bus.dbc does not define were not decoded: \
                 0x555 (3), 0x7 (1), 0x12345678, extended (1)",
                "2 frame(s) carry a multiplexer value no signal of their message has; their \
                 multiplexed signals were not decoded: Msg.Mux = 9 (2)"
            ]
        );
    }

    #[test]
    fn distinct_keys_are_bounded() {
        let mut u = UndecodedFrames::default();
        for id in 0..(MAX_KEYS as u32 + 20) {
            u.unknown_id(CanId {
                id,
                is_extended: true,
            });
        }
        assert_eq!(u.unknown_ids.len(), MAX_KEYS);
        assert_eq!(u.unknown_ids_other, 20);
        let w = u.warnings("x.dbc");
        assert!(
            w[0].starts_with(&format!("{} frame(s) of {MAX_KEYS} id(s)", MAX_KEYS + 20)),
            "{}",
            w[0]
        );
        assert!(
            w[0].ends_with("and 4086 more, and 20 frame(s) of ids not tallied"),
            "{}",
            w[0]
        );
    }
}
