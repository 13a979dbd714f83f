//! The camera demo as a process (config/camera-video.toml): the shipped hand
//! video → camera → landmark stage (MediaPipe's models on ONNX Runtime) →
//! retarget → simulated Shadow and Inspire, recorded. The recording has the
//! frames (CompressedImage), the image landmarks, the hand drawn on them
//! (ImageAnnotations on the frames' timeline) and the right hand's landmarks,
//! none with a sequence gap, and both hands got commands.

use std::collections::{BTreeMap, HashMap};
use std::time::Duration;

use nix::sys::signal::Signal;
use serde_json::Value;
use teleopd_ipc_schemas::{HandImageLandmarks, HandLandmarks, side};
use teleopd_recorder::file_reader::{FileRecord, scan};
use teleopd_tests::repo_root;

mod harness;
use harness::*;

const FRAMES: &str = "teleop/camera/video/frames";
const HANDS: &str = "teleop/camera/video/hands";
const ANNOTATIONS: &str = "teleop/camera/video/hands/annotations";
const LANDMARKS: &str = "teleop/right/landmarks";

/// config/camera-video.toml with its paths made absolute (the daemon runs in
/// a temp dir), status every 200 ms.
fn camera_demo_config() -> String {
    let root = repo_root();
    let models = root.join("models/mediapipe");
    for f in ["palm_detection_full.onnx", "hand_landmark_full.onnx"] {
        assert!(
            models.join(f).is_file(),
            "{} is missing: run scripts/hand-models.sh (scripts/python-env.sh and scripts/test.sh run it)",
            models.join(f).display()
        );
    }
    let text = std::fs::read_to_string(root.join("config/camera-video.toml")).unwrap();
    let mut out = text.clone();
    for (from, to) in [
        (
            "path = \"data/video/human_hand.mp4\"",
            format!(
                "path = {:?}",
                root.join("data/video/human_hand.mp4").display().to_string()
            ),
        ),
        (
            "models = \"models/mediapipe\"",
            format!("models = {:?}", models.display().to_string()),
        ),
        (
            "status_interval_ms = 500",
            "status_interval_ms = 200".to_string(),
        ),
    ] {
        assert!(
            out.contains(from),
            "config/camera-video.toml has no `{from}`"
        );
        out = out.replacen(from, &to, 1);
    }
    out
}

/// The protobuf `timestamp` (field 1: seconds, nanos) a recorded image starts with, in ns.
fn image_timestamp_ns(data: &[u8]) -> u64 {
    fn varint(b: &[u8], at: &mut usize) -> u64 {
        let mut v = 0u64;
        for shift in (0..64).step_by(7) {
            let byte = b[*at];
            *at += 1;
            v |= u64::from(byte & 0x7f) << shift;
            if byte < 0x80 {
                break;
            }
        }
        v
    }
    assert_eq!(data[0], 0x0a, "an image starts with its timestamp");
    let mut at = 1;
    let end = varint(data, &mut at) as usize + at;
    let (mut sec, mut nanos) = (0, 0);
    while at < end {
        match varint(data, &mut at) {
            0x08 => sec = varint(data, &mut at),
            0x10 => nanos = varint(data, &mut at),
            tag => panic!("timestamp field {tag:#x}"),
        }
    }
    sec * 1_000_000_000 + nanos
}

/// `messages=<n> gaps=<n> …` of the file's `teleopd.gaps` record.
fn gap_counts(gaps: &BTreeMap<String, String>, topic: &str) -> (u64, u64, u64) {
    let line = gaps
        .get(topic)
        .unwrap_or_else(|| panic!("no gap counts for {topic}: {gaps:?}"));
    let get = |k: &str| -> u64 {
        line.split(' ')
            .find_map(|kv| kv.strip_prefix(&format!("{k}=")))
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("{topic}: {line}"))
    };
    (get("messages"), get("gaps"), get("dropped"))
}

#[test]
fn the_camera_demo_records_the_video_with_the_hand_drawn_on_it() {
    let _g = serial();
    let config = camera_demo_config();
    let mut d = Daemon::start(&unique_prefix("camlm"), Some(&config));
    // Up, and a few seconds of hands: the landmark stage has run on frames
    // and both hands have had commands.
    let doc = d.wait_status("hands tracked", Duration::from_secs(90), |doc| {
        doc["stages"].as_array().is_some_and(|s| {
            s.iter().all(|s| s["up"] == true) && s.iter().any(|s| s["name"] == "landmarks-video")
        }) && counter(doc, "landmarks-video", "frames") >= 60
            && counter(doc, "recorder", "frames") >= 90
    });
    // Messages are never dropped. Frames may be, on a machine too busy to
    // compress them in time (the queue is bounded by design); every one is
    // then counted — checked against the file below.
    assert_eq!(counter(&doc, "recorder", "dropped"), 0, "{doc}");
    let (exit, _) = d
        .stop_with(Signal::SIGTERM, Duration::from_secs(15))
        .expect("teleopd run stops on SIGTERM");
    assert!(exit.success(), "teleopd run: {exit}\n{}", d.stderr());
    let files = recordings(&d.dir.path().join("sessions"));
    assert_eq!(files.len(), 1, "{files:?}");
    let info = teleopd_recorder::inspect(&files[0]).expect("the recording reads back");

    let channel = |topic: &str| {
        info.channels
            .iter()
            .find(|c| c.topic == topic)
            .unwrap_or_else(|| {
                let topics: Vec<&str> = info.channels.iter().map(|c| c.topic.as_str()).collect();
                panic!("no channel {topic} in {topics:?}")
            })
    };
    for (topic, schema, encoding) in [
        (FRAMES, "foxglove.CompressedImage", "protobuf"),
        (HANDS, "teleopd.HandImageLandmarks", "json"),
        (ANNOTATIONS, "foxglove.ImageAnnotations", "json"),
        (LANDMARKS, "teleopd.HandLandmarks", "json"),
        (
            "teleop/right/landmarks/scene",
            "foxglove.SceneUpdate",
            "json",
        ),
    ] {
        let c = channel(topic);
        assert_eq!(
            (c.schema.as_str(), c.message_encoding.as_str()),
            (schema, encoding),
            "{topic}"
        );
        assert!(c.messages >= 30, "{topic}: {} messages", c.messages);
    }
    // Commands reached both hands, and both simulated hands answered.
    for robot in ["shadow", "inspire"] {
        for what in ["command", "state"] {
            let c = channel(&format!("teleop/right/{robot}/{what}"));
            assert!(c.messages > 0, "{robot} {what}");
        }
    }
    // Nothing lost on the camera's streams: every frame recorded or counted
    // as dropped by the recorder (no gap), every hand message recorded.
    for topic in [FRAMES, HANDS, LANDMARKS] {
        let (messages, gaps, dropped) = gap_counts(&info.gaps, topic);
        assert!(messages > 0, "{topic}");
        assert_eq!(gaps, 0, "{topic}: {}", info.gaps[topic]);
        if topic != FRAMES {
            assert_eq!(dropped, 0, "{topic}: {}", info.gaps[topic]);
        } else if dropped > 0 {
            eprintln!("{topic}: {dropped} frames dropped by a busy recorder, counted");
        }
    }

    // Read the camera's channels message by message.
    let bytes = std::fs::read(&files[0]).unwrap();
    let mut topics: HashMap<u16, String> = HashMap::new();
    let mut image_stamps = Vec::new();
    let mut drawings: Vec<Value> = Vec::new();
    let mut hands: Vec<HandImageLandmarks> = Vec::new();
    let mut landmarks: Vec<HandLandmarks> = Vec::new();
    scan(&bytes, |r| {
        match r {
            FileRecord::Channel { id, topic, .. } => {
                topics.insert(id, topic.to_string());
            }
            FileRecord::Message {
                channel_id, data, ..
            } => match topics[&channel_id].as_str() {
                FRAMES => image_stamps.push(image_timestamp_ns(data)),
                ANNOTATIONS => drawings.push(serde_json::from_slice(data).unwrap()),
                HANDS => hands.push(teleopd_recorder::decode(data).unwrap()),
                LANDMARKS => landmarks.push(teleopd_recorder::decode(data).unwrap()),
                _ => {}
            },
            _ => {}
        }
        true
    })
    .expect("an MCAP file");

    // The video shows a right hand, unmirrored: found, and named right.
    let found: Vec<&HandImageLandmarks> = hands.iter().filter(|h| h.valid == 1).collect();
    assert!(
        found.len() * 2 >= hands.len(),
        "a hand in {} of {} frames",
        found.len(),
        hands.len()
    );
    assert!(found.iter().all(|h| h.side == side::RIGHT));
    assert!(found.iter().all(|h| (h.width, h.height) == (1280, 720)));
    let tracked: Vec<&HandLandmarks> = landmarks.iter().filter(|l| l.valid == 1).collect();
    assert!(!tracked.is_empty());
    assert!(landmarks.iter().all(|l| l.side == side::RIGHT));

    // One drawing per frame the landmark stage ran on, each on the
    // timeline of its image: its timestamp is that frame's image timestamp.
    let mut frames_run: Vec<u64> = hands.iter().map(|h| h.frame_sequence).collect();
    frames_run.dedup();
    assert_eq!(drawings.len(), frames_run.len());
    let images: std::collections::HashSet<u64> = image_stamps.iter().copied().collect();
    assert_eq!(
        images.len(),
        image_stamps.len(),
        "one image per capture time"
    );
    let mut with_hand = 0;
    for d in &drawings {
        let ts = &d["timestamp"];
        let stamp = ts["sec"].as_u64().unwrap() * 1_000_000_000 + ts["nsec"].as_u64().unwrap();
        assert!(
            images.contains(&stamp),
            "annotation at {stamp} ns has no image with that timestamp"
        );
        let points = d["points"].as_array().unwrap();
        if !points.is_empty() {
            with_hand += 1;
            assert_eq!(points.len(), 3, "one hand: skeleton, points, crop");
            assert_eq!(points[0]["points"].as_array().unwrap().len(), 42);
            assert_eq!(points[1]["points"].as_array().unwrap().len(), 21);
            assert_eq!(points[2]["points"].as_array().unwrap().len(), 4);
            let label = d["texts"][0]["text"].as_str().unwrap();
            assert!(label.starts_with("right "), "{label}");
        }
    }
    assert_eq!(with_hand, found.len());
    println!(
        "{} images, {} frames run ({} with a hand, {} drawings), {} landmark messages",
        image_stamps.len(),
        frames_run.len(),
        found.len(),
        drawings.len(),
        landmarks.len()
    );
}
