//! Print the layout of every ipc-schemas message as JSON, for checking other
//! language mirrors (clients/python/tests/test_layout.py runs this):
//!
//! ```text
//! cargo run --quiet -p teleopd-client --example schema_layouts
//! ```
//!
//! Output: `{"schema_version", "constants", "types": [{"name", "type_name",
//! "size", "align", "fields": [[name, offset], ...]}], "joint_names": {spec:
//! {"state": [...], "command": [...]}}, "services": {...}}`.

// iceoryx2 marks `ZeroCopySend::type_name` unsafe (a wrong name would let
// mismatched types share a service). Reading the name is harmless; this
// example is the only place in the client that needs `unsafe`.
#![allow(unsafe_code)]

use serde_json::{Value, json};
use teleopd_client::schemas::{self, layouts};
use teleopd_client::{
    HandCommand, HandLandmarks, HandState, Header, JointTargets, LatencySummary, Name, Registers,
    StageStatus, WristPose, ZeroCopySend, command_joint_names, service, state_joint_names,
};

fn type_name<T: ZeroCopySend>() -> &'static str {
    // SAFETY: only reads the static name iceoryx2 matches payload types by.
    unsafe { <T as ZeroCopySend>::type_name() }
}

fn iceoryx2_type_name(layout_name: &str) -> &'static str {
    match layout_name {
        "Header" => type_name::<Header>(),
        "HandLandmarks" => type_name::<HandLandmarks>(),
        "WristPose" => type_name::<WristPose>(),
        "JointTargets" => type_name::<JointTargets>(),
        "Registers" => type_name::<Registers>(),
        "HandCommand" => type_name::<HandCommand>(),
        "HandState" => type_name::<HandState>(),
        "LatencySummary" => type_name::<LatencySummary>(),
        "StageStatus" => type_name::<StageStatus>(),
        "HandImageLandmarks" => type_name::<schemas::HandImageLandmarks>(),
        "JointPrediction" => type_name::<schemas::JointPrediction>(),
        "FrameHeader" => type_name::<schemas::FrameHeader>(),
        "Name" => type_name::<Name>(),
        other => panic!("schema_layouts: add {other} to the type-name table"),
    }
}

fn main() {
    // Every registered message, and the camera frames' user header (not a
    // message of its own: it heads a `[u8]` payload).
    let mut all = layouts::all();
    for l in layouts::of::<schemas::FrameHeader>() {
        if !all.iter().any(|a| a.type_name == l.type_name) {
            all.push(l);
        }
    }
    let mut types: Vec<Value> = all
        .iter()
        .map(|l| {
            json!({
                "name": l.type_name,
                "type_name": iceoryx2_type_name(l.type_name),
                "size": l.size,
                "align": l.align,
                "fields": l.fields.iter().map(|(f, o)| json!([f, o])).collect::<Vec<_>>(),
            })
        })
        .collect();
    // `Name` has no entry in `layouts::all()`; it is a plain byte array.
    types.push(json!({
        "name": "Name",
        "type_name": iceoryx2_type_name("Name"),
        "size": std::mem::size_of::<Name>(),
        "align": std::mem::align_of::<Name>(),
        "fields": [["bytes", std::mem::offset_of!(Name, bytes)]],
    }));
    let mut joint_names = serde_json::Map::new();
    for spec in [
        "shadow_right",
        "shadow_left",
        "inspire_right",
        "inspire_left",
    ] {
        joint_names.insert(
            spec.to_string(),
            json!({
                "state": state_joint_names(spec).expect("shipped spec"),
                "command": command_joint_names(spec).expect("shipped spec"),
            }),
        );
    }
    let out = json!({
        "schema_version": schemas::SCHEMA_VERSION,
        "constants": {
            "MAX_JOINTS": schemas::MAX_JOINTS,
            "MAX_ACTUATORS": schemas::MAX_ACTUATORS,
            "LANDMARKS": schemas::LANDMARKS,
            "NAME_LEN": schemas::NAME_LEN,
            "STAGE_COUNTERS": schemas::STAGE_COUNTERS,
        },
        "types": types,
        "joint_names": joint_names,
        "services": {
            "landmarks": service::landmarks("right"),
            "wrist_pose": service::wrist_pose("right"),
            "targets": service::targets("right", "shadow"),
            "command": service::command("right", "shadow"),
            "state": service::state("right", "shadow"),
            "predicted": service::predicted("right", "shadow"),
            "stage_status": service::stage_status("hand-shadow_right"),
            "camera_frames": service::camera_frames("front"),
            "camera_hands": service::camera_hands("front"),
        },
    });
    println!("{}", serde_json::to_string_pretty(&out).expect("JSON"));
}
