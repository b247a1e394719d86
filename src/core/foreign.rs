//! Another tool's run events read as ours, through the rig config's
//! `[events]` mapping; and what a channel of events looked like when
//! chainrig could not read it, for the replay's explanation.

use crate::config::EventsMapping;
use crate::core::events::{Condition, RigEvent};

/// Why an event message was not read, and what it held instead.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct UnreadEvents {
    /// Messages on the channel that did not read as a run event.
    pub count: u64,
    /// The fields a run event must have, as chainrig reads them.
    pub expected: Vec<String>,
    /// The top-level fields of the first unread message, in its order.
    pub found: Vec<String>,
}

impl UnreadEvents {
    pub(crate) fn note(&mut self, expected: Vec<String>, json: &[u8]) {
        if self.count == 0 {
            self.expected = expected;
            self.found = top_level_fields(json);
        }
        self.count += 1;
    }
}

/// The fields of a JSON object in document order (not sorted: the user
/// recognises their own message best as it was written).
fn top_level_fields(json: &[u8]) -> Vec<String> {
    match serde_json::from_slice::<serde_json::Value>(json) {
        Ok(serde_json::Value::Object(m)) => {
            // serde_json's map is sorted; find each key's position in the text.
            let text = String::from_utf8_lossy(json);
            let mut keys: Vec<(usize, String)> = m
                .keys()
                .map(|k| {
                    let at = text.find(&format!("\"{k}\"")).unwrap_or(usize::MAX);
                    (at, k.clone())
                })
                .collect();
            keys.sort();
            keys.into_iter().map(|(_, k)| k).collect()
        }
        Ok(other) => vec![format!("(not an object: {})", kind_of(&other))],
        Err(e) => vec![format!("(not JSON: {e})")],
    }
}

fn kind_of(v: &serde_json::Value) -> &'static str {
    match v {
        serde_json::Value::Null => "null",
        serde_json::Value::Bool(_) => "a boolean",
        serde_json::Value::Number(_) => "a number",
        serde_json::Value::String(_) => "a string",
        serde_json::Value::Array(_) => "an array",
        serde_json::Value::Object(_) => "an object",
    }
}

/// chainrig's own run events, as the explanation names them.
pub fn own_shape() -> Vec<String> {
    [
        "type (\"run_start\", \"run_end\", …)",
        "t_ns",
        "condition {index, speed_rpm, torque_nm}",
        "repeat",
    ]
    .map(String::from)
    .to_vec()
}

/// A message that lacks the mapped fields.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NotMapped;

/// `[events]` applied to one message at a time.
#[derive(Debug, Clone)]
pub struct EventMapper {
    map: EventsMapping,
    /// The run in progress, so its end event can name it.
    open: Option<(Condition, u32)>,
    /// Repeats counted per condition when the events carry none.
    repeats: Vec<(u32, u32)>,
    seen: MappedSeen,
}

/// What the mapped topic held, for the error when the mapping matched none
/// of it or put its runs outside the recording.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MappedSeen {
    /// The first values of `kind_field` met, with their counts (a few: the
    /// message names them).
    pub kinds: Vec<(String, u64)>,
    /// Messages whose kind did not fit in `kinds`.
    pub other_kinds: u64,
    /// The first run start's `time_field` value as written, before
    /// `time_unit` scales it.
    pub first_start_raw: Option<f64>,
    /// Earliest and latest mapped run event times, ns.
    pub span_ns: Option<(u64, u64)>,
}

/// Kinds a [`MappedSeen`] names before it only counts.
const KINDS_KEPT: usize = 8;

impl EventMapper {
    /// A mapper for the config's `[events]` mapping, with no run open.
    pub fn new(map: &EventsMapping) -> EventMapper {
        EventMapper {
            map: map.clone(),
            open: None,
            repeats: Vec::new(),
            seen: MappedSeen::default(),
        }
    }

    /// The mapping in force.
    pub fn mapping(&self) -> &EventsMapping {
        &self.map
    }

    /// What the messages held so far.
    pub fn seen(&self) -> &MappedSeen {
        &self.seen
    }

    fn note_kind(&mut self, kind: &str) {
        let k = &mut self.seen.kinds;
        if let Some(e) = k.iter_mut().find(|(n, _)| n == kind) {
            e.1 += 1;
        } else if k.len() < KINDS_KEPT {
            k.push((kind.to_string(), 1));
        } else {
            self.seen.other_kinds += 1;
        }
    }

    fn note_time(&mut self, t_ns: u64) {
        let span = self.seen.span_ns.get_or_insert((t_ns, t_ns));
        span.0 = span.0.min(t_ns);
        span.1 = span.1.max(t_ns);
    }

    /// The JSON topic the mapped events are on.
    pub fn topic(&self) -> &str {
        &self.map.topic
    }

    /// The fields a start event must carry under this mapping.
    pub fn expected(&self) -> Vec<String> {
        let m = &self.map;
        let mut v = vec![format!(
            "{} (\"{}\" / \"{}\")",
            m.kind_field, m.start, m.end
        )];
        v.extend(m.time_field.iter().cloned());
        v.push(m.condition_field.clone());
        v.extend(m.repeat_field.iter().cloned());
        v.push(m.speed_rpm_field.clone());
        v.push(m.torque_nm_field.clone());
        v
    }

    /// One message: `Ok(None)` for kinds that are not run boundaries,
    /// `Err(NotMapped)` when it does not have the mapped fields.
    pub fn map(
        &mut self,
        log_time_ns: u64,
        json: &[u8],
    ) -> Result<Option<(u64, RigEvent)>, NotMapped> {
        let v: serde_json::Value = serde_json::from_slice(json).map_err(|_| NotMapped)?;
        let kind = v
            .get(&self.map.kind_field)
            .and_then(|k| k.as_str())
            .ok_or(NotMapped)?;
        self.note_kind(kind);
        let m = &self.map;
        let mut raw = None;
        let t_ns = match &m.time_field {
            None => log_time_ns,
            Some(f) => {
                let t = v.get(f).ok_or(NotMapped)?;
                raw = t.as_f64();
                // Integers exactly (a float loses nanoseconds past 2^53).
                match t.as_u64() {
                    Some(i) if m.time_unit == crate::config::TimeUnit::Ns => i,
                    _ => {
                        let x = t.as_f64().ok_or(NotMapped)? * m.time_unit.ns_per_unit();
                        if !(x.is_finite() && x >= 0.0) {
                            return Err(NotMapped);
                        }
                        // Beyond u64 (a unit too large): the latest time
                        // there is, which the range check then reports.
                        x.round() as u64
                    }
                }
            }
        };
        let m = &self.map;
        if kind == m.start {
            let index = v
                .get(&m.condition_field)
                .and_then(|c| c.as_u64())
                .and_then(|c| u32::try_from(c).ok())
                .ok_or(NotMapped)?;
            let num = |f: &str| v.get(f).and_then(|x| x.as_f64()).ok_or(NotMapped);
            let speed_rpm = num(&m.speed_rpm_field)?;
            let torque_nm = num(&m.torque_nm_field)?;
            let repeat = match &m.repeat_field {
                Some(f) => v
                    .get(f)
                    .and_then(|r| r.as_u64())
                    .and_then(|r| u32::try_from(r).ok())
                    .ok_or(NotMapped)?,
                None => match self.repeats.iter_mut().find(|(c, _)| *c == index) {
                    Some(e) => {
                        e.1 += 1;
                        e.1
                    }
                    None => {
                        self.repeats.push((index, 0));
                        0
                    }
                },
            };
            let condition = Condition {
                index,
                speed_rpm,
                torque_nm,
                offset_deg: None,
            };
            self.open = Some((condition, repeat));
            if self.seen.first_start_raw.is_none() {
                self.seen.first_start_raw = raw;
            }
            self.note_time(t_ns);
            return Ok(Some((t_ns, RigEvent::RunStart { condition, repeat })));
        }
        let is_end = kind == m.end;
        let is_abort = m.abort.as_deref() == Some(kind);
        if !(is_end || is_abort) {
            return Ok(None);
        }
        // An end without its start ends nothing; the pipeline ignores it too.
        let Some((condition, repeat)) = self.open.take() else {
            return Ok(None);
        };
        self.note_time(t_ns);
        Ok(Some((
            t_ns,
            if is_end {
                RigEvent::RunEnd { condition, repeat }
            } else {
                RigEvent::RunAbort {
                    condition,
                    repeat,
                    reason: kind.to_string(),
                }
            },
        )))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mapping() -> EventsMapping {
        EventsMapping {
            topic: "/rig/events".into(),
            kind_field: "event".into(),
            start: "run_start".into(),
            end: "run_end".into(),
            abort: None,
            time_field: Some("t_ns".into()),
            time_unit: crate::config::TimeUnit::Ns,
            condition_field: "condition".into(),
            repeat_field: Some("repeat".into()),
            speed_rpm_field: "speed_rpm".into(),
            torque_nm_field: "torque_nm".into(),
            torque_shaft: crate::config::TorqueShaft::Output,
        }
    }

    #[test]
    fn the_issues_shape_maps_to_run_start_and_end() {
        let mut m = EventMapper::new(&mapping());
        let start = br#"{"event": "run_start", "t_ns": 1700000000123456789, "run": 0, "condition": 55, "repeat": 2, "speed_rpm": 62.2, "torque_nm": 7.2}"#;
        let (t, e) = m.map(5, start).unwrap().unwrap();
        let c = Condition {
            index: 55,
            speed_rpm: 62.2,
            torque_nm: 7.2,
            offset_deg: None,
        };
        assert_eq!(t, 1_700_000_000_123_456_789);
        assert_eq!(
            e,
            RigEvent::RunStart {
                condition: c,
                repeat: 2
            }
        );
        let end = br#"{"event": "run_end", "t_ns": 1700000020000000000, "run": 0}"#;
        assert_eq!(
            m.map(6, end).unwrap(),
            Some((
                1_700_000_020_000_000_000,
                RigEvent::RunEnd {
                    condition: c,
                    repeat: 2
                }
            ))
        );
        assert_eq!(m.map(7, br#"{"event": "heartbeat", "t_ns": 1}"#), Ok(None));
        // A start without its set point is not read.
        assert_eq!(
            m.map(
                8,
                br#"{"event": "run_start", "t_ns": 1, "condition": 1, "repeat": 0}"#
            ),
            Err(NotMapped)
        );
    }

    #[test]
    fn times_in_seconds_and_log_time() {
        let mut map = mapping();
        map.time_unit = crate::config::TimeUnit::S;
        map.repeat_field = None;
        let mut m = EventMapper::new(&map);
        let s = br#"{"event": "run_start", "t_ns": 12.5, "condition": 3, "speed_rpm": 1, "torque_nm": 2}"#;
        let (t, e) = m.map(0, s).unwrap().unwrap();
        assert_eq!(t, 12_500_000_000);
        assert!(matches!(e, RigEvent::RunStart { repeat: 0, .. }));
        let (_, e) = m.map(0, s).unwrap().unwrap();
        assert!(matches!(e, RigEvent::RunStart { repeat: 1, .. }));
        map.time_field = None;
        let mut m = EventMapper::new(&map);
        assert_eq!(m.map(42, s).unwrap().unwrap().0, 42);
    }

    #[test]
    fn unread_fields_in_document_order() {
        let mut u = UnreadEvents::default();
        u.note(
            own_shape(),
            br#"{"event": "run_start", "t_ns": 1, "condition": 5}"#,
        );
        u.note(own_shape(), b"not json");
        assert_eq!(u.count, 2);
        assert_eq!(u.found, ["event", "t_ns", "condition"]);
    }
}
