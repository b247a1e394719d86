//! EMCY (CiA 301 §7.2.7): error code, error register and the
//! manufacturer's bytes, decoded into the words an abort reason carries.

/// One emergency message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Emergency {
    /// The node id that sent it (from the COB-ID).
    pub node: u8,
    /// Error code (CiA 301 table 21, CiA 402).
    pub code: u16,
    /// Error register (0x1001).
    pub register: u8,
    /// Manufacturer-specific bytes.
    pub vendor: [u8; 5],
}

/// Base of EMCY CAN ids: a node's EMCY is on 0x080 + its id.
pub const EMCY_BASE: u32 = 0x080;

/// The codes of CiA 301 table 21 and CiA 402 that a rig meets, most
/// specific first; otherwise the code's class.
pub fn code_text(code: u16) -> &'static str {
    match code {
        0x0000 => "error reset or no error",
        0x8110 => "CAN overrun (objects lost)",
        0x8120 => "CAN in error passive mode",
        0x8130 => "life guard error or heartbeat error",
        0x8140 => "recovered from bus off",
        0x8210 => "PDO not processed due to length error",
        0x8400 => "velocity speed controller (over-speed)",
        0x8611 => "following error",
        0x7300 | 0x7310 => "sensor",
        0x2310 => "continuous over-current",
        0x3210 => "DC link over-voltage",
        0x4210 => "excess temperature device",
        _ => match code >> 12 {
            0x1 => "generic error",
            0x2 => "current",
            0x3 => "voltage",
            0x4 => "temperature",
            0x5 => "device hardware",
            0x6 => "device software",
            0x7 => "additional modules",
            0x8 => "monitoring",
            0x9 => "external error",
            0xF => "additional functions or device specific",
            _ => "unknown error class",
        },
    }
}

const REGISTER_BITS: [&str; 8] = [
    "generic",
    "current",
    "voltage",
    "temperature",
    "communication",
    "device profile specific",
    "reserved",
    "manufacturer specific",
];

impl Emergency {
    /// An EMCY frame's payload (at least 3 bytes are meaningful).
    pub fn decode(node: u8, data: &[u8; 8], dlc: u8) -> Option<Emergency> {
        if dlc < 3 {
            return None;
        }
        let mut vendor = [0u8; 5];
        vendor.copy_from_slice(&data[3..8]);
        Some(Emergency {
            node,
            code: u16::from_le_bytes([data[0], data[1]]),
            register: data[2],
            vendor,
        })
    }

    /// The EMCY frame's payload: code, register, vendor bytes.
    pub fn encode(&self) -> [u8; 8] {
        let c = self.code.to_le_bytes();
        let v = self.vendor;
        [c[0], c[1], self.register, v[0], v[1], v[2], v[3], v[4]]
    }

    /// "EMCY 0x8400 (velocity speed controller (over-speed)), error
    /// register 0x21 (generic, device profile specific)".
    pub fn describe(&self) -> String {
        let bits: Vec<&str> = (0..8)
            .filter(|b| self.register & (1 << b) != 0)
            .map(|b| REGISTER_BITS[b])
            .collect();
        let mut s = format!(
            "EMCY {:#06x} ({}), error register {:#04x} ({})",
            self.code,
            code_text(self.code),
            self.register,
            if bits.is_empty() {
                "none".to_string()
            } else {
                bits.join(", ")
            }
        );
        if self.vendor != [0; 5] {
            // Each byte with its 0x: bare hex digits in a list read as decimal.
            let bytes: Vec<String> = self.vendor.iter().map(|b| format!("{b:#04x}")).collect();
            s += &format!(", vendor data {}", bytes.join(" "));
        }
        s
    }
}
