//! The candump-log importer's line parser, and writing back what it accepts.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    for (i, line) in text.lines().enumerate() {
        if let Ok(Some(l)) = chainrig::io::candump::parse_line(line, "fuzz.log", i + 1) {
            let mut s = String::new();
            chainrig::io::candump::write_line(&mut s, l.iface, &l.frame);
            let back = chainrig::io::candump::parse_line(s.trim_end(), "fuzz.log", 1).unwrap().unwrap();
            assert_eq!(back.frame.id, l.frame.id);
            assert_eq!(back.frame.data, l.frame.data);
        }
    }
});
