//! JSON Schemas generated from the Rust types a channel's messages are
//! serialised from (`schemars`), so that a schema cannot name a field its
//! messages lack, nor lack one they carry. Doc comments become the
//! descriptions, with their units.
//!
//! The types are closed: every object gets `additionalProperties: false`,
//! or `unevaluatedProperties: false` where its properties are spread over
//! `oneOf` branches (an event's `t_ns` beside its variant's fields), so a
//! message that carries a field its type does not declare fails validation.

use schemars::JsonSchema;
use schemars::generate::SchemaSettings;
use serde_json::Value;

/// The keywords whose branches share their parent's object.
const BRANCHES: [&str; 3] = ["oneOf", "anyOf", "allOf"];

/// `T`'s JSON Schema (draft 2020-12) for what serialising a `T` writes,
/// subschemas inlined (Foxglove reads the schema to offer plot paths and
/// does not follow `$ref`), every object closed, under `title`.
pub fn json_schema_for<T: JsonSchema>(title: &str) -> Value {
    let settings = SchemaSettings::draft2020_12()
        .for_serialize()
        .with(|s| s.inline_subschemas = true);
    let mut schema = settings
        .into_generator()
        .into_root_schema_for::<T>()
        .to_value();
    close(&mut schema, false);
    unwrap_descriptions(&mut schema);
    if let Some(o) = schema.as_object_mut() {
        o.insert("title".into(), title.into());
    }
    schema
}

/// [`json_schema_for`] as the text recordings carry and `docs/schemas/`
/// publishes.
pub fn json_schema_text<T: JsonSchema>(title: &str) -> String {
    schema_text(&json_schema_for::<T>(title))
}

/// A schema as the text recordings carry.
pub fn schema_text(schema: &Value) -> String {
    serde_json::to_string_pretty(schema).expect("a schema prints")
}

/// Also `null` wherever a number may stand: serde_json writes a float that
/// is not finite (a degenerate run's ratio) as `null`, JSON having no NaN.
pub fn numbers_may_be_null(schema: &mut Value) {
    match schema {
        Value::Object(o) => {
            if o.get("type").and_then(Value::as_str) == Some("number") {
                o.insert("type".into(), serde_json::json!(["number", "null"]));
            }
            for v in o.values_mut() {
                numbers_may_be_null(v);
            }
        }
        Value::Array(a) => a.iter_mut().for_each(numbers_may_be_null),
        _ => {}
    }
}

/// Doc comments' lines joined: a description is read as one paragraph
/// (Foxglove shows it as a tooltip), not at the source's line width.
fn unwrap_descriptions(v: &mut Value) {
    match v {
        Value::Object(o) => {
            for (k, x) in o.iter_mut() {
                match x {
                    Value::String(d) if k == "description" => {
                        *d = d
                            .split("\n\n")
                            .map(|p| p.split_whitespace().collect::<Vec<_>>().join(" "))
                            .collect::<Vec<_>>()
                            .join("\n\n");
                    }
                    _ => unwrap_descriptions(x),
                }
            }
        }
        Value::Array(a) => a.iter_mut().for_each(unwrap_descriptions),
        _ => {}
    }
}

/// Closes every object schema under `v`. `shared` says that `v` is a
/// branch of an object that closes itself over its branches (a branch
/// closed on its own would refuse its parent's properties).
fn close(v: &mut Value, shared: bool) {
    let Some(o) = v.as_object_mut() else {
        return;
    };
    let object = o.contains_key("properties");
    let branched = BRANCHES.iter().any(|k| o.contains_key(*k));
    if object && !shared {
        let key = if branched {
            "unevaluatedProperties"
        } else {
            "additionalProperties"
        };
        o.entry(key).or_insert(Value::Bool(false));
    }
    if let Some(Value::Object(props)) = o.get_mut("properties") {
        props.values_mut().for_each(|p| close(p, false));
    }
    if let Some(items) = o.get_mut("items") {
        close(items, false);
    }
    for k in BRANCHES {
        if let Some(Value::Array(bs)) = o.get_mut(k) {
            bs.iter_mut().for_each(|b| close(b, object || shared));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Serialize;

    /// A flattened, internally tagged enum, as `/rig/events` has.
    #[derive(Serialize, JsonSchema)]
    #[allow(dead_code)]
    struct Timed {
        /// When, ns.
        t_ns: u64,
        #[serde(flatten)]
        what: What,
    }

    #[derive(Serialize, JsonSchema)]
    #[serde(tag = "type", rename_all = "snake_case")]
    #[allow(dead_code)]
    enum What {
        /// Speed.
        Speed {
            /// The speed, rpm.
            speed_rpm: f64,
            /// Where.
            at: Inner,
        },
        /// Stopped, the drive
        /// disabled: one paragraph.
        Stop,
    }

    #[derive(Serialize, JsonSchema)]
    #[allow(dead_code)]
    struct Inner {
        x: Option<f64>,
    }

    #[test]
    fn objects_are_closed_and_branches_share_their_parent() {
        let s = json_schema_for::<Timed>("t");
        assert_eq!(s["title"], "t");
        assert_eq!(s["unevaluatedProperties"], false, "{s:#}");
        assert!(s.get("additionalProperties").is_none(), "{s:#}");
        let branches = s["oneOf"].as_array().unwrap();
        assert_eq!(branches.len(), 2);
        for b in branches {
            assert!(b.get("additionalProperties").is_none(), "{b:#}");
        }
        let at = &branches[0]["properties"]["at"];
        assert_eq!(at["additionalProperties"], false, "{at:#}");
        // Serialised, an Option is always there (as null).
        assert_eq!(at["required"], serde_json::json!(["x"]));
        assert_eq!(
            branches[0]["properties"]["speed_rpm"]["description"],
            "The speed, rpm."
        );
        assert_eq!(
            branches[1]["description"],
            "Stopped, the drive disabled: one paragraph."
        );
    }

    #[test]
    fn numbers_may_be_null_where_asked() {
        let mut s = json_schema_for::<Timed>("t");
        numbers_may_be_null(&mut s);
        let b = &s["oneOf"][0]["properties"];
        assert_eq!(
            b["speed_rpm"]["type"],
            serde_json::json!(["number", "null"])
        );
        assert_eq!(
            b["at"]["properties"]["x"]["type"],
            serde_json::json!(["number", "null"])
        );
        assert_eq!(s["properties"]["t_ns"]["type"], "integer");
    }
}
