//! Loading what `report` and `fit` compare: a campaign's results.json, or a
//! recording replayed through the same session `chainrig replay` runs,
//! together with the rig config and bearing calibration that belong to it.
//! This is the IO edge of the comparison; everything after it is pure.

use std::path::Path;

use serde::de::value::{MapDeserializer, SeqDeserializer};
use serde::de::{self, IntoDeserializer, Visitor};
use serde::forward_to_deserialize_any;
use serde_json::Value;

use crate::config::{BearingCalibration, ConfigError, LoadedConfig, RigConfig, file_name};
use crate::core::campaign::{CampaignReport, RESULTS_FORMAT};
use crate::io::mcap::attachments::Attached;
use crate::io::mcap::{Item, RecordError, RecordingReader};
use crate::io::replay::{ReplayError, ReplayHooks, ReplayOptions, replay_file};

/// Why a report or fit input could not be read.
#[derive(Debug, thiserror::Error)]
pub enum InputError {
    /// The file could not be read.
    #[error("{file}: cannot read: {source}")]
    Read {
        /// The file, as given.
        file: String,
        /// The IO error.
        #[source]
        source: std::io::Error,
    },
    /// A results.json that is not JSON.
    #[error("{file}: not JSON: {message} (line {line}, column {column})")]
    Syntax {
        /// The file, as given.
        file: String,
        /// 1-based line of the error.
        line: usize,
        /// 1-based column of the error.
        column: usize,
        /// The parser's message.
        message: String,
    },
    /// JSON that is not a chainrig results.json: a field missing or of the
    /// wrong type, or another format.
    #[error(
        "{file}: not a chainrig results.json (what `chainrig replay --out` writes): \
         at `{path}`: {message}"
    )]
    Shape {
        /// The file, as given.
        file: String,
        /// Where in the document, as a path.
        path: String,
        /// What was expected there.
        message: String,
    },
    /// Neither `.json` nor `.mcap`.
    #[error("{file}: expected a results.json or an .mcap recording, found extension '{extension}'")]
    Kind {
        /// The file, as given.
        file: String,
        /// Its extension.
        extension: String,
    },
    // Boxed: the replay and record errors are large and rare.
    /// The recording could not be replayed.
    #[error(transparent)]
    Replay(Box<ReplayError>),
    /// The recording could not be read.
    #[error(transparent)]
    Record(Box<RecordError>),
    /// A recording's attached config could not be used.
    #[error(transparent)]
    Config(Box<ConfigError>),
}

impl From<ReplayError> for InputError {
    fn from(e: ReplayError) -> Self {
        InputError::Replay(Box::new(e))
    }
}

impl From<RecordError> for InputError {
    fn from(e: RecordError) -> Self {
        InputError::Record(Box::new(e))
    }
}

impl From<ConfigError> for InputError {
    fn from(e: ConfigError) -> Self {
        InputError::Config(Box::new(e))
    }
}

/// A campaign ready to compare.
#[derive(Debug, Clone)]
pub struct LoadedCampaign {
    /// File name of the input (no directories: reports must not depend on
    /// where the files were).
    pub source: String,
    /// The campaign: its runs, conditions and what the core saw.
    pub results: CampaignReport,
    /// The rig config the campaign ran with, when known.
    pub config: Option<RigConfig>,
    /// The config's file name, when known.
    pub config_name: Option<String>,
    /// Bearing calibration in force, with its file name.
    pub calibration: Option<(String, BearingCalibration)>,
}

impl LoadedCampaign {
    fn new(path: &Path, results: CampaignReport, config: Option<&LoadedConfig>) -> Self {
        LoadedCampaign {
            source: file_name(path),
            results,
            config: config.map(|c| c.config.clone()),
            config_name: config.map(|c| c.source.clone()),
            calibration: config.and_then(|c| {
                c.bearings
                    .as_ref()
                    .map(|b| (b.name.clone(), b.calibration.clone()))
            }),
        }
    }
}

/// Load a results.json or replay an .mcap. `config` overrides the
/// recording's attached config (as `replay --config` does) and supplies the
/// geometry a results.json does not carry.
pub fn load_campaign(
    path: &Path,
    config: Option<&LoadedConfig>,
    threads: usize,
) -> Result<LoadedCampaign, InputError> {
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().to_lowercase())
        .unwrap_or_default();
    match ext.as_str() {
        "json" => {
            let text = std::fs::read_to_string(path).map_err(|source| InputError::Read {
                file: path.display().to_string(),
                source,
            })?;
            let results = results_from_json(&text, &path.display().to_string())?;
            Ok(LoadedCampaign::new(path, results, config))
        }
        "mcap" => {
            let attached = match config {
                Some(_) => None,
                None => Some(attached_config(path)?),
            };
            let results = replay_file(
                path,
                ReplayOptions {
                    config: config.cloned(),
                    threads: threads.max(1),
                    // The report plots results, not the per-run series.
                    skip_series: true,
                    ..ReplayOptions::default()
                },
                ReplayHooks::default(),
            )?
            .report;
            let loaded = config.or(attached.as_ref().and_then(|a| a.as_ref()));
            Ok(LoadedCampaign::new(path, results, loaded))
        }
        other => Err(InputError::Kind {
            file: path.display().to_string(),
            extension: other.to_string(),
        }),
    }
}

enum Scan {
    Record(RecordError),
    /// The first frame: replay takes its config from attachments before it.
    Done,
}

impl From<RecordError> for Scan {
    fn from(e: RecordError) -> Self {
        Scan::Record(e)
    }
}

/// The config, DBC and calibration attached before the first frame, read
/// without decoding the rest of the recording. `None` if there is none
/// (replay then fails with its own, clearer message).
fn attached_config(path: &Path) -> Result<Option<LoadedConfig>, InputError> {
    let mut reader = RecordingReader::open(path)?;
    let mut attached = Attached::default();
    let scan = reader.read(1, |item| {
        match item {
            Item::Frame { .. } => return Err(Scan::Done),
            // Text that is not UTF-8 leaves the slot empty; replay then
            // says exactly what is wrong with the file.
            Item::Attachment {
                name,
                media_type,
                data,
                ..
            } => {
                let _ = attached.keep(name, media_type, data);
            }
            _ => {}
        }
        Ok(())
    });
    match scan {
        Ok(_) | Err(Scan::Done) => {}
        Err(Scan::Record(e)) => return Err(e.into()),
    }
    Ok(attached.into_loaded()?)
}

/// Parse a results.json. `serde_json` writes a NaN (a condition with fewer
/// than two valid repeats has no standard deviation) as `null`, which it
/// then refuses to read back as a number; here `null` in a number field
/// reads as NaN again, and `null` in an optional field as absent.
pub fn results_from_json(text: &str, file: &str) -> Result<CampaignReport, InputError> {
    let value: Value = serde_json::from_str(text).map_err(|e| InputError::Syntax {
        file: file.into(),
        line: e.line(),
        column: e.column(),
        message: e.to_string().split(" at line").next().unwrap_or("").into(),
    })?;
    if !value.is_object() {
        return Err(InputError::Shape {
            file: file.into(),
            path: "(top level)".into(),
            message: format!(
                "expected an object with tool, summary, runs and conditions, found {}",
                match value {
                    Value::Array(_) => "an array",
                    Value::String(_) => "a string",
                    Value::Number(_) => "a number",
                    Value::Bool(_) => "a boolean",
                    _ => "null",
                }
            ),
        });
    }
    let report: CampaignReport =
        serde_path_to_error::deserialize(Lenient(&value)).map_err(|e| {
            let path = e.path().to_string();
            InputError::Shape {
                file: file.into(),
                path: if path == "." {
                    "(top level)".into()
                } else {
                    path
                },
                message: e.into_inner().to_string(),
            }
        })?;
    // An empty format is a file from before the field existed: same layout.
    if !report.format.is_empty() && report.format != RESULTS_FORMAT {
        return Err(InputError::Shape {
            file: file.into(),
            path: "format".into(),
            message: format!(
                "expected \"{RESULTS_FORMAT}\", found \"{}\" (a results.json of another version)",
                report.format
            ),
        });
    }
    Ok(report)
}

/// A JSON value as a deserializer that reads `null` as NaN where a float is
/// expected.
struct Lenient<'a>(&'a Value);

impl<'de> IntoDeserializer<'de, serde_json::Error> for Lenient<'de> {
    type Deserializer = Self;
    fn into_deserializer(self) -> Self {
        self
    }
}

impl<'de> de::Deserializer<'de> for Lenient<'de> {
    type Error = serde_json::Error;

    fn deserialize_any<V: Visitor<'de>>(self, v: V) -> Result<V::Value, Self::Error> {
        match self.0 {
            Value::Null => v.visit_unit(),
            Value::Bool(b) => v.visit_bool(*b),
            Value::Number(n) => {
                if let Some(u) = n.as_u64() {
                    v.visit_u64(u)
                } else if let Some(i) = n.as_i64() {
                    v.visit_i64(i)
                } else {
                    v.visit_f64(n.as_f64().unwrap_or(f64::NAN))
                }
            }
            Value::String(s) => v.visit_borrowed_str(s),
            Value::Array(a) => {
                let mut seq = SeqDeserializer::new(a.iter().map(Lenient));
                let out = v.visit_seq(&mut seq)?;
                seq.end()?;
                Ok(out)
            }
            Value::Object(m) => {
                let mut map = MapDeserializer::new(m.iter().map(|(k, x)| (k.as_str(), Lenient(x))));
                let out = v.visit_map(&mut map)?;
                map.end()?;
                Ok(out)
            }
        }
    }

    fn deserialize_f64<V: Visitor<'de>>(self, v: V) -> Result<V::Value, Self::Error> {
        match self.0 {
            Value::Null => v.visit_f64(f64::NAN),
            _ => self.deserialize_any(v),
        }
    }

    fn deserialize_f32<V: Visitor<'de>>(self, v: V) -> Result<V::Value, Self::Error> {
        self.deserialize_f64(v)
    }

    fn deserialize_option<V: Visitor<'de>>(self, v: V) -> Result<V::Value, Self::Error> {
        match self.0 {
            Value::Null => v.visit_none(),
            _ => v.visit_some(self),
        }
    }

    fn deserialize_newtype_struct<V: Visitor<'de>>(
        self,
        _name: &'static str,
        v: V,
    ) -> Result<V::Value, Self::Error> {
        v.visit_newtype_struct(self)
    }

    fn deserialize_enum<V: Visitor<'de>>(
        self,
        _name: &'static str,
        _variants: &'static [&'static str],
        v: V,
    ) -> Result<V::Value, Self::Error> {
        match self.0 {
            // Results hold unit enums only (flags, segmentation).
            Value::String(s) => v.visit_enum(s.as_str().into_deserializer()),
            other => Err(de::Error::invalid_type(unexpected(other), &"a string")),
        }
    }

    forward_to_deserialize_any! {
        bool i8 i16 i32 i64 i128 u8 u16 u32 u64 u128 char str string
        bytes byte_buf unit unit_struct seq tuple tuple_struct map struct
        identifier ignored_any
    }
}

fn unexpected(v: &Value) -> de::Unexpected<'_> {
    match v {
        Value::Null => de::Unexpected::Unit,
        Value::Bool(b) => de::Unexpected::Bool(*b),
        Value::Number(_) => de::Unexpected::Other("a number"),
        Value::String(s) => de::Unexpected::Str(s),
        Value::Array(_) => de::Unexpected::Seq,
        Value::Object(_) => de::Unexpected::Map,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_results_json_with_nan_reads_back() {
        let mut report = CampaignReport::default();
        report.summary.origin_ns = Some(1_767_225_600_000_000_000);
        let mut c: crate::core::campaign::ConditionResult = serde_json::from_str(
            r#"{"condition":{"index":3,"speed_rpm":40.0,"torque_nm":5.0,"offset_deg":null},
                "runs_total":2,"runs_valid":1,"efficiency_mean":0.9,"efficiency_sd":0.0,
                "ci95_low":0.0,"ci95_high":0.0,"u_repeatability":0.0,"u_transducer":0.001,
                "u_bearing":0.0001,"u_combined":0.0,"expanded_uncertainty":0.0,
                "speed_in_rpm":40.1,"torque_in_nm":5.5,"torque_out_nm":5.01,
                "flags":["sensor_fault","extrapolated"]}"#,
        )
        .unwrap();
        c.efficiency_sd = f64::NAN;
        c.ci95_low = f64::NAN;
        c.expanded_uncertainty = f64::NAN;
        report.conditions.push(c.clone());
        let json = report.to_json();
        assert!(json.contains("\"efficiency_sd\": null"), "{json}");
        // The plain parser refuses its own output; ours reads it.
        assert!(serde_json::from_str::<CampaignReport>(&json).is_err());
        let back = results_from_json(&json, "results.json").unwrap();
        let b = &back.conditions[0];
        assert!(b.efficiency_sd.is_nan() && b.expanded_uncertainty.is_nan());
        assert_eq!(b.condition.offset_deg, None);
        assert_eq!(b.efficiency_mean, 0.9);
        assert_eq!(b.flags, c.flags);
        assert_eq!(back.summary.origin_ns, report.summary.origin_ns);
        assert_eq!(back.tool, report.tool);
    }

    #[test]
    fn wrong_shapes_name_the_file_and_field() {
        let e = results_from_json("{\"tool\": 1", "a.json").unwrap_err();
        assert!(
            e.to_string()
                .starts_with("a.json: not JSON: EOF while parsing an object (line 1"),
            "{e}"
        );
        let e = results_from_json("[1, 2]", "b.json").unwrap_err();
        assert_eq!(
            e.to_string(),
            "b.json: not a chainrig results.json (what `chainrig replay --out` writes): \
             at `(top level)`: expected an object with tool, summary, runs and conditions, found an array"
        );
        let mut v: Value = serde_json::from_str(&CampaignReport::default().to_json()).unwrap();
        v.as_object_mut().unwrap().remove("runs");
        let e = results_from_json(&v.to_string(), "c.json").unwrap_err();
        assert!(
            e.to_string()
                .ends_with("at `(top level)`: missing field `runs`"),
            "{e}"
        );
        let mut v: Value = serde_json::from_str(&CampaignReport::default().to_json()).unwrap();
        v["conditions"] = serde_json::json!([{"condition": {"index": "first"}}]);
        let e = results_from_json(&v.to_string(), "d.json").unwrap_err();
        assert_eq!(
            e.to_string(),
            "d.json: not a chainrig results.json (what `chainrig replay --out` writes): \
             at `conditions[0].condition.index`: invalid type: string \"first\", expected u32"
        );
        let mut v: Value = serde_json::from_str(&CampaignReport::default().to_json()).unwrap();
        v["summary"]["segmentation"] = serde_json::json!({"kind": 1});
        let e = results_from_json(&v.to_string(), "e.json").unwrap_err();
        assert!(e.to_string().contains("at `summary.segmentation`"), "{e}");
    }

    #[test]
    fn results_carry_their_format_and_another_format_is_refused() {
        let json = CampaignReport::default().to_json();
        assert!(
            json.starts_with("{\n  \"format\": \"chainrig-results/1\","),
            "{json}"
        );
        assert_eq!(
            results_from_json(&json, "a.json").unwrap().format,
            RESULTS_FORMAT
        );
        let e = results_from_json(
            &json.replace("chainrig-results/1", "chainrig-results/9"),
            "b.json",
        )
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "b.json: not a chainrig results.json (what `chainrig replay --out` writes): at `format`: \
             expected \"chainrig-results/1\", found \"chainrig-results/9\" (a results.json of another version)"
        );
        // Files written before the field existed still read.
        let mut v: Value = serde_json::from_str(&json).unwrap();
        v.as_object_mut().unwrap().remove("format");
        assert_eq!(
            results_from_json(&v.to_string(), "c.json").unwrap().format,
            ""
        );
    }

    #[test]
    fn unknown_input_kinds_are_refused() {
        let e = load_campaign(Path::new("campaign.csv"), None, 1).unwrap_err();
        assert_eq!(
            e.to_string(),
            "campaign.csv: expected a results.json or an .mcap recording, found extension 'csv'"
        );
        let e = load_campaign(Path::new("/nonexistent/results.json"), None, 1).unwrap_err();
        assert!(
            e.to_string()
                .starts_with("/nonexistent/results.json: cannot read"),
            "{e}"
        );
    }
}
