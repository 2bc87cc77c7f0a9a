//! The Foxglove message types hoi-gpu writes, as serde structs for JSON message encoding, and the
//! `jsonschema` schemas that describe them (written for this crate from the field lists of
//! Foxglove's published `foxglove.SceneUpdate` and `foxglove.Log` schemas; enums are integers,
//! times are `{sec, nsec}`).

use glam::{Quat, Vec3};
use serde::Serialize;
use serde_json::{json, Value};

/// Schema name of a 3D scene update (shown by Foxglove's 3D panel).
pub const SCENE_UPDATE: &str = "foxglove.SceneUpdate";
/// Schema name of a log line (shown by Foxglove's Log panel).
pub const LOG: &str = "foxglove.Log";
/// Schema name of a scalar sample (plot `/curves/<name>.value` in Foxglove's Plot panel).
pub const SCALAR: &str = "hoi_gpu.Scalar";

/// A timestamp as Foxglove's JSON encoding writes it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Time {
    pub sec: u32,
    pub nsec: u32,
}

impl Time {
    /// Splits nanoseconds into seconds and nanoseconds; times past year 2106 saturate.
    pub fn from_ns(t_ns: u64) -> Time {
        Time { sec: u32::try_from(t_ns / 1_000_000_000).unwrap_or(u32::MAX), nsec: (t_ns % 1_000_000_000) as u32 }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

impl From<Vec3> for Vector3 {
    fn from(v: Vec3) -> Self {
        Vector3 { x: v.x as f64, y: v.y as f64, z: v.z as f64 }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

impl From<Quat> for Quaternion {
    fn from(q: Quat) -> Self {
        Quaternion { x: q.x as f64, y: q.y as f64, z: q.z as f64, w: q.w as f64 }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Pose {
    pub position: Vector3,
    pub orientation: Quaternion,
}

impl Pose {
    pub fn new(position: Vec3, orientation: Quat) -> Pose {
        Pose { position: position.into(), orientation: orientation.into() }
    }

    pub fn identity() -> Pose {
        Pose::new(Vec3::ZERO, Quat::IDENTITY)
    }
}

/// RGBA colour, each channel in 0..1.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Color {
    pub r: f64,
    pub g: f64,
    pub b: f64,
    pub a: f64,
}

impl Color {
    pub fn rgba(c: [f32; 4]) -> Color {
        Color { r: c[0] as f64, g: c[1] as f64, b: c[2] as f64, a: c[3] as f64 }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SpherePrimitive {
    pub pose: Pose,
    /// Diameters along x, y, z (m).
    pub size: Vector3,
    pub color: Color,
}

/// `foxglove.LineType`: 0 LINE_STRIP, 1 LINE_LOOP, 2 LINE_LIST.
pub const LINE_LIST: u8 = 2;

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LinePrimitive {
    #[serde(rename = "type")]
    pub kind: u8,
    pub pose: Pose,
    /// Width in metres (scale_invariant = false).
    pub thickness: f64,
    pub scale_invariant: bool,
    pub points: Vec<Vector3>,
    pub color: Color,
    /// Per-point colours; empty means `color` for all.
    pub colors: Vec<Color>,
    pub indices: Vec<u32>,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TriangleListPrimitive {
    pub pose: Pose,
    pub points: Vec<Vector3>,
    pub color: Color,
    pub colors: Vec<Color>,
    /// Three indices into `points` per triangle.
    pub indices: Vec<u32>,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TextPrimitive {
    pub pose: Pose,
    pub billboard: bool,
    /// Pixels when scale_invariant, else metres.
    pub font_size: f64,
    pub scale_invariant: bool,
    pub color: Color,
    pub text: String,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct KeyValuePair {
    pub key: String,
    pub value: String,
}

/// One named object of a scene. Primitive kinds hoi-gpu does not draw are written as empty lists
/// so every field of the schema is present.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SceneEntity {
    pub timestamp: Time,
    pub frame_id: String,
    pub id: String,
    /// Zero: shown until replaced by the entity with the same id.
    pub lifetime: Time,
    pub frame_locked: bool,
    pub metadata: Vec<KeyValuePair>,
    pub arrows: Vec<Value>,
    pub cubes: Vec<Value>,
    pub spheres: Vec<SpherePrimitive>,
    pub cylinders: Vec<Value>,
    pub lines: Vec<LinePrimitive>,
    pub triangles: Vec<TriangleListPrimitive>,
    pub texts: Vec<TextPrimitive>,
    pub models: Vec<Value>,
}

impl SceneEntity {
    /// An empty entity in `frame_id`; the writer sets the timestamp.
    pub fn new(id: &str, frame_id: &str) -> SceneEntity {
        SceneEntity {
            timestamp: Time { sec: 0, nsec: 0 },
            frame_id: frame_id.to_string(),
            id: id.to_string(),
            lifetime: Time { sec: 0, nsec: 0 },
            frame_locked: false,
            metadata: Vec::new(),
            arrows: Vec::new(),
            cubes: Vec::new(),
            spheres: Vec::new(),
            cylinders: Vec::new(),
            lines: Vec::new(),
            triangles: Vec::new(),
            texts: Vec::new(),
            models: Vec::new(),
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SceneEntityDeletion {
    pub timestamp: Time,
    #[serde(rename = "type")]
    pub kind: u8,
    pub id: String,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SceneUpdate {
    pub deletions: Vec<SceneEntityDeletion>,
    pub entities: Vec<SceneEntity>,
}

/// `foxglove.LogLevel`: 1 DEBUG, 2 INFO, 3 WARNING, 4 ERROR, 5 FATAL.
pub const LOG_INFO: u8 = 2;

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Log {
    pub timestamp: Time,
    pub level: u8,
    pub message: String,
    pub name: String,
    pub file: String,
    pub line: u32,
}

/// A scalar sample for curves (losses, rewards, metrics).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Scalar {
    pub value: f64,
}

fn number(description: &str) -> Value {
    json!({"type": "number", "description": description})
}

fn object(title: &str, description: &str, properties: Value) -> Value {
    json!({"title": title, "description": description, "type": "object", "properties": properties})
}

fn time_schema(title: &str) -> Value {
    object(title, "Seconds and nanoseconds", json!({
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
    }))
}

fn vector3_schema(description: &str) -> Value {
    object("foxglove.Vector3", description, json!({
        "x": number("x coordinate"), "y": number("y coordinate"), "z": number("z coordinate"),
    }))
}

fn point3_schema() -> Value {
    object("foxglove.Point3", "A point in 3D space", json!({
        "x": number("x coordinate"), "y": number("y coordinate"), "z": number("z coordinate"),
    }))
}

fn pose_schema() -> Value {
    object("foxglove.Pose", "Position and orientation relative to the entity's frame", json!({
        "position": vector3_schema("Position (m)"),
        "orientation": object("foxglove.Quaternion", "Unit quaternion", json!({
            "x": number("x"), "y": number("y"), "z": number("z"), "w": number("w"),
        })),
    }))
}

fn color_schema(description: &str) -> Value {
    object("foxglove.Color", description, json!({
        "r": number("Red, 0-1"), "g": number("Green, 0-1"), "b": number("Blue, 0-1"), "a": number("Alpha, 0-1"),
    }))
}

fn array_of(items: Value, description: &str) -> Value {
    json!({"type": "array", "items": items, "description": description})
}

fn any_objects(description: &str) -> Value {
    array_of(json!({"type": "object"}), description)
}

fn enum_schema(title: &str, values: &[(&str, u8)]) -> Value {
    let one_of: Vec<Value> = values.iter().map(|(name, v)| json!({"title": name, "const": v})).collect();
    json!({"title": title, "oneOf": one_of})
}

fn sphere_schema() -> Value {
    object("foxglove.SpherePrimitive", "A sphere or ellipsoid", json!({
        "pose": pose_schema(),
        "size": vector3_schema("Diameters along x, y, z (m)"),
        "color": color_schema("Colour"),
    }))
}

fn line_schema() -> Value {
    object("foxglove.LinePrimitive", "Lines between points", json!({
        "type": enum_schema("foxglove.LineType", &[("LINE_STRIP", 0), ("LINE_LOOP", 1), ("LINE_LIST", LINE_LIST)]),
        "pose": pose_schema(),
        "thickness": number("Line width"),
        "scale_invariant": {"type": "boolean", "description": "Thickness in pixels instead of metres"},
        "points": array_of(point3_schema(), "Points"),
        "color": color_schema("Colour of all points when `colors` is empty"),
        "colors": array_of(color_schema("Colour"), "Per-point colours"),
        "indices": array_of(json!({"type": "integer", "minimum": 0}), "Indices into points; empty for none"),
    }))
}

fn triangles_schema() -> Value {
    object("foxglove.TriangleListPrimitive", "A triangle mesh, three indices per triangle", json!({
        "pose": pose_schema(),
        "points": array_of(point3_schema(), "Vertices"),
        "color": color_schema("Colour of all vertices when `colors` is empty"),
        "colors": array_of(color_schema("Colour"), "Per-vertex colours"),
        "indices": array_of(json!({"type": "integer", "minimum": 0}), "Indices into points; empty for none"),
    }))
}

fn text_schema() -> Value {
    object("foxglove.TextPrimitive", "A text label", json!({
        "pose": pose_schema(),
        "billboard": {"type": "boolean"},
        "font_size": number("Font size"),
        "scale_invariant": {"type": "boolean"},
        "color": color_schema("Colour"),
        "text": {"type": "string"},
    }))
}

fn entity_schema() -> Value {
    object("foxglove.SceneEntity", "A visual element in a 3D scene", json!({
        "timestamp": time_schema("time"),
        "frame_id": {"type": "string", "description": "Frame of reference"},
        "id": {"type": "string", "description": "Identifier; a later entity with the same id replaces it"},
        "lifetime": time_schema("duration"),
        "frame_locked": {"type": "boolean"},
        "metadata": array_of(object("foxglove.KeyValuePair", "Key and value", json!({
            "key": {"type": "string"}, "value": {"type": "string"},
        })), "Extra data"),
        "arrows": any_objects("Arrow primitives (unused by hoi-gpu)"),
        "cubes": any_objects("Cube primitives (unused by hoi-gpu)"),
        "spheres": array_of(sphere_schema(), "Sphere primitives"),
        "cylinders": any_objects("Cylinder primitives (unused by hoi-gpu)"),
        "lines": array_of(line_schema(), "Line primitives"),
        "triangles": array_of(triangles_schema(), "Triangle list primitives"),
        "texts": array_of(text_schema(), "Text primitives"),
        "models": any_objects("Model primitives (unused by hoi-gpu)"),
    }))
}

/// JSON schema of `foxglove.SceneUpdate`.
pub fn scene_update_schema() -> Value {
    let mut s = object(SCENE_UPDATE, "Entities to add or replace in a 3D scene, and entities to delete", json!({
        "deletions": array_of(object("foxglove.SceneEntityDeletion", "Deletion of entities", json!({
            "timestamp": time_schema("time"),
            "type": enum_schema("foxglove.SceneEntityDeletionType", &[("MATCHING_ID", 0), ("ALL", 1)]),
            "id": {"type": "string"},
        })), "Entities to delete"),
        "entities": array_of(entity_schema(), "Entities to add or replace"),
    }));
    s["$comment"] = json!("Written by hoi-gpu for JSON message encoding");
    s
}

/// JSON schema of `foxglove.Log`.
pub fn log_schema() -> Value {
    object(LOG, "A log message", json!({
        "timestamp": time_schema("time"),
        "level": enum_schema("foxglove.LogLevel", &[("UNKNOWN", 0), ("DEBUG", 1), ("INFO", LOG_INFO), ("WARNING", 3), ("ERROR", 4), ("FATAL", 5)]),
        "message": {"type": "string"},
        "name": {"type": "string", "description": "Process or node name"},
        "file": {"type": "string"},
        "line": {"type": "integer", "minimum": 0},
    }))
}

/// JSON schema of a scalar sample.
pub fn scalar_schema() -> Value {
    object(SCALAR, "One sample of a named curve", json!({"value": number("Sample value")}))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every property a serialised message has must be declared by its schema, recursively.
    fn assert_declared(msg: &Value, schema: &Value, path: &str) {
        match msg {
            Value::Object(fields) => {
                let props = schema["properties"].as_object().unwrap_or_else(|| panic!("{path}: schema has no properties"));
                for (k, v) in fields {
                    let sub = props.get(k).unwrap_or_else(|| panic!("{path}.{k} not in schema"));
                    assert_declared(v, sub, &format!("{path}.{k}"));
                }
            }
            Value::Array(items) => {
                for v in items {
                    assert_declared(v, &schema["items"], path);
                }
            }
            _ => {}
        }
    }

    #[test]
    fn scene_update_fields_match_schema() {
        let mut e = SceneEntity::new("body", "world");
        e.spheres.push(SpherePrimitive { pose: Pose::identity(), size: Vec3::splat(0.1).into(), color: Color::rgba([1.0; 4]) });
        e.lines.push(LinePrimitive {
            kind: LINE_LIST, pose: Pose::identity(), thickness: 0.02, scale_invariant: false,
            points: vec![Vec3::ZERO.into(), Vec3::X.into()], color: Color::rgba([0.0, 0.0, 0.0, 1.0]),
            colors: vec![], indices: vec![],
        });
        e.triangles.push(TriangleListPrimitive {
            pose: Pose::identity(), points: vec![Vec3::ZERO.into(); 3], color: Color::rgba([1.0; 4]), colors: vec![], indices: vec![0, 1, 2],
        });
        e.texts.push(TextPrimitive { pose: Pose::identity(), billboard: true, font_size: 12.0, scale_invariant: true, color: Color::rgba([1.0; 4]), text: "hi".into() });
        e.metadata.push(KeyValuePair { key: "k".into(), value: "v".into() });
        let msg = serde_json::to_value(SceneUpdate { deletions: vec![], entities: vec![e] }).expect("serialise");
        assert_declared(&msg, &scene_update_schema(), "SceneUpdate");
        assert_eq!(msg["entities"][0]["lines"][0]["type"], 2);
        let log = serde_json::to_value(Log { timestamp: Time::from_ns(1), level: LOG_INFO, message: "m".into(), name: "n".into(), file: String::new(), line: 0 }).expect("serialise");
        assert_declared(&log, &log_schema(), "Log");
        assert_declared(&serde_json::to_value(Scalar { value: 1.0 }).expect("serialise"), &scalar_schema(), "Scalar");
    }

    #[test]
    fn time_splits_nanoseconds() {
        assert_eq!(Time::from_ns(3_250_000_001), Time { sec: 3, nsec: 250_000_001 });
        assert_eq!(Time::from_ns(u64::MAX).sec, u32::MAX);
    }
}
