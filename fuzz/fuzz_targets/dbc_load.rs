//! The DBC loader and decode table: load, bind every signal, decode and
//! encode arbitrary payloads.
#![no_main]
use chainrig::core::dbc::DecodeTable;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let (payload, text) = data.split_at(data.len().min(8));
    let Ok(text) = std::str::from_utf8(text) else { return };
    let Ok(table) = DecodeTable::from_dbc_str(text, "fuzz.dbc") else { return };
    let mut bytes = [0u8; 8];
    bytes[..payload.len()].copy_from_slice(payload);
    for m in text.lines().filter_map(|l| l.strip_prefix("BO_ ")) {
        let Some(name) = m.split_whitespace().nth(1).map(|n| n.trim_end_matches(':')) else { continue };
        for s in text.lines().filter_map(|l| l.trim_start().strip_prefix("SG_ ")) {
            let Some(sig) = s.split_whitespace().next() else { continue };
            if let Ok(r) = table.signal(name, sig) {
                let v = table.decode(r, &bytes);
                let _ = table.decode_raw(r, &bytes);
                let mut out = bytes;
                table.encode(r, v, &mut out);
                let _ = table.slot(table.message_id(r), table.is_extended(r));
            }
        }
    }
});
