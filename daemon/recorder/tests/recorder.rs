mod common;

use std::path::Path;
use std::time::Duration;

use common::{Rng, bits, message, random, validate};
use serde_json::Value;
use teleopd_ipc_schemas::{
    HandCommand, HandLandmarks, HandState, JointTargets, StageStatus, WristPose, layouts,
};
use teleopd_recorder::{
    Compression, ImageBuffer, ImageInfo, InspectError, Message, MessageKind, Recorder,
    RecorderOptions, RobotDescription, ServiceSpec, TimeBase, decode, encode, inspect, recover,
};

fn round_trip<T: Message + PartialEq>(seed: u64) {
    let mut rng = Rng(seed);
    for _ in 0..2000 {
        let m: T = random(&mut rng);
        let json = encode(&m);
        let back: T = decode(&json)
            .unwrap_or_else(|e| panic!("{}: {e}\n{}", T::NAME, String::from_utf8_lossy(&json)));
        assert_eq!(bits(&m), bits(&back), "{}", String::from_utf8_lossy(&json));
        // And it validates against the schema.
        let v: Value = serde_json::from_slice(&json).unwrap();
        validate(&MessageKind::of::<T>().json_schema(), &v, T::NAME).unwrap();
    }
}

#[test]
fn round_trip_is_bit_exact() {
    round_trip::<HandLandmarks>(1);
    round_trip::<WristPose>(2);
    round_trip::<JointTargets>(3);
    round_trip::<HandCommand>(4);
    round_trip::<HandState>(5);
    round_trip::<StageStatus>(6);
}

#[test]
fn decode_rejects_bad_json() {
    assert!(decode::<WristPose>(b"not json").is_err());
    let mut v: Value = serde_json::from_slice(&encode(&WristPose::zeroed())).unwrap();
    v.as_object_mut().unwrap().remove("position");
    let err = decode::<WristPose>(&serde_json::to_vec(&v).unwrap()).unwrap_err();
    assert!(err.to_string().contains("position"), "{err}");
    v["position"] = serde_json::json!([1.0, 2.0]);
    assert!(decode::<WristPose>(&serde_json::to_vec(&v).unwrap()).is_err());
}

#[test]
fn schema_covers_every_struct_field() {
    let layouts = layouts::all();
    let find = |name: &str| layouts.iter().find(|l| l.type_name == name).unwrap();
    fn check(schema: &Value, layout: &layouts::Layout, all: &[layouts::Layout], path: &str) {
        let props = schema["properties"].as_object().unwrap();
        let required: Vec<&str> = schema["required"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_str().unwrap())
            .collect();
        for (field, _) in &layout.fields {
            assert!(props.contains_key(*field), "{path}.{field} missing");
            assert!(required.contains(field), "{path}.{field} not required");
        }
        assert_eq!(props.len(), layout.fields.len(), "{path}: extra properties");
        // Nested structs.
        for (sub, ty) in [
            ("header", "Header"),
            ("registers", "Registers"),
            ("latency", "LatencySummary"),
        ] {
            if let Some(s) = props.get(sub).filter(|s| s["type"] == "object") {
                let l = all.iter().find(|l| l.type_name == ty).unwrap();
                check(s, l, all, &format!("{path}.{sub}"));
            }
        }
    }
    for kind in MessageKind::ALL {
        let schema = kind.json_schema();
        assert_eq!(schema["title"], kind.schema_name());
        check(&schema, find(kind.type_name()), &layouts, kind.type_name());
    }
}

fn services() -> Vec<ServiceSpec> {
    vec![
        ServiceSpec::new("teleop/right/landmarks", MessageKind::HandLandmarks),
        ServiceSpec::new("teleop/right/wrist_pose", MessageKind::WristPose),
        ServiceSpec::new("teleop/right/shadow/targets", MessageKind::JointTargets),
        ServiceSpec::new("teleop/right/shadow/command", MessageKind::HandCommand),
        ServiceSpec::new("teleop/right/shadow/state", MessageKind::HandState)
            .with_joint_names(vec!["WRJ2".into(), "WRJ1".into()]),
        ServiceSpec::new("teleop/stage/retarget/status", MessageKind::StageStatus),
    ]
}

fn options() -> RecorderOptions {
    RecorderOptions {
        config: Some(("teleopd.toml".into(), b"[daemon]\nname = \"t\"\n".to_vec())),
        attachments: vec![(
            "hand-specs/shadow.toml".into(),
            b"name = \"shadow\"".to_vec(),
        )],
        ..Default::default()
    }
}

/// Writes `n` rounds of one message per service; sequence 7 of service 1 is skipped.
fn write_round(rec: &mut Recorder, rng: &mut Rng, seq: u64, t: u64) {
    if seq == 7 {
        rec.record_at(0, &message::<HandLandmarks>(rng, 11, seq, t), t)
            .unwrap();
    } else {
        rec.record_at(0, &message::<HandLandmarks>(rng, 11, seq, t), t)
            .unwrap();
        rec.record_at(1, &message::<WristPose>(rng, 11, seq, t), t)
            .unwrap();
    }
    rec.record_at(2, &message::<JointTargets>(rng, 11, seq, t), t)
        .unwrap();
    rec.record_at(3, &message::<HandCommand>(rng, 11, seq, t), t)
        .unwrap();
    rec.record_at(4, &message::<HandState>(rng, 11, seq, t), t)
        .unwrap();
    rec.record_at(5, &message::<StageStatus>(rng, 22, seq, t), t)
        .unwrap();
}

/// Validates every message of a finished file; returns the bus messages.
/// MCAP times are Unix-epoch: the JSON's monotonic capture time plus the
/// session's offset.
fn check_messages(path: &Path) -> usize {
    let buf = std::fs::read(path).unwrap();
    let time = inspect(path).unwrap().time_base;
    assert!(time.is_unix(), "{time:?}");
    let mut n = 0;
    for m in mcap::MessageStream::new(&buf).unwrap() {
        let m = m.unwrap();
        let schema = m.channel.schema.as_ref().unwrap();
        if m.channel.message_encoding == "json" {
            let s: Value = serde_json::from_slice(&schema.data).unwrap();
            let v: Value = serde_json::from_slice(&m.data).unwrap();
            validate(&s, &v, &m.channel.topic).unwrap();
            if schema.name.starts_with("teleopd.") {
                let seq = v["header"]["sequence"].as_u64().unwrap();
                assert_eq!(m.sequence, seq as u32);
                let capture = v["header"]["capture_time_ns"].as_u64().unwrap();
                assert_eq!(m.publish_time, time.to_mcap(capture));
                n += 1;
            }
        } else {
            assert_eq!(m.channel.message_encoding, "cdr");
            assert_eq!(&m.data[..4], &[0, 1, 0, 0]);
            if schema.name == "std_msgs/msg/String" {
                continue;
            }
            assert_eq!(schema.name, "sensor_msgs/msg/JointState");
            let sec = i32::from_le_bytes(m.data[4..8].try_into().unwrap());
            let nsec = u32::from_le_bytes(m.data[8..12].try_into().unwrap());
            assert_eq!(sec as u64 * 1_000_000_000 + nsec as u64, m.publish_time);
        }
    }
    n
}

#[test]
fn session_reads_back_and_validates() {
    let dir = tempfile::tempdir().unwrap();
    let mut rec = Recorder::create(dir.path(), &services(), options()).unwrap();
    let mut rng = Rng(42);
    for seq in 0..50 {
        write_round(&mut rec, &mut rng, seq, 1_000_000_000 + seq * 2_000_000);
    }
    let gaps = rec.gaps().to_vec();
    assert_eq!(gaps[1].gaps, 1, "{gaps:?}");
    assert_eq!(gaps[1].by_source.get(&11), Some(&1));
    assert!(gaps.iter().enumerate().all(|(i, g)| i == 1 || g.gaps == 0));
    let summary = rec.finish().unwrap();
    assert_eq!(summary.files.len(), 1);
    let path = &summary.files[0];
    assert_eq!(check_messages(path), 50 * 6 - 1);

    let i = inspect(path).unwrap();
    assert_eq!(i.config_text.as_deref(), Some("[daemon]\nname = \"t\"\n"));
    assert_eq!(i.config_name.as_deref(), Some("teleopd.toml"));
    assert!(
        i.attachments
            .contains(&"hand-specs/shadow.toml".to_string())
    );
    assert_eq!(
        i.session["schema_version"],
        teleopd_ipc_schemas::SCHEMA_VERSION.to_string()
    );
    assert!(i.session.contains_key("start_wall_time"));
    assert_eq!(
        i.gaps["teleop/right/wrist_pose"],
        "messages=49 gaps=1 resets=0 dropped=0"
    );
    let lm = i
        .channels
        .iter()
        .find(|c| c.topic == "teleop/right/landmarks")
        .unwrap();
    assert_eq!(lm.messages, 50);
    assert!((lm.rate_hz - 500.0).abs() < 1e-6, "{}", lm.rate_hz);
    assert!((i.duration_s - 0.098).abs() < 1e-9);
    let text = i.to_string();
    assert!(text.contains("teleop/right/landmarks/scene"), "{text}");
    let json = serde_json::to_value(&i).unwrap();
    assert_eq!(json["channels"].as_array().unwrap().len(), 10);
    // Summary is readable by mcap's indexed reader too.
    let buf = std::fs::read(path).unwrap();
    let s = mcap::Summary::read(&buf).unwrap().unwrap();
    assert_eq!(s.channels.len(), 10);
}

#[test]
fn joint_state_cdr_layout() {
    let mut s = HandState::zeroed();
    s.header.capture_time_ns = 3_000_000_007;
    s.hand_spec = teleopd_ipc_schemas::Name::new("ab");
    s.count = 2;
    s.position[0] = 1.5;
    s.position[1] = -2.0;
    let mut b = Vec::new();
    s.effort[0] = 250.0;
    s.effort[1] = -1.0;
    // Stamped with the time passed (the capture time on the file's clock);
    // efforts scaled to SI (here grams-force to N).
    let g = teleopd_recorder::GRAM_FORCE_N;
    teleopd_recorder::foxglove::joint_state_cdr(&s, &["x".into()], 3_000_000_007, g, &mut b);
    let mut e = vec![0u8, 1, 0, 0];
    e.extend(3i32.to_le_bytes());
    e.extend(7u32.to_le_bytes());
    e.extend(3u32.to_le_bytes());
    e.extend(b"ab\0");
    e.push(0); // align 4 (offset 15 -> 16)
    e.extend(2u32.to_le_bytes()); // name count
    e.extend(2u32.to_le_bytes());
    e.extend(b"x\0");
    e.extend([0, 0]); // align 4 (26 -> 28)
    e.extend(8u32.to_le_bytes());
    e.extend(b"joint_1\0"); // ends at 40
    e.extend(2u32.to_le_bytes()); // position count at 40..44
    e.extend([0; 4]); // align 8 (44 -> 48)
    e.extend(1.5f64.to_le_bytes());
    e.extend((-2.0f64).to_le_bytes());
    e.extend(2u32.to_le_bytes()); // velocity at 64
    e.extend([0; 4]);
    e.extend(0f64.to_le_bytes());
    e.extend(0f64.to_le_bytes());
    e.extend(2u32.to_le_bytes()); // effort at 88
    e.extend([0; 4]);
    e.extend((250.0 * g).to_le_bytes());
    e.extend((-g).to_le_bytes());
    assert_eq!(b, e);
    assert!((250.0 * g - 2.4516625).abs() < 1e-12);
}

#[test]
fn flushed_messages_survive_truncation() {
    let dir = tempfile::tempdir().unwrap();
    let opts = RecorderOptions {
        foxglove_channels: false,
        ..options()
    };
    let mut rec = Recorder::create(dir.path(), &services(), opts).unwrap();
    let mut rng = Rng(7);
    for seq in 0..40 {
        write_round(&mut rec, &mut rng, seq, 1_000_000 + seq * 1000);
    }
    rec.flush().unwrap();
    let path = rec.files()[0].clone();
    let flushed_len = std::fs::metadata(&path).unwrap().len();
    for seq in 40..60 {
        write_round(&mut rec, &mut rng, seq, 1_000_000 + seq * 1000);
    }
    rec.flush().unwrap();
    let full = std::fs::read(&path).unwrap();
    std::mem::forget(rec); // like SIGKILL: no summary, no footer
    let second_len = full.len() as u64;
    assert!(second_len > flushed_len);
    let flushed_msgs = 40 * 6 - 1;
    for cut in [
        flushed_len,
        flushed_len + 1,
        flushed_len + 9,
        (flushed_len + second_len) / 2,
        second_len - 1,
    ] {
        let damaged = dir.path().join("damaged.mcap");
        std::fs::write(&damaged, &full[..cut as usize]).unwrap();
        match inspect(&damaged) {
            Err(InspectError::Truncated { at, .. }) => assert!(at <= cut),
            other => panic!("{other:?}"),
        }
        let out = dir.path().join("recovered.mcap");
        let r = recover(&damaged, &out).unwrap();
        // Everything flushed before the cut comes back; the second chunk too
        // when the cut only hits the message indexes that follow it.
        if cut < flushed_len + 100 {
            assert_eq!(r.messages_recovered, flushed_msgs, "cut at {cut}: {r:?}");
            assert_eq!(r.lost_bytes, cut - flushed_len);
        } else {
            assert!(
                r.messages_recovered == flushed_msgs || r.messages_recovered == 60 * 6 - 1,
                "cut at {cut}: {r:?}"
            );
        }
        assert_eq!(r.lost_bytes, cut - r.truncated_at.unwrap(), "{r:?}");
        assert_eq!(r.channels, 6);
        assert!(r.gaps_recomputed);
        assert_eq!(check_messages(&out) as u64, r.messages_recovered);
        let i = inspect(&out).unwrap();
        let wrist = r.messages_recovered / 6;
        assert_eq!(
            i.gaps["teleop/right/wrist_pose"],
            format!("messages={wrist} gaps=1 resets=0 dropped=0")
        );
        assert!(i.config_text.is_some());
    }
    // The whole file (both flushes) recovers everything.
    let damaged = dir.path().join("damaged.mcap");
    std::fs::write(&damaged, &full).unwrap();
    let r = recover(&damaged, &dir.path().join("all.mcap")).unwrap();
    assert_eq!(r.messages_recovered, 60 * 6 - 1);
    assert_eq!(r.lost_bytes, 0);
}

#[test]
fn garbage_and_truncated_files_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let g = dir.path().join("garbage.mcap");
    std::fs::write(&g, b"hello, this is not an mcap file at all").unwrap();
    let e = inspect(&g).unwrap_err();
    assert!(e.to_string().contains("not an MCAP file"), "{e}");
    assert!(recover(&g, &dir.path().join("x.mcap")).is_err());
    let e = inspect(&dir.path().join("missing.mcap")).unwrap_err();
    assert!(matches!(e, InspectError::Io { .. }));

    let mut rec = Recorder::create(dir.path(), &services(), options()).unwrap();
    let mut rng = Rng(1);
    write_round(&mut rec, &mut rng, 0, 5);
    let path = rec.finish().unwrap().files[0].clone();
    let full = std::fs::read(&path).unwrap();
    let t = dir.path().join("trunc.mcap");
    std::fs::write(&t, &full[..full.len() - 30]).unwrap();
    let e = inspect(&t).unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains("truncated at byte") && msg.contains("teleopd recover"),
        "{msg}"
    );
    // Garbage after a valid header.
    let mut bad = full[..40].to_vec();
    bad.extend([0xffu8; 64]);
    std::fs::write(&t, &bad).unwrap();
    assert!(inspect(&t).is_err());
}

#[test]
fn rotation_by_size_and_duration() {
    let dir = tempfile::tempdir().unwrap();
    let opts = RecorderOptions {
        chunk_size: 16 << 10,
        rotate_bytes: Some(64 << 10),
        compression: Compression::None,
        ..options()
    };
    let mut rec = Recorder::create(dir.path(), &services(), opts).unwrap();
    let mut rng = Rng(3);
    for seq in 0..300 {
        write_round(&mut rec, &mut rng, seq, 1_000 + seq);
    }
    let s = rec.finish().unwrap();
    assert!(s.files.len() >= 3, "{:?}", s.files);
    let mut total = 0;
    for (n, f) in s.files.iter().enumerate() {
        assert!(f.ends_with(format!("teleopd-{n}.mcap")));
        total += check_messages(f);
        let i = inspect(f).unwrap();
        assert_eq!(i.session["file_index"], n.to_string());
        assert!(i.config_text.is_some());
    }
    assert_eq!(total, 300 * 6 - 1);

    let dir = tempfile::tempdir().unwrap();
    let opts = RecorderOptions {
        // Long enough that a loaded machine cannot pass it between creating
        // the file and the first record (10 ms did, once: three files).
        rotate_duration: Some(Duration::from_millis(400)),
        ..options()
    };
    let mut rec = Recorder::create(dir.path(), &services(), opts).unwrap();
    rec.record(5, &message::<StageStatus>(&mut rng, 1, 0, 0))
        .unwrap();
    std::thread::sleep(Duration::from_millis(450));
    rec.tick().unwrap();
    rec.record(5, &message::<StageStatus>(&mut rng, 1, 1, 0))
        .unwrap();
    let s = rec.finish().unwrap();
    assert_eq!(s.files.len(), 2);
    for f in &s.files {
        assert_eq!(check_messages(f), 1);
    }
}

#[test]
fn unwritable_directory_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("f");
    std::fs::write(&file, b"x").unwrap();
    let err = Recorder::create(&file.join("sub"), &services(), options())
        .err()
        .unwrap();
    assert!(err.to_string().contains("cannot create recording"), "{err}");
}

#[test]
fn wrong_kind_is_rejected() {
    let dir = tempfile::tempdir().unwrap();
    let mut rec = Recorder::create(dir.path(), &services(), options()).unwrap();
    assert!(rec.record(0, &WristPose::zeroed()).is_err());
    assert!(rec.record(99, &WristPose::zeroed()).is_err());
}

#[test]
fn python_mcap_reader_decodes_every_channel() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let python = root.join(".venv/bin/python");
    if !python.exists() {
        println!(
            "skipping: {} missing (run scripts/python-env.sh)",
            python.display()
        );
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let mut rec = Recorder::create(dir.path(), &services(), options()).unwrap();
    let mut rng = Rng(9);
    let (w, h) = (64u32, 48u32);
    let mut pixels = vec![0u8; (w * h * 3) as usize];
    for seq in 0..20 {
        write_round(&mut rec, &mut rng, seq, 1_000 + seq * 1000);
        if seq == 5 {
            continue; // a lost camera frame
        }
        for (i, p) in pixels.iter_mut().enumerate() {
            *p = (i as u64 + seq) as u8;
        }
        let info = ImageInfo {
            sequence: seq,
            capture_time_ns: 1_000_000_500 + seq * 16_666_667,
            frame_id: "front_camera",
            width: w,
            height: h,
            encoding: "rgb8",
            step: w * 3,
        };
        let topic = "teleop/camera/front/frames";
        // Both ways in: copied, and in place.
        if seq % 2 == 0 {
            rec.record_image(topic, &info, &pixels, 2_000 + seq * 1000)
                .unwrap();
        } else {
            let mut buf = ImageBuffer::new(pixels.len());
            buf.pixels_mut().copy_from_slice(&pixels);
            rec.record_image_buffer(topic, &info, &mut buf, 2_000 + seq * 1000)
                .unwrap();
        }
    }
    let summary = rec.finish().unwrap();
    let cam = summary
        .gaps
        .iter()
        .find(|g| g.service == "teleop/camera/front/frames")
        .unwrap();
    assert_eq!((cam.messages, cam.gaps), (19, 1));
    let path = summary.files[0].clone();
    let i = inspect(&path).unwrap();
    let ch = i
        .channels
        .iter()
        .find(|c| c.topic == "teleop/camera/front/frames")
        .unwrap();
    assert_eq!((ch.schema.as_str(), ch.messages), ("foxglove.RawImage", 19));
    assert_eq!(
        i.gaps["teleop/camera/front/frames"],
        "messages=19 gaps=1 resets=0 dropped=0"
    );
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/read_with_python.py");
    let out = std::process::Command::new(&python)
        .arg(&script)
        .arg(&path)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "{stdout}\n{stderr}\n(scripts/python-env.sh installs the pinned readers)"
    );
    assert!(stdout.contains("messages=119 "), "{stdout}");
    assert!(stdout.contains(" images=19"), "{stdout}");
}

#[test]
fn disk_full_is_an_error_not_a_panic() {
    if !Path::new("/dev/full").exists() {
        println!("skipping: no /dev/full");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    std::os::unix::fs::symlink("/dev/full", dir.path().join("teleopd-0.mcap")).unwrap();
    let mut rec = match Recorder::create(dir.path(), &services(), options()) {
        Ok(r) => r,
        Err(e) => {
            assert!(e.to_string().contains("teleopd-0.mcap"), "{e}");
            assert!(e.to_string().contains("No space left"), "{e}");
            return;
        }
    };
    let mut rng = Rng(5);
    let mut failed = None;
    for seq in 0..2000 {
        let t = 1_000 + seq;
        if let Err(e) = rec
            .record_at(3, &message::<HandCommand>(&mut rng, 1, seq, t), t)
            .and_then(|_| rec.flush())
        {
            failed = Some(e);
            break;
        }
    }
    let e = failed.expect("writing to /dev/full fails");
    assert!(e.to_string().contains("writing recording"), "{e}");
    assert!(rec.flush().is_err());
    assert!(rec.record(3, &HandCommand::zeroed()).is_err());
    drop(rec.finish());
}

fn unix_now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64
}

#[test]
fn mcap_times_are_unix_epoch_and_the_json_keeps_monotonic_times() {
    let dir = tempfile::tempdir().unwrap();
    let mut rec = Recorder::create(dir.path(), &services(), options()).unwrap();
    let mono = teleopd_bus::monotonic_ns();
    let mut m = HandState::zeroed();
    m.header = teleopd_ipc_schemas::Header::new(4, 1, mono - 5_000_000, mono);
    m.count = 2;
    rec.record(4, &m).unwrap();
    let time = rec.time_base();
    let path = rec.finish().unwrap().files[0].clone();
    let wall = unix_now_ns();
    let s = teleopd_recorder::read_session(&path).unwrap();
    assert_eq!(s.time_base, time);
    let TimeBase::Unix { offset_ns } = time else {
        panic!("{time:?}")
    };
    // The offset is CLOCK_REALTIME − CLOCK_MONOTONIC (within the test's run).
    let expected = wall as i128 - teleopd_bus::monotonic_ns() as i128;
    assert!((i128::from(offset_ns) - expected).abs() < 1_000_000_000);
    let buf = std::fs::read(&path).unwrap();
    let mut seen = 0;
    for msg in mcap::MessageStream::new(&buf).unwrap() {
        let msg = msg.unwrap();
        assert!(
            msg.log_time.abs_diff(wall) < 60_000_000_000,
            "{}",
            msg.log_time
        );
        if msg.channel.topic == "teleop/right/shadow/state" {
            assert_eq!(msg.publish_time, time.to_mcap(mono - 5_000_000));
            let v: Value = serde_json::from_slice(&msg.data).unwrap();
            assert_eq!(v["header"]["capture_time_ns"], mono - 5_000_000);
            seen += 1;
        }
    }
    assert_eq!(seen, 1);
    assert_eq!(s.messages[0].msg.header().capture_time_ns, mono - 5_000_000);
    let i = inspect(&path).unwrap();
    assert!(i.to_string().contains("log time = Unix epoch"), "{i}");
}

/// A file written before MCAP times became Unix-epoch (CLOCK_MONOTONIC
/// log and publish times; `tests/data`, written by the recorder of
/// 2026-12-17): it still reads back, as monotonic.
#[test]
fn files_with_monotonic_times_still_read_back() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/monotonic-time-base-0.mcap");
    let i = inspect(&path).unwrap();
    assert_eq!(i.time_base, TimeBase::Monotonic);
    assert!(i.to_string().contains("CLOCK_MONOTONIC"), "{i}");
    let s = teleopd_recorder::read_session(&path).unwrap();
    assert_eq!(s.time_base, TimeBase::Monotonic);
    assert_eq!(s.messages.len(), 150);
    // Log times as written: monotonic, 10 ms apart per stream.
    assert_eq!(s.messages[0].log_time, 7_000_100_000);
    let last = s.messages.last().unwrap().log_time;
    assert_eq!(last, 7_000_000_000 + 49 * 10_000_000 + 1_100_000);
    assert_eq!(TimeBase::Monotonic.to_monotonic(last), last);
}

#[test]
fn robot_descriptions_open_every_file() {
    let dir = tempfile::tempdir().unwrap();
    let urdf = "<?xml version=\"1.0\"?>\n<robot name=\"toy\"><link name=\"base\"/></robot>\n";
    let opts = RecorderOptions {
        chunk_size: 4 << 10,
        rotate_bytes: Some(16 << 10),
        robot_descriptions: vec![RobotDescription {
            topic: "/robot_description".into(),
            attachment: "urdf/toy.urdf".into(),
            urdf: urdf.into(),
        }],
        ..options()
    };
    let mut rec = Recorder::create(dir.path(), &services(), opts).unwrap();
    let mut rng = Rng(12);
    for seq in 0..200 {
        write_round(&mut rec, &mut rng, seq, 1_000_000 + seq * 1000);
    }
    let files = rec.finish().unwrap().files;
    assert!(files.len() >= 3, "{files:?}");
    let mut total = 0;
    for f in &files {
        let buf = std::fs::read(f).unwrap();
        let first = mcap::MessageStream::new(&buf)
            .unwrap()
            .next()
            .unwrap()
            .unwrap();
        assert_eq!(first.channel.topic, "/robot_description");
        let schema = first.channel.schema.as_ref().unwrap();
        assert_eq!(
            (schema.name.as_str(), schema.encoding.as_str()),
            ("std_msgs/msg/String", "ros2msg")
        );
        // CDR string: length with the NUL, the text, the NUL.
        let n = u32::from_le_bytes(first.data[4..8].try_into().unwrap()) as usize;
        assert_eq!(&first.data[8..8 + n - 1], urdf.as_bytes());
        let i = inspect(f).unwrap();
        assert!(
            i.attachments.contains(&"urdf/toy.urdf".to_string()),
            "{f:?}"
        );
        let ch = i.channels.iter().find(|c| c.topic == "/robot_description");
        assert_eq!(ch.unwrap().messages, 1);
        total += check_messages(f);
    }
    assert_eq!(total, 200 * 6 - 1);
}

#[test]
fn a_stream_without_messages_gets_no_channel() {
    let dir = tempfile::tempdir().unwrap();
    let mut rec = Recorder::create(dir.path(), &services(), options()).unwrap();
    let mut rng = Rng(2);
    // Only the hand state publishes (e.g. a left side without a source).
    for seq in 0..5 {
        rec.record_at(4, &message::<HandState>(&mut rng, 1, seq, 10), 10)
            .unwrap();
    }
    let path = rec.finish().unwrap().files[0].clone();
    let i = inspect(&path).unwrap();
    let topics: Vec<&str> = i.channels.iter().map(|c| c.topic.as_str()).collect();
    assert_eq!(
        topics,
        [
            "teleop/right/shadow/state",
            "teleop/right/shadow/state/joint_state"
        ]
    );
    let keys: Vec<&String> = i.gaps.keys().collect();
    assert_eq!(keys, ["teleop/right/shadow/state"]);
}

#[test]
fn dropped_messages_are_counted_in_the_status_and_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let mut rec = Recorder::create(dir.path(), &services(), options()).unwrap();
    let mut rng = Rng(4);
    for seq in [0, 1, 5] {
        rec.record_at(3, &message::<HandCommand>(&mut rng, 1, seq, 10), 10)
            .unwrap();
    }
    rec.count_dropped(3, 3);
    rec.count_dropped(1, 2); // a stream all of whose messages were dropped
    assert_eq!(rec.gaps()[3].dropped, 3);
    let summary = rec.finish().unwrap();
    assert_eq!((summary.gaps[3].gaps, summary.gaps[3].dropped), (3, 3));
    let i = inspect(&summary.files[0]).unwrap();
    assert_eq!(
        i.gaps["teleop/right/shadow/command"],
        "messages=3 gaps=3 resets=0 dropped=3"
    );
    assert_eq!(
        i.gaps["teleop/right/wrist_pose"],
        "messages=0 gaps=0 resets=0 dropped=2"
    );
}

#[test]
fn the_size_cap_deletes_the_oldest_recordings() {
    let dir = tempfile::tempdir().unwrap();
    // A recording of an earlier session, older than anything written now.
    let old = dir.path().join("2026-01-01T00-00-00Z-0.mcap");
    std::fs::write(&old, vec![0u8; 40 << 10]).unwrap();
    std::thread::sleep(Duration::from_millis(20));
    let opts = RecorderOptions {
        chunk_size: 4 << 10,
        rotate_bytes: Some(16 << 10),
        max_total_bytes: Some(64 << 10),
        compression: Compression::None,
        ..options()
    };
    let mut rec = Recorder::create(dir.path(), &services(), opts).unwrap();
    let mut rng = Rng(8);
    for seq in 0..600 {
        write_round(&mut rec, &mut rng, seq, 1_000_000 + seq * 1000);
        if seq % 50 == 0 {
            rec.flush().unwrap();
        }
    }
    let deleted = rec.deleted();
    let summary = rec.finish().unwrap();
    assert!(!old.exists(), "the oldest file goes first");
    assert!(deleted.files >= 2, "{deleted:?}");
    assert_eq!(summary.deleted, deleted);
    let left: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    let total: u64 = left
        .iter()
        .map(|p| std::fs::metadata(p).unwrap().len())
        .sum();
    // Under the cap but for the file that was open at the last check, and
    // always the newest files.
    assert!(
        total <= (64 << 10) + (24 << 10),
        "{total} bytes in {left:?}"
    );
    let last = summary.files.last().unwrap();
    assert!(last.exists());
    assert!(deleted.bytes >= 40 << 10);
}

#[test]
fn landmark_views_are_limited_to_200_per_second_the_json_keeps_every_frame() {
    let dir = tempfile::tempdir().unwrap();
    let mut rec = Recorder::create(dir.path(), &services(), options()).unwrap();
    let mut m = HandLandmarks::zeroed();
    m.wrist_orientation = [0.0, 0.0, 0.0, 1.0];
    let mut seq = 0;
    let mut send = |rec: &mut Recorder, t: u64, valid: u8| {
        m.header = teleopd_ipc_schemas::Header::new(3, seq, t, t);
        m.valid = valid;
        seq += 1;
        rec.record_at(0, &m, t).unwrap();
    };
    // 1 s of a 90 Hz tracker: every frame gets its scene and transform.
    for k in 0..90 {
        send(&mut rec, 1_000_000_000 + k * 11_111_111, 1);
    }
    // 1 s of a flood at 1 kHz: one view per 5 ms.
    for k in 0..1000 {
        send(&mut rec, 3_000_000_000 + k * 1_000_000, 1);
    }
    // The hand lost and found again within 5 ms: both views written.
    send(&mut rec, 4_000_000_000, 0);
    send(&mut rec, 4_000_001_000, 1);
    let path = rec.finish().unwrap().files[0].clone();
    let i = inspect(&path).unwrap();
    let count = |t: &str| i.channels.iter().find(|c| c.topic == t).unwrap().messages;
    assert_eq!(count("teleop/right/landmarks"), 1092);
    let views = 90 + 1000 / 5 + 2;
    assert_eq!(count("teleop/right/landmarks/scene"), views);
    assert_eq!(count("teleop/right/landmarks/tf"), views);
}

/// The protobuf `timestamp` (field 1: seconds, nanos) at the start of a
/// recorded CompressedImage / RawImage, in ns.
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
    assert_eq!(data[0], 0x0a, "the timestamp comes first");
    let mut at = 1;
    let len = varint(data, &mut at) as usize;
    let end = at + len;
    let (mut sec, mut nanos) = (0, 0);
    while at < end {
        let tag = varint(data, &mut at);
        let v = varint(data, &mut at);
        match tag {
            0x08 => sec = v,
            0x10 => nanos = v,
            _ => panic!("unexpected timestamp field {tag:#x}"),
        }
    }
    sec * 1_000_000_000 + nanos
}

/// A camera's hands become one `foxglove.ImageAnnotations` per frame on
/// `…/hands/annotations`, stamped exactly like that frame's image (Foxglove
/// pairs them by it), with both hands of a two-hand frame in one message
/// and an empty one for a frame without a hand; a last frame whose second
/// hand never came is still drawn when the file is finished; it validates
/// against its schema.
#[test]
fn camera_hands_are_drawn_on_the_timeline_of_their_frames() {
    use teleopd_ipc_schemas::{HandImageLandmarks, side};
    use teleopd_recorder::file_reader::{FileRecord, scan};

    let dir = tempfile::tempdir().unwrap();
    let hands_topic = "teleop/camera/front/hands";
    let frames_topic = "teleop/camera/front/frames";
    let services = vec![ServiceSpec::new(
        hands_topic,
        MessageKind::HandImageLandmarks,
    )];
    let mut rec = Recorder::create(dir.path(), &services, options()).unwrap();
    let (w, h) = (32u32, 24u32);
    let pixels = vec![90u8; (w * h * 3) as usize];
    let mut seq = 0;
    // Frames 0..11: one right hand, two hands on frame 4, none on frame 7;
    // frame 10, the last, has two hands but its second message was lost.
    for f in 0..11u64 {
        let capture = 5_000_000_123 + f * 33_333_333;
        let info = ImageInfo {
            sequence: f,
            capture_time_ns: capture,
            frame_id: "camera_front",
            width: w,
            height: h,
            encoding: "rgb8",
            step: w * 3,
        };
        rec.record_image(frames_topic, &info, &pixels, capture + 1_000_000)
            .unwrap();
        let sides: &[u8] = match f {
            4 | 10 => &[side::RIGHT, side::LEFT],
            7 => &[],
            _ => &[side::RIGHT],
        };
        let base = HandImageLandmarks {
            frame_sequence: f,
            frame_index: f,
            width: w,
            height: h,
            hand_count: sides.len() as u32,
            ..HandImageLandmarks::default()
        };
        let mut send = |m: HandImageLandmarks| {
            let mut m = m;
            m.header = teleopd_ipc_schemas::Header::new(9, seq, capture, capture + 20_000_000);
            seq += 1;
            rec.record_at(0, &m, capture + 21_000_000).unwrap();
        };
        if sides.is_empty() {
            send(base);
        }
        for (i, &s) in sides.iter().enumerate() {
            if f == 10 && i == 1 {
                continue;
            }
            let mut m = base;
            m.side = s;
            m.valid = 1;
            m.hand_index = i as u8;
            m.presence = 0.9;
            m.crop = [16.0, 12.0, 10.0, 10.0, 0.3];
            for (k, p) in m.points.iter_mut().enumerate() {
                *p = [k as f64, 2.0 * k as f64, 0.0];
            }
            send(m);
        }
    }
    let path = rec.finish().unwrap().files[0].clone();
    let info = inspect(&path).unwrap();
    let ch = info
        .channels
        .iter()
        .find(|c| c.topic == "teleop/camera/front/hands/annotations")
        .unwrap_or_else(|| panic!("no annotation channel: {:?}", info.channels));
    assert_eq!(
        (
            ch.schema.as_str(),
            ch.message_encoding.as_str(),
            ch.messages
        ),
        ("foxglove.ImageAnnotations", "json", 11)
    );
    let hands = info
        .channels
        .iter()
        .find(|c| c.topic == hands_topic)
        .unwrap();
    assert_eq!(hands.messages, 12, "every message on the JSON channel");

    let buf = std::fs::read(&path).unwrap();
    let mut topics = std::collections::HashMap::new();
    let mut schema: Option<Value> = None;
    let mut images = Vec::new();
    let mut drawings = Vec::new();
    scan(&buf, |r| {
        match r {
            FileRecord::Schema {
                name: "foxglove.ImageAnnotations",
                data,
                ..
            } => {
                schema = Some(serde_json::from_slice(data).unwrap());
            }
            FileRecord::Channel { id, topic, .. } => {
                topics.insert(id, topic.to_string());
            }
            FileRecord::Message {
                channel_id,
                publish_time,
                data,
                ..
            } => match topics[&channel_id].as_str() {
                t if t == frames_topic => images.push(image_timestamp_ns(data)),
                "teleop/camera/front/hands/annotations" => {
                    let v: Value = serde_json::from_slice(data).unwrap();
                    drawings.push((publish_time, v));
                }
                _ => {}
            },
            _ => {}
        }
        true
    })
    .unwrap();
    let schema = schema.expect("the annotation schema");
    assert_eq!(images.len(), 11);
    for (f, (publish, d)) in drawings.iter().enumerate() {
        validate(&schema, d, "annotations").unwrap();
        let ts = &d["timestamp"];
        let stamp = ts["sec"].as_u64().unwrap() * 1_000_000_000 + ts["nsec"].as_u64().unwrap();
        assert_eq!(stamp, images[f], "frame {f}: the image's own timestamp");
        assert_eq!(*publish, stamp);
        let (points, texts) = (
            d["points"].as_array().unwrap(),
            d["texts"].as_array().unwrap(),
        );
        let hands_drawn = match f {
            4 => 2,
            7 => 0,
            _ => 1,
        };
        assert_eq!(
            (points.len(), texts.len()),
            (3 * hands_drawn, hands_drawn),
            "frame {f}"
        );
        if f == 4 {
            assert_ne!(points[0]["outline_color"], points[3]["outline_color"]);
        }
    }
}
