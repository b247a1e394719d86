//! CiA 306 electronic data sheets (EDS) and device configuration files
//! (DCF): the objects of a device with their types, access and default
//! (or, in a DCF, configured) values; the TPDOs and RPDOs they map; and
//! the DBC messages for those PDOs (`chainrig canopen dbc`).
//!
//! Pure text in, data out. Values may use `$NODEID` (`$NODEID+0x180`), as
//! CiA 306 allows; they are resolved for a given node id.

use std::collections::BTreeMap;

/// Why an EDS or DCF could not be read; each names the file.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum EdsError {
    /// A line that is no section header, `key=value` or comment.
    #[error("{file}:{line}: expected `[section]`, `key=value` or a `;` comment, found \"{found}\"")]
    Syntax {
        /// The EDS or DCF file's name.
        file: String,
        /// 1-based line number.
        line: usize,
        /// The line as written.
        found: String,
    },
    /// A key whose value is missing or not what CiA 306 allows.
    #[error("{file}: [{section}] {key}: {message}")]
    Value {
        /// The EDS or DCF file's name.
        file: String,
        /// The section, lower-cased (`1018sub2`).
        section: String,
        /// The key, as CiA 306 spells it (`DataType`).
        key: String,
        /// What was wrong, and what was expected.
        message: String,
    },
    /// A PDO mapping that maps an undefined object or more than 64 bits.
    #[error("{file}: {message}")]
    Pdo {
        /// The EDS or DCF file's name.
        file: String,
        /// Which mapping, and what is wrong with it.
        message: String,
    },
}

/// CiA 301 data types an EDS names by number (DataType=0x0007).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DataType {
    /// BOOLEAN (0x0001).
    Boolean,
    /// INTEGER8 (0x0002).
    Integer8,
    /// INTEGER16 (0x0003).
    Integer16,
    /// INTEGER32 (0x0004).
    Integer32,
    /// UNSIGNED8 (0x0005).
    Unsigned8,
    /// UNSIGNED16 (0x0006).
    Unsigned16,
    /// UNSIGNED32 (0x0007).
    Unsigned32,
    /// REAL32 (0x0008).
    Real32,
    /// VISIBLE_STRING (0x0009).
    VisibleString,
    /// OCTET_STRING (0x000A).
    OctetString,
    /// DOMAIN (0x000F).
    Domain,
}

impl DataType {
    /// The type of a CiA 301 data type code; None for a type chainrig does not read.
    pub fn from_code(code: u16) -> Option<DataType> {
        Some(match code {
            0x0001 => DataType::Boolean,
            0x0002 => DataType::Integer8,
            0x0003 => DataType::Integer16,
            0x0004 => DataType::Integer32,
            0x0005 => DataType::Unsigned8,
            0x0006 => DataType::Unsigned16,
            0x0007 => DataType::Unsigned32,
            0x0008 => DataType::Real32,
            0x0009 => DataType::VisibleString,
            0x000A => DataType::OctetString,
            0x000F => DataType::Domain,
            _ => return None,
        })
    }
    /// Size in bytes of a numeric type; None for strings and domains.
    pub fn size(self) -> Option<usize> {
        Some(match self {
            DataType::Boolean | DataType::Integer8 | DataType::Unsigned8 => 1,
            DataType::Integer16 | DataType::Unsigned16 => 2,
            DataType::Integer32 | DataType::Unsigned32 | DataType::Real32 => 4,
            _ => return None,
        })
    }
    /// Whether the type is a signed integer (its PDO signal is signed in the DBC).
    pub fn signed(self) -> bool {
        matches!(
            self,
            DataType::Integer8 | DataType::Integer16 | DataType::Integer32
        )
    }
}

/// An object's `AccessType`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    /// `ro`: read only.
    ReadOnly,
    /// `wo`: write only.
    WriteOnly,
    /// `rw`, `rww` or `rwr`: read and write.
    ReadWrite,
    /// `const`: a constant, read only.
    Const,
}

impl Access {
    /// Whether an SDO upload may read the object.
    pub fn readable(self) -> bool {
        self != Access::WriteOnly
    }
    /// Whether an SDO download may write the object.
    pub fn writable(self) -> bool {
        matches!(self, Access::ReadWrite | Access::WriteOnly)
    }
}

/// One object (a VAR, or one sub-index of a RECORD or ARRAY).
#[derive(Debug, Clone, PartialEq)]
pub struct EdsObject {
    /// `ParameterName`.
    pub name: String,
    /// `DataType`.
    pub data_type: DataType,
    /// `AccessType` (`rw` when absent).
    pub access: Access,
    /// `PDOMapping = 1`: the object may be mapped into a PDO.
    pub pdo_mapping: bool,
    /// `ParameterValue` (DCF) or else `DefaultValue`, unresolved.
    pub value: Option<String>,
}

/// A parsed EDS or DCF.
#[derive(Debug, Clone, PartialEq)]
pub struct Eds {
    /// The file's name, for error messages and the DBC's comment.
    pub file: String,
    /// `[DeviceInfo] ProductName`.
    pub product_name: String,
    /// `[DeviceComissioning] NodeID` of a DCF.
    pub node_id: Option<u8>,
    /// The VAR objects and sub-indices, by (index, sub-index); sub-index 0 for a VAR.
    pub objects: BTreeMap<(u16, u8), EdsObject>,
}

/// One mapped entry of a PDO: the object and its length in bits.
#[derive(Debug, Clone, PartialEq)]
pub struct PdoEntry {
    /// Object index the entry maps.
    pub index: u16,
    /// Object sub-index the entry maps.
    pub sub: u8,
    /// Length of the entry in the PDO, bits.
    pub bits: u8,
    /// The mapped object's `ParameterName`.
    pub name: String,
    /// Whether the mapped object is a signed integer.
    pub signed: bool,
}

/// One TPDO or RPDO of a device: its COB-ID and mapped entries, in order.
#[derive(Debug, Clone, PartialEq)]
pub struct Pdo {
    /// TPDO (device → chainrig) or RPDO.
    pub transmit: bool,
    /// 1-based PDO number.
    pub number: u16,
    /// The PDO's CAN id (COB-ID with the flag bits cleared), `$NODEID` resolved.
    pub cob_id: u32,
    /// The mapped objects, in order from bit 0.
    pub entries: Vec<PdoEntry>,
}

fn parse_int(text: &str, node_id: u8) -> Option<i64> {
    let t = text.trim();
    let lower = t.to_ascii_lowercase();
    if let Some(rest) = lower.strip_prefix("$nodeid") {
        let rest = rest.trim();
        let rest = rest.strip_prefix('+').unwrap_or(rest).trim();
        return Some(
            i64::from(node_id)
                + if rest.is_empty() {
                    0
                } else {
                    parse_int(rest, node_id)?
                },
        );
    }
    if let Some(base) = lower.find("+$nodeid") {
        return Some(parse_int(&t[..base], node_id)? + i64::from(node_id));
    }
    if let Some(h) = lower.strip_prefix("0x") {
        i64::from_str_radix(h, 16).ok()
    } else if let Some(h) = lower.strip_prefix("-0x") {
        i64::from_str_radix(h, 16).ok().map(|v| -v)
    } else {
        t.parse().ok()
    }
}

impl Eds {
    /// Parses an EDS or DCF text; sub-indices of RECORD and ARRAY objects
    /// become objects of their own.
    pub fn parse(text: &str, file: &str) -> Result<Eds, EdsError> {
        let mut sections: BTreeMap<String, BTreeMap<String, String>> = BTreeMap::new();
        let mut current: Option<String> = None;
        for (i, raw) in text.lines().enumerate() {
            let line = raw.trim();
            if line.is_empty() || line.starts_with(';') || line.starts_with('#') {
                continue;
            }
            if let Some(name) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
                let name = name.trim().to_ascii_lowercase();
                sections.entry(name.clone()).or_default();
                current = Some(name);
                continue;
            }
            match (line.split_once('='), &current) {
                (Some((k, v)), Some(sec)) => {
                    sections
                        .get_mut(sec)
                        .expect("section inserted")
                        .insert(k.trim().to_ascii_lowercase(), v.trim().to_string());
                }
                _ => {
                    return Err(EdsError::Syntax {
                        file: file.into(),
                        line: i + 1,
                        found: raw.into(),
                    });
                }
            }
        }
        let get = |sec: &str, key: &str| sections.get(sec).and_then(|s| s.get(key)).cloned();
        let product_name = get("deviceinfo", "productname").unwrap_or_default();
        let node_id = get("devicecomissioning", "nodeid")
            .and_then(|v| parse_int(&v, 0))
            .map(|v| v as u8);
        let mut objects = BTreeMap::new();
        for (name, keys) in &sections {
            // Object sections: "1018", "1018sub2".
            let (idx_text, sub) = match name.split_once("sub") {
                Some((i, s)) => (i, u8::from_str_radix(s, 16).ok()),
                None => (name.as_str(), Some(0)),
            };
            let (Ok(index), Some(sub)) = (u16::from_str_radix(idx_text, 16), sub) else {
                continue;
            };
            if idx_text.len() != 4 {
                continue;
            }
            let value_err = |key: &str, message: String| EdsError::Value {
                file: file.into(),
                section: name.clone(),
                key: key.into(),
                message,
            };
            let object_type = keys
                .get("objecttype")
                .map(|v| {
                    parse_int(v, 0).ok_or_else(|| {
                        value_err("ObjectType", format!("expected a number, found \"{v}\""))
                    })
                })
                .transpose()?
                .unwrap_or(7);
            // Records and arrays (8, 9) are containers: their sub-indices carry the data.
            if object_type != 7 {
                continue;
            }
            let dt_text = keys
                .get("datatype")
                .ok_or_else(|| value_err("DataType", "missing".into()))?;
            let data_type = parse_int(dt_text, 0)
                .and_then(|c| DataType::from_code(c as u16))
                .ok_or_else(|| {
                    value_err(
                        "DataType",
                        format!("expected a CiA 301 type code such as 0x0007, found \"{dt_text}\""),
                    )
                })?;
            let acc = keys
                .get("accesstype")
                .map(|s| s.to_ascii_lowercase())
                .unwrap_or_else(|| "rw".into());
            let access = match acc.as_str() {
                "ro" => Access::ReadOnly,
                "wo" => Access::WriteOnly,
                "rw" | "rww" | "rwr" => Access::ReadWrite,
                "const" => Access::Const,
                other => {
                    return Err(value_err(
                        "AccessType",
                        format!("expected ro, wo, rw, rww, rwr or const, found \"{other}\""),
                    ));
                }
            };
            let pdo_mapping = keys.get("pdomapping").is_some_and(|v| v.trim() == "1");
            let value = keys
                .get("parametervalue")
                .or_else(|| keys.get("defaultvalue"))
                .cloned();
            objects.insert(
                (index, sub),
                EdsObject {
                    name: keys.get("parametername").cloned().unwrap_or_default(),
                    data_type,
                    access,
                    pdo_mapping,
                    value,
                },
            );
        }
        Ok(Eds {
            file: file.into(),
            product_name,
            node_id,
            objects,
        })
    }

    /// An object's value as an integer, `$NODEID` resolved.
    pub fn int(&self, index: u16, sub: u8, node_id: u8) -> Option<i64> {
        self.objects
            .get(&(index, sub))
            .and_then(|o| o.value.as_deref())
            .and_then(|v| parse_int(v, node_id))
    }

    /// The value's bytes as the device holds them (little-endian; a
    /// string's text), `$NODEID` resolved. None when it has no value.
    pub fn bytes(&self, index: u16, sub: u8, node_id: u8) -> Option<Vec<u8>> {
        let o = self.objects.get(&(index, sub))?;
        match o.data_type.size() {
            Some(n) => {
                let v = o
                    .value
                    .as_deref()
                    .map_or(Some(0), |v| parse_int(v, node_id))?;
                Some(v.to_le_bytes()[..n].to_vec())
            }
            None => Some(o.value.clone().unwrap_or_default().into_bytes()),
        }
    }

    /// The TPDOs (0x1800/0x1A00) and RPDOs (0x1400/0x1600) with a valid
    /// COB-ID and at least one mapped entry.
    pub fn pdos(&self, node_id: u8) -> Result<Vec<Pdo>, EdsError> {
        let mut out = Vec::new();
        for (transmit, comm, map) in [(true, 0x1800u16, 0x1A00u16), (false, 0x1400, 0x1600)] {
            for n in 0..512u16 {
                let Some(cob) = self.int(comm + n, 1, node_id) else {
                    continue;
                };
                let cob = cob as u32;
                if cob & 0x8000_0000 != 0 {
                    continue;
                }
                let count = self.int(map + n, 0, node_id).unwrap_or(0);
                let mut entries = Vec::new();
                let mut bits_total = 0u32;
                for s in 1..=count.clamp(0, 64) as u8 {
                    let m = self.int(map + n, s, node_id).unwrap_or(0) as u32;
                    let (index, sub, bits) = ((m >> 16) as u16, (m >> 8) as u8, m as u8);
                    let pdo_err = |message: String| EdsError::Pdo {
                        file: self.file.clone(),
                        message,
                    };
                    let o = self.objects.get(&(index, sub)).ok_or_else(|| {
                        pdo_err(format!(
                            "{} {:#06X} sub {s} maps {index:#06X}:{sub:02X}, which the file does not define",
                            if transmit { "TPDO mapping" } else { "RPDO mapping" },
                            map + n
                        ))
                    })?;
                    bits_total += u32::from(bits);
                    if bits_total > 64 {
                        return Err(pdo_err(format!(
                            "PDO mapping {:#06X} maps {bits_total} bits, more than 64",
                            map + n
                        )));
                    }
                    entries.push(PdoEntry {
                        index,
                        sub,
                        bits,
                        name: o.name.clone(),
                        signed: o.data_type.signed(),
                    });
                }
                if !entries.is_empty() {
                    out.push(Pdo {
                        transmit,
                        number: n + 1,
                        cob_id: cob & 0x1FFF_FFFF,
                        entries,
                    });
                }
            }
        }
        Ok(out)
    }

    /// DBC text for the device's mapped PDOs: one message per PDO, one
    /// signal per mapped object, raw scaling (factor 1: edit the factors
    /// and units to the device's). Message names are `{prefix}Tpdo{n}` and
    /// `{prefix}Rpdo{n}`; signal names are the objects' names in CamelCase.
    pub fn dbc(&self, node_id: u8, prefix: &str) -> Result<String, EdsError> {
        let node = if prefix.is_empty() { "device" } else { prefix };
        let mut s = format!("VERSION \"\"\n\nNS_ :\n\nBS_:\n\nBU_: chainrig {node}\n\n");
        for p in self.pdos(node_id)? {
            let kind = if p.transmit { "Tpdo" } else { "Rpdo" };
            let bits: u32 = p.entries.iter().map(|e| u32::from(e.bits)).sum();
            let (tx, rx) = if p.transmit {
                (node, "chainrig")
            } else {
                ("chainrig", node)
            };
            s += &format!(
                "BO_ {} {prefix}{kind}{}: {} {tx}\n",
                p.cob_id,
                p.number,
                bits.div_ceil(8)
            );
            let mut start = 0u32;
            let mut used: Vec<String> = Vec::new();
            for e in &p.entries {
                let mut name = camel(&e.name);
                if name.is_empty() {
                    name = format!("Object{:04X}sub{:X}", e.index, e.sub);
                }
                while used.contains(&name) {
                    name.push('_');
                }
                used.push(name.clone());
                let (min, max) = if e.signed {
                    (-(1i128 << (e.bits - 1)), (1i128 << (e.bits - 1)) - 1)
                } else {
                    (0, (1i128 << e.bits) - 1)
                };
                s += &format!(
                    " SG_ {name} : {start}|{}@1{} (1,0) [{min}|{max}] \"\" {rx}\n",
                    e.bits,
                    if e.signed { '-' } else { '+' }
                );
                start += u32::from(e.bits);
            }
            s += "\n";
        }
        s += &format!(
            "CM_ \"PDOs of {} (node {node_id}) from {}; raw scaling: set each signal's factor and unit to the device's.\";\n",
            self.product_name, self.file
        );
        Ok(s)
    }
}

/// "Position value" → "PositionValue"; only ASCII letters and digits kept.
fn camel(name: &str) -> String {
    let mut out = String::new();
    for w in name.split(|c: char| !c.is_ascii_alphanumeric()) {
        let mut cs = w.chars();
        if let Some(f) = cs.next() {
            out.push(f.to_ascii_uppercase());
            out.extend(cs);
        }
    }
    if out.starts_with(|c: char| c.is_ascii_digit()) {
        out.insert(0, 'X');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    const SMALL: &str = "\
[DeviceInfo]
ProductName=Demo

[1018]
ObjectType=0x9
SubNumber=2

[1018sub0]
ParameterName=Highest sub-index
DataType=0x0005
AccessType=ro
DefaultValue=1

[1018sub1]
ParameterName=Vendor-ID
DataType=0x0007
AccessType=ro
DefaultValue=0x1234

[1800sub1]
ParameterName=COB-ID
DataType=0x0007
AccessType=rw
DefaultValue=$NODEID+0x180

[1A00sub0]
ParameterName=Count
DataType=0x0005
AccessType=rw
DefaultValue=2

[1A00sub1]
ParameterName=Entry 1
DataType=0x0007
AccessType=rw
DefaultValue=0x20100020

[1A00sub2]
ParameterName=Entry 2
DataType=0x0007
AccessType=rw
DefaultValue=0x20110008

[2010]
ParameterName=Torque value
DataType=0x0004
AccessType=ro
PDOMapping=1

[2011]
ParameterName=Status
DataType=0x0005
AccessType=ro
PDOMapping=1
";

    #[test]
    fn objects_values_and_node_id_are_read() {
        let e = Eds::parse(SMALL, "demo.eds").unwrap();
        assert_eq!(e.product_name, "Demo");
        assert_eq!(e.int(0x1018, 1, 5), Some(0x1234));
        assert_eq!(e.int(0x1800, 1, 5), Some(0x185));
        assert_eq!(e.bytes(0x1800, 1, 5), Some(vec![0x85, 0x01, 0, 0]));
        assert_eq!(e.objects[&(0x2010, 0)].data_type, DataType::Integer32);
        let p = e.pdos(5).unwrap();
        assert_eq!(p.len(), 1);
        assert_eq!(p[0].cob_id, 0x185);
        assert_eq!(
            p[0].entries
                .iter()
                .map(|e| (e.index, e.bits))
                .collect::<Vec<_>>(),
            [(0x2010, 32), (0x2011, 8)]
        );
    }

    #[test]
    fn the_dbc_has_one_message_per_pdo_and_one_signal_per_entry() {
        let e = Eds::parse(SMALL, "demo.eds").unwrap();
        let dbc = e.dbc(5, "Tq").unwrap();
        assert!(dbc.contains("BO_ 389 TqTpdo1: 5 Tq"), "{dbc}");
        assert!(
            dbc.contains(" SG_ TorqueValue : 0|32@1- (1,0) [-2147483648|2147483647] \"\" chainrig"),
            "{dbc}"
        );
        assert!(dbc.contains(" SG_ Status : 32|8@1+ (1,0) [0|255]"), "{dbc}");
    }

    #[test]
    fn bad_files_name_the_file_the_line_or_the_object() {
        let e = Eds::parse("[1000]\nthis is not a key\n", "x.eds").unwrap_err();
        assert_eq!(
            e.to_string(),
            "x.eds:2: expected `[section]`, `key=value` or a `;` comment, found \"this is not a key\""
        );
        let e = Eds::parse("[2000]\nDataType=0x0099\n", "x.eds").unwrap_err();
        assert!(
            e.to_string()
                .starts_with("x.eds: [2000] DataType: expected a CiA 301 type code"),
            "{e}"
        );
        let text = SMALL.replace("DefaultValue=0x20110008", "DefaultValue=0x30000008");
        let e = Eds::parse(&text, "x.eds").unwrap().pdos(5).unwrap_err();
        assert!(
            e.to_string()
                .contains("maps 0x3000:00, which the file does not define"),
            "{e}"
        );
        let e = Eds::parse("[2000]\nDataType=0x0007\nAccessType=rx\n", "x.eds").unwrap_err();
        assert!(e.to_string().contains("AccessType: expected ro"), "{e}");
    }
}
