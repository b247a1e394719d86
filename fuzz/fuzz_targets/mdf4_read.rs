//! The MDF 4 reader: the block tree, every data group's blocks (DT, DZ,
//! DL, HL) and records, the attachments.
#![no_main]
use chainrig::io::mdf4::{Mdf4Error, Mdf4Reader};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(mut r) = Mdf4Reader::from_reader(std::io::Cursor::new(data), "fuzz.mf4") else {
        return;
    };
    for a in r.info().attachments.clone() {
        let _ = r.attachment(&a);
    }
    let _ = r.frames(|_, _, f| -> Result<(), Mdf4Error> {
        assert!(f.dlc <= 8);
        Ok(())
    });
});
