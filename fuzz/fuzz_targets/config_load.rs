//! The rig-config loader, including its error formatting.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        if let Err(e) = chainrig::config::RigConfig::from_toml_str(text, "fuzz.toml") {
            let _ = e.to_string();
        }
    }
});
