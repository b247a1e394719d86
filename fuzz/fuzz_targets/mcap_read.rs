//! The MCAP reader path: records, chunks, attachments and our JSON channels
//! (events parsed exactly as replay parses them).
#![no_main]
use chainrig::io::mcap::{Item, ReaderOptions, RecordError, RecordingReader};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let opts = ReaderOptions {
        max_chunk_uncompressed_bytes: 1 << 22,
        max_record_bytes: 1 << 22,
        ..ReaderOptions::default()
    };
    for threads in [1, 2] {
        let mut r = RecordingReader::from_reader(std::io::Cursor::new(data), opts.clone());
        let _ = r.read(threads, |item| -> Result<(), RecordError> {
            match item {
                Item::Json { data, .. } => {
                    let _ = serde_json::from_slice::<chainrig::core::events::TimedEvent>(data);
                }
                Item::Attachment { data, .. } => {
                    if let Ok(text) = std::str::from_utf8(data) {
                        let _ = chainrig::config::RigConfig::from_toml_str(text, "attachment");
                    }
                }
                _ => {}
            }
            Ok(())
        });
    }
});
