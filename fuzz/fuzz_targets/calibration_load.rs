//! The bearing-calibration loader, and using what it accepts.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    if let Ok(c) = chainrig::config::BearingCalibration::from_toml_str(text, "fuzz.toml") {
        for w in [0.0, 1.0, 10.0, 30.0] {
            let _ = c.input.torque_nm(w) + c.input.u_torque_nm(w);
            let _ = c.output.torque_nm(w) + c.output.u_torque_nm(w);
        }
    }
});
