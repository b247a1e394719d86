//! Messages into the open chunk: CAN frames on `/can/<iface>/<rx|tx>` and
//! JSON documents on their topics, each channel and schema record written
//! before the first message that uses it. Apart because this is the
//! per-message path.

use std::io::Write;

use mcap::records::op;

use super::encode::{channel_record_len, put_map, put_record, put_str, schema_record_len};
use super::state::{ChannelSlot, IfaceChannels, JsonChannel, RecordingWriter};
use crate::core::frame::{Direction, Frame};
use crate::io::cdr::{self, FRAME_SCHEMA_NAME, FRAME_SCHEMA_TEXT};
use crate::io::mcap::RecordError;
use crate::io::mcap::layout::*;

impl<W: Write> RecordingWriter<W> {
    /// Records one frame on `/can/<iface>/<rx|tx>`, with log_time, publish_time
    /// and header.stamp all equal to `frame.timestamp_ns`.
    pub fn write_frame(
        &mut self,
        iface: &str,
        dir: Direction,
        frame: &Frame,
    ) -> Result<(), RecordError> {
        if frame.dlc > 8 {
            return Err(RecordError::InvalidFrame {
                path: self.path.clone(),
                id: frame.id,
                dlc: frame.dlc,
            });
        }
        let t = frame.timestamp_ns;
        let data_len = cdr::encoded_len(iface.len());

        // A linear scan over a handful of names beats hashing every frame.
        let idx = match self.ifaces.iter().position(|c| c.name == iface) {
            Some(i) => i,
            None => {
                self.ifaces.push(IfaceChannels {
                    name: iface.to_owned(),
                    by_dir: [None, None],
                });
                self.ifaces.len() - 1
            }
        };
        let d = dir as usize;
        let new_defs = match (self.ifaces[idx].by_dir[d], self.frame_schema) {
            (Some(_), _) => 0,
            (None, schema) => {
                let topic_len = "/can//rx".len() + iface.len();
                let channel = channel_record_len(topic_len, FRAME_MESSAGE_ENCODING);
                let schema_len = if schema.is_some() {
                    0
                } else {
                    schema_record_len(
                        FRAME_SCHEMA_NAME,
                        FRAME_SCHEMA_ENCODING,
                        FRAME_SCHEMA_TEXT.as_bytes(),
                    )
                };
                channel + schema_len
            }
        };
        self.before_message(t, data_len, new_defs)?;
        let slot = match self.ifaces[idx].by_dir[d] {
            Some(slot) => slot,
            None => {
                let slot = self.add_frame_channel(iface, dir);
                self.ifaces[idx].by_dir[d] = Some(slot);
                slot
            }
        };
        let start = self.message_header(slot, t, data_len);
        cdr::encode_frame(frame, iface, &mut self.chunk.records);
        debug_assert_eq!(
            self.chunk.records.len() - start,
            RECORD_PREFIX as usize + MESSAGE_HEADER_LEN + data_len
        );
        if let Some(s) = &mut self.ifaces[idx].by_dir[d] {
            s.sequence = s.sequence.wrapping_add(1);
        }
        self.stats.frames += 1;
        Ok(())
    }

    /// Appends a message record's prefix and header to the open chunk and
    /// counts the message; the caller appends its `data_len` bytes of data.
    /// Returns where the record starts.
    fn message_header(&mut self, slot: ChannelSlot, t: u64, data_len: usize) -> usize {
        let rec = &mut self.chunk.records;
        let start = rec.len();
        let mut head = [0u8; RECORD_PREFIX as usize + MESSAGE_HEADER_LEN];
        head[0] = op::MESSAGE;
        head[1..9].copy_from_slice(&((MESSAGE_HEADER_LEN + data_len) as u64).to_le_bytes());
        head[9..11].copy_from_slice(&slot.id.to_le_bytes());
        head[11..15].copy_from_slice(&slot.sequence.to_le_bytes());
        head[15..23].copy_from_slice(&t.to_le_bytes());
        head[23..31].copy_from_slice(&t.to_le_bytes());
        rec.extend_from_slice(&head);
        let id = usize::from(slot.id);
        if self.opts.emit_message_indexes {
            if self.chunk.index.len() <= id {
                self.chunk.index.resize_with(id + 1, Vec::new);
            }
            self.chunk.index[id].push((t, start as u64));
        }
        self.channel_counts[id] += 1;
        let s = &mut self.stats;
        if s.frames + s.json_messages == 0 {
            s.message_start_ns = t;
            s.message_end_ns = t;
        } else {
            s.message_start_ns = s.message_start_ns.min(t);
            s.message_end_ns = s.message_end_ns.max(t);
        }
        start
    }

    fn add_frame_channel(&mut self, iface: &str, dir: Direction) -> ChannelSlot {
        let schema = match self.frame_schema {
            Some(id) => id,
            None => {
                let id = self.add_schema(
                    FRAME_SCHEMA_NAME,
                    FRAME_SCHEMA_ENCODING,
                    FRAME_SCHEMA_TEXT.as_bytes(),
                );
                self.frame_schema = Some(id);
                id
            }
        };
        let topic = format!("/can/{iface}/{}", dir.as_str());
        let id = self.add_channel(schema, &topic, FRAME_MESSAGE_ENCODING);
        ChannelSlot { id, sequence: 0 }
    }

    /// Writes a schema record into the open chunk and keeps it for the summary.
    fn add_schema(&mut self, name: &str, encoding: &str, data: &[u8]) -> u16 {
        let id = self.next_schema_id;
        self.next_schema_id += 1;
        let at = self.schemas.len();
        put_record(&mut self.schemas, op::SCHEMA, |b| {
            b.extend_from_slice(&id.to_le_bytes());
            put_str(b, name);
            put_str(b, encoding);
            b.extend_from_slice(&(data.len() as u32).to_le_bytes());
            b.extend_from_slice(data);
        });
        self.chunk.records.extend_from_slice(&self.schemas[at..]);
        id
    }

    /// Writes a channel record (no metadata) into the open chunk and keeps
    /// it for the summary.
    fn add_channel(&mut self, schema: u16, topic: &str, encoding: &str) -> u16 {
        let id = self.next_channel_id;
        self.next_channel_id += 1;
        let at = self.channels.len();
        put_record(&mut self.channels, op::CHANNEL, |b| {
            b.extend_from_slice(&id.to_le_bytes());
            b.extend_from_slice(&schema.to_le_bytes());
            put_str(b, topic);
            put_str(b, encoding);
            put_map(b, |_| {});
        });
        self.chunk.records.extend_from_slice(&self.channels[at..]);
        if self.channel_counts.len() <= usize::from(id) {
            self.channel_counts.resize(usize::from(id) + 1, 0);
        }
        id
    }

    /// Registers a JSON topic and its JSON Schema. `/rig/events`,
    /// `/rig/results` and `/rig/signals` register themselves with the
    /// schemas in this module on first use unless registered here first.
    pub fn register_json_topic(
        &mut self,
        topic: &str,
        schema_name: &str,
        schema_json: &str,
    ) -> Result<(), RecordError> {
        if self.json.iter().any(|c| c.topic == topic) {
            return Err(RecordError::DuplicateTopic {
                path: self.path.clone(),
                topic: topic.to_owned(),
            });
        }
        // A broken schema makes Foxglove refuse the whole channel; catch it
        // here rather than in someone's viewer.
        if let Err(source) = serde_json::from_str::<serde_json::Value>(schema_json) {
            return Err(RecordError::InvalidSchema {
                path: self.path.clone(),
                topic: topic.to_owned(),
                schema_name: schema_name.to_owned(),
                source,
            });
        }
        self.sink_mut()?;
        let schema = self.add_schema(schema_name, JSON_SCHEMA_ENCODING, schema_json.as_bytes());
        let id = self.add_channel(schema, topic, JSON_MESSAGE_ENCODING);
        self.json.push(JsonChannel {
            topic: topic.to_owned(),
            slot: ChannelSlot { id, sequence: 0 },
        });
        Ok(())
    }

    /// Records one JSON document (not validated: that is the caller's job).
    pub fn write_json(
        &mut self,
        topic: &str,
        log_time_ns: u64,
        json: &[u8],
    ) -> Result<(), RecordError> {
        let idx = match self.json.iter().position(|c| c.topic == topic) {
            Some(i) => {
                self.before_message(log_time_ns, json.len(), 0)?;
                i
            }
            None => {
                let Some(known) = json_topic(topic) else {
                    return Err(RecordError::UnregisteredTopic {
                        path: self.path.clone(),
                        topic: topic.to_owned(),
                    });
                };
                let (name, schema) = (known.schema_name, known.schema.as_str());
                let defs = schema_record_len(name, JSON_SCHEMA_ENCODING, schema.as_bytes())
                    + channel_record_len(topic.len(), JSON_MESSAGE_ENCODING);
                // Close first if need be, so the definitions travel with the message.
                self.before_message(log_time_ns, json.len(), defs)?;
                self.register_json_topic(topic, name, schema)?;
                self.json.len() - 1
            }
        };
        let slot = self.json[idx].slot;
        self.message_header(slot, log_time_ns, json.len());
        self.chunk.records.extend_from_slice(json);
        self.json[idx].slot.sequence = slot.sequence.wrapping_add(1);
        self.stats.json_messages += 1;
        Ok(())
    }
}
