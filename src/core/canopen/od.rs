//! An object dictionary: what a (virtual) device holds, answers SDO
//! from, and packs into its PDOs by their mapping (0x1600/0x1A00).

use std::collections::BTreeMap;

use crate::config::eds::{Access, DataType, Eds};

/// One object of a device: its type, its access and the bytes it holds
/// (little-endian; a string's text).
#[derive(Debug, Clone, PartialEq)]
pub struct Entry {
    /// CiA 301 data type.
    pub data_type: DataType,
    /// Access by SDO.
    pub access: Access,
    /// The value's bytes.
    pub value: Vec<u8>,
}

/// A device's objects, by (index, sub-index), as a virtual device holds them.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ObjectDictionary {
    entries: BTreeMap<(u16, u8), Entry>,
    /// An object the device refuses to be written, with the abort code
    /// (fault injection: an SDO abort during start-up).
    pub refuse: Option<((u16, u8), u32)>,
}

impl ObjectDictionary {
    /// The device's objects at their EDS default values for `node_id`.
    pub fn from_eds(eds: &Eds, node_id: u8) -> ObjectDictionary {
        let mut entries = BTreeMap::new();
        for (&(i, s), o) in &eds.objects {
            entries.insert(
                (i, s),
                Entry {
                    data_type: o.data_type,
                    access: o.access,
                    value: eds.bytes(i, s, node_id).unwrap_or_default(),
                },
            );
        }
        ObjectDictionary {
            entries,
            refuse: None,
        }
    }

    fn entry(&self, index: u16, sub: u8) -> Result<&Entry, u32> {
        match self.entries.get(&(index, sub)) {
            Some(e) => Ok(e),
            None if self
                .entries
                .range((index, 0)..=(index, 255))
                .next()
                .is_some() =>
            {
                Err(0x0609_0011)
            }
            None => Err(0x0602_0000),
        }
    }

    /// SDO read: the bytes, or an abort code.
    pub fn read(&self, index: u16, sub: u8) -> Result<Vec<u8>, u32> {
        let e = self.entry(index, sub)?;
        if !e.access.readable() {
            return Err(0x0601_0001);
        }
        Ok(e.value.clone())
    }

    /// Whether an SDO write to `index:sub` would be accepted; else the abort code
    /// (no such object or sub-index, read-only, or refused by fault injection).
    pub fn check_writable(&self, index: u16, sub: u8) -> Result<(), u32> {
        let e = self.entry(index, sub)?;
        if !e.access.writable() {
            return Err(0x0601_0002);
        }
        if let Some((at, code)) = self.refuse
            && at == (index, sub)
        {
            return Err(code);
        }
        Ok(())
    }

    /// SDO write: the length must match a numeric type's size, and a PDO's
    /// parameters change only as CiA 301 allows ([`Self::check_pdo_write`]).
    pub fn write(&mut self, index: u16, sub: u8, data: &[u8]) -> Result<(), u32> {
        self.check_writable(index, sub)?;
        let e = self.entries.get(&(index, sub)).expect("checked");
        if let Some(n) = e.data_type.size() {
            if data.len() > n {
                return Err(0x0607_0012);
            }
            if data.len() < n {
                return Err(0x0607_0013);
            }
        }
        self.check_pdo_write(index, sub, data)?;
        self.entries.get_mut(&(index, sub)).expect("checked").value = data.to_vec();
        Ok(())
    }

    /// CiA 301 §7.5.2.35–38: while a PDO exists (bit 31 of its COB-ID
    /// clear) its COB-ID may only be made invalid, its inhibit time does
    /// not change, and its mapping does not change; a mapping entry
    /// changes only while the mapping is disabled (sub-index 0 = 0).
    /// Refused with abort 0x06090030 (invalid value for parameter), as a
    /// strict device does.
    fn check_pdo_write(&self, index: u16, sub: u8, data: &[u8]) -> Result<(), u32> {
        const REFUSED: u32 = 0x0609_0030;
        let mut b = [0u8; 8];
        b[..data.len().min(8)].copy_from_slice(&data[..data.len().min(8)]);
        let value = u64::from_le_bytes(b);
        let exists = |comm: u16| {
            self.entries.contains_key(&(comm, 1)) && self.get(comm, 1) as u32 & 0x8000_0000 == 0
        };
        let (comm, is_map) = match index {
            0x1400..=0x15FF | 0x1800..=0x19FF => (index, false),
            0x1600..=0x17FF | 0x1A00..=0x1BFF => (index - 0x200, true),
            _ => return Ok(()),
        };
        if !exists(comm) {
            if is_map && sub > 0 && self.get(index, 0) != 0 {
                return Err(REFUSED);
            }
            return Ok(());
        }
        let tpdo = (0x1800..=0x19FF).contains(&comm);
        match (is_map, sub) {
            (true, _) => Err(REFUSED),
            (false, 1) => {
                let same_id = (value as u32 & 0x7FF) == (self.get(comm, 1) as u32 & 0x7FF);
                if value as u32 & 0x8000_0000 != 0 || same_id {
                    Ok(())
                } else {
                    Err(REFUSED)
                }
            }
            (false, 3) if tpdo => Err(REFUSED),
            _ => Ok(()),
        }
    }

    /// A numeric value, sign-extended by its type (0 when absent).
    pub fn get(&self, index: u16, sub: u8) -> i64 {
        let Some(e) = self.entries.get(&(index, sub)) else {
            return 0;
        };
        let mut b = [0u8; 8];
        let n = e.value.len().min(8);
        b[..n].copy_from_slice(&e.value[..n]);
        let raw = i64::from_le_bytes(b);
        if e.data_type.signed() && n > 0 && n < 8 {
            let shift = 64 - 8 * n as u32;
            (raw << shift) >> shift
        } else {
            raw
        }
    }

    /// The device setting its own value (process data, state), whatever
    /// the SDO access says. Absent objects are ignored.
    pub fn set(&mut self, index: u16, sub: u8, value: i64) {
        if let Some(e) = self.entries.get_mut(&(index, sub)) {
            let n = e.data_type.size().unwrap_or(4);
            e.value = value.to_le_bytes()[..n].to_vec();
        }
    }

    /// A string object's text (lossy UTF-8; empty when absent).
    pub fn string(&self, index: u16, sub: u8) -> String {
        self.entries
            .get(&(index, sub))
            .map(|e| String::from_utf8_lossy(&e.value).into_owned())
            .unwrap_or_default()
    }

    /// Mapping (0x1600 + n or 0x1A00 + n) as (index, sub, bits).
    fn mapping(&self, map_index: u16) -> Vec<(u16, u8, u8)> {
        let count = self.get(map_index, 0).clamp(0, 64) as u8;
        (1..=count)
            .map(|s| {
                let m = self.get(map_index, s) as u32;
                ((m >> 16) as u16, (m >> 8) as u8, m as u8)
            })
            .collect()
    }

    /// TPDO `n` (0-based) as (COB-ID, payload, DLC), when valid.
    pub fn pack_tpdo(&self, n: u16) -> Option<(u32, [u8; 8], u8)> {
        let cob = self.get(0x1800 + n, 1) as u32;
        if cob & 0x8000_0000 != 0 || !self.entries.contains_key(&(0x1800 + n, 1)) {
            return None;
        }
        let mut bits = 0u32;
        let mut word = 0u64;
        for (i, s, len) in self.mapping(0x1A00 + n) {
            let v = self.get(i, s) as u64;
            let mask = if len >= 64 {
                u64::MAX
            } else {
                (1u64 << len) - 1
            };
            if bits + u32::from(len) > 64 {
                return None;
            }
            word |= (v & mask) << bits;
            bits += u32::from(len);
        }
        Some((cob & 0x7FF, word.to_le_bytes(), bits.div_ceil(8) as u8))
    }

    /// An RPDO frame on `n`'s COB-ID, unpacked into the mapped objects.
    /// Returns false when the id is not this RPDO's or too short.
    pub fn unpack_rpdo(&mut self, n: u16, id: u32, data: &[u8; 8], dlc: u8) -> bool {
        let cob = self.get(0x1400 + n, 1) as u32;
        if cob & 0x8000_0000 != 0 || cob & 0x7FF != id {
            return false;
        }
        let map = self.mapping(0x1600 + n);
        let bits: u32 = map.iter().map(|m| u32::from(m.2)).sum();
        if u32::from(dlc) * 8 < bits {
            return false;
        }
        let word = u64::from_le_bytes(*data);
        let mut at = 0u32;
        for (i, s, len) in map {
            let mask = if len >= 64 {
                u64::MAX
            } else {
                (1u64 << len) - 1
            };
            let raw = (word >> at) & mask;
            at += u32::from(len);
            let signed = self
                .entries
                .get(&(i, s))
                .is_some_and(|e| e.data_type.signed());
            let v = if signed && len < 64 {
                let shift = 64 - u32::from(len);
                ((raw << shift) as i64) >> shift
            } else {
                raw as i64
            };
            self.set(i, s, v);
        }
        true
    }
}
