//! Foxglove message types, serialised as Foxglove's JSON encoding expects (field names exactly
//! as Foxglove's published schemas define them; times as `{sec, nsec}`; bytes as base64), and
//! the JSON Schema documents written into the file for each of them.
//!
//! Field lists follow Foxglove's current definitions (ImageAnnotations and its annotations
//! carry `timestamp` and `metadata`; viewers that predate them ignore them). Only the types the
//! recorder writes are here: `foxglove.RawImage`, `foxglove.CompressedImage`,
//! `foxglove.ImageAnnotations` (with `CircleAnnotation`, `PointsAnnotation`, `TextAnnotation`),
//! `foxglove.PoseInFrame` and `foxglove.FrameTransform`.

use base64::Engine;
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};

/// `foxglove.Time`-style timestamp.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Time {
    pub sec: u32,
    pub nsec: u32,
}

impl Time {
    /// From seconds on the recording's clock; negative or non-finite times clamp to 0.
    pub fn from_secs(t: f64) -> Self {
        Self::from_nanos(nanos(t))
    }

    pub fn from_nanos(ns: u64) -> Self {
        Self {
            sec: (ns / 1_000_000_000).min(u64::from(u32::MAX)) as u32,
            nsec: (ns % 1_000_000_000) as u32,
        }
    }
}

/// Seconds to integer nanoseconds (the MCAP log time); negative or non-finite clamp to 0.
pub fn nanos(t: f64) -> u64 {
    if t.is_finite() && t > 0.0 {
        (t * 1e9).round() as u64
    } else {
        0
    }
}

/// Bytes as a base64 string (Foxglove's JSON encoding of `bytes`).
mod b64 {
    use super::Engine;
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &[u8], s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&base64::engine::general_purpose::STANDARD.encode(v))
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<u8>, D::Error> {
        let s = String::deserialize(d)?;
        base64::engine::general_purpose::STANDARD
            .decode(s.as_bytes())
            .map_err(serde::de::Error::custom)
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RawImage {
    pub timestamp: Time,
    pub frame_id: String,
    pub width: u32,
    pub height: u32,
    /// `mono8`, `rgb8`, ... (Foxglove's list).
    pub encoding: String,
    /// Bytes per row.
    pub step: u32,
    #[serde(with = "b64")]
    pub data: Vec<u8>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CompressedImage {
    pub timestamp: Time,
    pub frame_id: String,
    #[serde(with = "b64")]
    pub data: Vec<u8>,
    /// `png`, `jpeg` or `webp`.
    pub format: String,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Point2 {
    pub x: f64,
    pub y: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Color {
    pub r: f64,
    pub g: f64,
    pub b: f64,
    pub a: f64,
}

impl Color {
    pub const GREEN: Color = Color {
        r: 0.0,
        g: 1.0,
        b: 0.0,
        a: 1.0,
    };
    pub const RED: Color = Color {
        r: 1.0,
        g: 0.0,
        b: 0.0,
        a: 1.0,
    };
    pub const CLEAR: Color = Color {
        r: 0.0,
        g: 0.0,
        b: 0.0,
        a: 0.0,
    };
    pub const WHITE: Color = Color {
        r: 1.0,
        g: 1.0,
        b: 1.0,
        a: 1.0,
    };
}

/// `foxglove.KeyValuePair`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct KeyValuePair {
    pub key: String,
    pub value: String,
}

impl KeyValuePair {
    pub fn new(key: &str, value: impl Into<String>) -> Self {
        Self {
            key: key.to_string(),
            value: value.into(),
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CircleAnnotation {
    pub timestamp: Time,
    pub position: Point2,
    pub diameter: f64,
    pub thickness: f64,
    pub fill_color: Color,
    pub outline_color: Color,
    pub metadata: Vec<KeyValuePair>,
}

/// `foxglove.PointsAnnotationType`: 0 unknown, 1 points, 2 line loop, 3 line strip, 4 line list.
pub const POINTS_LINE_LOOP: u8 = 2;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PointsAnnotation {
    pub timestamp: Time,
    #[serde(rename = "type")]
    pub kind: u8,
    pub points: Vec<Point2>,
    pub outline_color: Color,
    pub outline_colors: Vec<Color>,
    pub fill_color: Color,
    pub thickness: f64,
    pub metadata: Vec<KeyValuePair>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TextAnnotation {
    pub timestamp: Time,
    pub position: Point2,
    pub text: String,
    pub font_size: f64,
    pub text_color: Color,
    pub background_color: Color,
    pub metadata: Vec<KeyValuePair>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ImageAnnotations {
    pub timestamp: Time,
    pub circles: Vec<CircleAnnotation>,
    pub points: Vec<PointsAnnotation>,
    pub texts: Vec<TextAnnotation>,
    pub metadata: Vec<KeyValuePair>,
}

impl ImageAnnotations {
    pub fn empty(timestamp: Time) -> Self {
        Self {
            timestamp,
            circles: vec![],
            points: vec![],
            texts: vec![],
            metadata: vec![],
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    pub position: Vector3,
    pub orientation: Quaternion,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PoseInFrame {
    pub timestamp: Time,
    pub frame_id: String,
    pub pose: Pose,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrameTransform {
    pub timestamp: Time,
    pub parent_frame_id: String,
    pub child_frame_id: String,
    pub translation: Vector3,
    pub rotation: Quaternion,
}

impl From<&nalgebra::UnitQuaternion<f64>> for Quaternion {
    fn from(q: &nalgebra::UnitQuaternion<f64>) -> Self {
        Self {
            x: q.i,
            y: q.j,
            z: q.k,
            w: q.w,
        }
    }
}

// JSON Schema documents (draft 2020-12), one per type, as Foxglove's `jsonschema` schema
// encoding expects.

fn time_schema() -> Value {
    json!({
        "type": "object",
        "title": "time",
        "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}
    })
}

fn number() -> Value {
    json!({"type": "number"})
}

fn object(title: &str, fields: &[(&str, Value)]) -> Value {
    let props: serde_json::Map<String, Value> = fields.iter().map(|(k, v)| (k.to_string(), v.clone())).collect();
    json!({"type": "object", "title": title, "properties": props})
}

fn point2() -> Value {
    object("foxglove.Point2", &[("x", number()), ("y", number())])
}

fn color() -> Value {
    object(
        "foxglove.Color",
        &[("r", number()), ("g", number()), ("b", number()), ("a", number())],
    )
}

fn vector3() -> Value {
    object("foxglove.Vector3", &[("x", number()), ("y", number()), ("z", number())])
}

fn quaternion() -> Value {
    object(
        "foxglove.Quaternion",
        &[("x", number()), ("y", number()), ("z", number()), ("w", number())],
    )
}

fn key_values() -> Value {
    array(object("foxglove.KeyValuePair", &[("key", string()), ("value", string())]))
}

fn string() -> Value {
    json!({"type": "string"})
}

fn bytes() -> Value {
    json!({"type": "string", "contentEncoding": "base64"})
}

fn integer() -> Value {
    json!({"type": "integer", "minimum": 0})
}

fn array(items: Value) -> Value {
    json!({"type": "array", "items": items})
}

/// The Foxglove schemas the recorder writes, by schema name.
pub const FOXGLOVE_SCHEMAS: [&str; 5] = [
    "foxglove.RawImage",
    "foxglove.CompressedImage",
    "foxglove.ImageAnnotations",
    "foxglove.PoseInFrame",
    "foxglove.FrameTransform",
];

/// The JSON Schema for a Foxglove schema name; None for a name not in [`FOXGLOVE_SCHEMAS`].
pub fn foxglove_json_schema(name: &str) -> Option<Value> {
    let time = time_schema;
    Some(match name {
        "foxglove.RawImage" => object(
            name,
            &[
                ("timestamp", time()),
                ("frame_id", string()),
                ("width", integer()),
                ("height", integer()),
                ("encoding", string()),
                ("step", integer()),
                ("data", bytes()),
            ],
        ),
        "foxglove.CompressedImage" => object(
            name,
            &[
                ("timestamp", time()),
                ("frame_id", string()),
                ("data", bytes()),
                ("format", string()),
            ],
        ),
        "foxglove.ImageAnnotations" => {
            let circle = object(
                "foxglove.CircleAnnotation",
                &[
                    ("timestamp", time()),
                    ("position", point2()),
                    ("diameter", number()),
                    ("thickness", number()),
                    ("fill_color", color()),
                    ("outline_color", color()),
                    ("metadata", key_values()),
                ],
            );
            let points = object(
                "foxglove.PointsAnnotation",
                &[
                    ("timestamp", time()),
                    (
                        "type",
                        json!({"title": "foxglove.PointsAnnotationType", "oneOf": [
                            {"title": "UNKNOWN", "const": 0}, {"title": "POINTS", "const": 1},
                            {"title": "LINE_LOOP", "const": 2}, {"title": "LINE_STRIP", "const": 3},
                            {"title": "LINE_LIST", "const": 4}]}),
                    ),
                    ("points", array(point2())),
                    ("outline_color", color()),
                    ("outline_colors", array(color())),
                    ("fill_color", color()),
                    ("thickness", number()),
                    ("metadata", key_values()),
                ],
            );
            let text = object(
                "foxglove.TextAnnotation",
                &[
                    ("timestamp", time()),
                    ("position", point2()),
                    ("text", string()),
                    ("font_size", number()),
                    ("text_color", color()),
                    ("background_color", color()),
                    ("metadata", key_values()),
                ],
            );
            object(
                name,
                &[
                    ("timestamp", time()),
                    ("circles", array(circle)),
                    ("points", array(points)),
                    ("texts", array(text)),
                    ("metadata", key_values()),
                ],
            )
        }
        "foxglove.PoseInFrame" => {
            let pose = object("foxglove.Pose", &[("position", vector3()), ("orientation", quaternion())]);
            object(name, &[("timestamp", time()), ("frame_id", string()), ("pose", pose)])
        }
        "foxglove.FrameTransform" => object(
            name,
            &[
                ("timestamp", time()),
                ("parent_frame_id", string()),
                ("child_frame_id", string()),
                ("translation", vector3()),
                ("rotation", quaternion()),
            ],
        ),
        _ => return None,
    })
}

/// A minimal JSON Schema for MinNav's own JSON messages (an object with a title): enough for
/// Foxglove to show them as a tree.
pub fn minnav_json_schema(name: &str) -> Value {
    json!({"type": "object", "title": name})
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeSet;

    fn keys(v: &Value) -> BTreeSet<String> {
        v.as_object().expect("object").keys().cloned().collect()
    }

    fn set(xs: &[&str]) -> BTreeSet<String> {
        xs.iter().map(|s| s.to_string()).collect()
    }

    /// Checks that a serialised message has exactly the schema's properties, recursively.
    fn matches_schema(msg: &Value, schema: &Value, path: &str) {
        match schema.get("type").and_then(Value::as_str) {
            Some("object") => {
                let props = schema["properties"].as_object().expect("properties");
                let want: BTreeSet<String> = props.keys().cloned().collect();
                assert_eq!(keys(msg), want, "fields of {path}");
                for (k, s) in props {
                    matches_schema(&msg[k], s, &format!("{path}.{k}"));
                }
            }
            Some("array") => {
                for (i, m) in msg.as_array().expect("array").iter().enumerate() {
                    matches_schema(m, &schema["items"], &format!("{path}[{i}]"));
                }
            }
            Some("integer") => assert!(msg.is_u64(), "{path} is an integer: {msg}"),
            Some("number") => assert!(msg.is_number(), "{path} is a number: {msg}"),
            Some("string") => assert!(msg.is_string(), "{path} is a string: {msg}"),
            _ => assert!(msg.is_u64(), "{path} is an enum value: {msg}"),
        }
    }

    fn t() -> Time {
        Time::from_secs(1.25)
    }

    fn samples() -> Vec<(&'static str, Value)> {
        let p = Point2 { x: 1.0, y: 2.0 };
        let kv = vec![KeyValuePair::new("kind", "free_space")];
        let ann = ImageAnnotations {
            timestamp: t(),
            metadata: kv.clone(),
            circles: vec![CircleAnnotation {
                timestamp: t(),
                position: p,
                diameter: 4.0,
                thickness: 1.0,
                fill_color: Color::GREEN,
                outline_color: Color::GREEN,
                metadata: kv.clone(),
            }],
            points: vec![PointsAnnotation {
                timestamp: t(),
                kind: POINTS_LINE_LOOP,
                points: vec![p, p],
                outline_color: Color::RED,
                outline_colors: vec![Color::RED],
                fill_color: Color::CLEAR,
                thickness: 1.0,
                metadata: kv.clone(),
            }],
            texts: vec![TextAnnotation {
                timestamp: t(),
                position: p,
                text: "explore".into(),
                font_size: 12.0,
                text_color: Color::WHITE,
                background_color: Color::CLEAR,
                metadata: kv.clone(),
            }],
        };
        let v = Vector3 { x: 1.0, y: 2.0, z: 3.0 };
        let q = Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        };
        vec![
            (
                "foxglove.RawImage",
                serde_json::to_value(RawImage {
                    timestamp: t(),
                    frame_id: "camera".into(),
                    width: 2,
                    height: 1,
                    encoding: "mono8".into(),
                    step: 2,
                    data: vec![0, 255],
                })
                .unwrap(),
            ),
            (
                "foxglove.CompressedImage",
                serde_json::to_value(CompressedImage {
                    timestamp: t(),
                    frame_id: "camera".into(),
                    data: vec![1, 2, 3],
                    format: "png".into(),
                })
                .unwrap(),
            ),
            ("foxglove.ImageAnnotations", serde_json::to_value(ann).unwrap()),
            (
                "foxglove.PoseInFrame",
                serde_json::to_value(PoseInFrame {
                    timestamp: t(),
                    frame_id: "world".into(),
                    pose: Pose {
                        position: v,
                        orientation: q,
                    },
                })
                .unwrap(),
            ),
            (
                "foxglove.FrameTransform",
                serde_json::to_value(FrameTransform {
                    timestamp: t(),
                    parent_frame_id: "world".into(),
                    child_frame_id: "base".into(),
                    translation: v,
                    rotation: q,
                })
                .unwrap(),
            ),
        ]
    }

    #[test]
    fn field_names_are_foxgloves() {
        // Top-level field lists as Foxglove's published schemas define them.
        let expected = [
            (
                "foxglove.RawImage",
                set(&["timestamp", "frame_id", "width", "height", "encoding", "step", "data"]),
            ),
            ("foxglove.CompressedImage", set(&["timestamp", "frame_id", "data", "format"])),
            (
                "foxglove.ImageAnnotations",
                set(&["timestamp", "circles", "points", "texts", "metadata"]),
            ),
            ("foxglove.PoseInFrame", set(&["timestamp", "frame_id", "pose"])),
            (
                "foxglove.FrameTransform",
                set(&["timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"]),
            ),
        ];
        let msgs = samples();
        for ((name, want), (mname, msg)) in expected.iter().zip(&msgs) {
            assert_eq!(name, mname);
            assert_eq!(&keys(msg), want, "{name}");
            let schema = foxglove_json_schema(name).unwrap();
            assert_eq!(schema["title"], *name);
            matches_schema(msg, &schema, name);
        }
        // Nested types.
        let ann = &msgs[2].1;
        assert_eq!(
            keys(&ann["circles"][0]),
            set(&[
                "timestamp",
                "position",
                "diameter",
                "thickness",
                "fill_color",
                "outline_color",
                "metadata"
            ])
        );
        assert_eq!(
            keys(&ann["points"][0]),
            set(&[
                "timestamp",
                "type",
                "points",
                "outline_color",
                "outline_colors",
                "fill_color",
                "thickness",
                "metadata"
            ])
        );
        assert_eq!(
            keys(&ann["texts"][0]),
            set(&[
                "timestamp",
                "position",
                "text",
                "font_size",
                "text_color",
                "background_color",
                "metadata"
            ])
        );
        assert_eq!(keys(&ann["circles"][0]["fill_color"]), set(&["r", "g", "b", "a"]));
        assert_eq!(keys(&ann["metadata"][0]), set(&["key", "value"]));
        assert_eq!(keys(&msgs[3].1["pose"]), set(&["position", "orientation"]));
        assert_eq!(keys(&msgs[3].1["pose"]["orientation"]), set(&["x", "y", "z", "w"]));
        assert_eq!(keys(&msgs[0].1["timestamp"]), set(&["sec", "nsec"]));
        assert_eq!(msgs[0].1["timestamp"], json!({"sec": 1, "nsec": 250_000_000}));
        assert!(foxglove_json_schema("foxglove.Nope").is_none());
    }

    #[test]
    fn bytes_are_base64_and_round_trip() {
        let img = RawImage {
            timestamp: t(),
            frame_id: String::new(),
            width: 3,
            height: 1,
            encoding: "mono8".into(),
            step: 3,
            data: vec![0, 1, 254],
        };
        let v = serde_json::to_value(&img).unwrap();
        assert_eq!(v["data"], "AAH+");
        let back: RawImage = serde_json::from_value(v).unwrap();
        assert_eq!(back, img);
    }

    #[test]
    fn times_split_into_seconds_and_nanoseconds() {
        assert_eq!(Time::from_secs(2.000_000_001), Time { sec: 2, nsec: 1 });
        assert_eq!(Time::from_secs(-1.0), Time { sec: 0, nsec: 0 });
        assert_eq!(Time::from_secs(f64::NAN), Time { sec: 0, nsec: 0 });
        assert_eq!(nanos(0.05), 50_000_000);
    }
}
