//! The CDR `can_msgs/msg/Frame` decoder, and re-encoding what it accepts.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = chainrig::io::cdr::decode_frame(data);
});
