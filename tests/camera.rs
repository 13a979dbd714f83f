//! The camera stage as a process: an image folder's frames reach a
//! subscriber in shared memory (header, pixels, frame index), a corrupt
//! image is counted and skipped, the folder loops, and `teleopd check`
//! refuses a camera without images, naming the line.

use std::fs;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use teleopd_bus::FrameInlet;
use teleopd_ipc_schemas::{PixelFormat, service};
use teleopd_tests::teleopd_bin;

mod harness;
use harness::*;

fn write_png(path: &Path, w: u32, h: u32, shade: u8) -> Vec<u8> {
    let rgb: Vec<u8> = (0..w * h * 3)
        .map(|i| shade.wrapping_add(i as u8))
        .collect();
    let file = fs::File::create(path).unwrap();
    let mut e = png::Encoder::new(std::io::BufWriter::new(file), w, h);
    e.set_color(png::ColorType::Rgb);
    e.set_depth(png::BitDepth::Eight);
    e.write_header().unwrap().write_image_data(&rgb).unwrap();
    rgb
}

/// The demo (recorder off unless `record`) with one camera.
fn with_camera(name: &str, kind: &str, path: &Path, rate_hz: u32, record: bool) -> String {
    let demo = demo_config();
    let demo = if record {
        demo
    } else {
        demo.replacen(
            "[recorder]\nenabled = true",
            "[recorder]\nenabled = false",
            1,
        )
    };
    demo + &format!(
        "\n[[camera]]\nname = {name:?}\nkind = {kind:?}\npath = {:?}\nrate_hz = {rate_hz}\n",
        path.display().to_string()
    )
}

fn camera_config(dir: &Path) -> String {
    with_camera("desk", "folder", dir, 60, false)
}

/// A subscriber to camera `name`'s frames on the daemon's bus (the service
/// appears once the camera stage runs).
fn frame_inlet(bus: &teleopd_bus::Bus, d: &Daemon, name: &str) -> FrameInlet {
    let t0 = Instant::now();
    loop {
        match FrameInlet::new(bus, &service::camera_frames(name)) {
            Ok(i) => return i,
            Err(e) if t0.elapsed() > Duration::from_secs(5) => panic!("{e}\n{}", d.stderr()),
            Err(_) => std::thread::sleep(Duration::from_millis(50)),
        }
    }
}

#[test]
fn an_image_folder_is_played_into_shared_memory() {
    let _g = serial();
    let images = tempfile::tempdir().unwrap();
    let a = write_png(&images.path().join("0001.png"), 8, 6, 10);
    let b = write_png(&images.path().join("0002.png"), 4, 4, 99);
    fs::write(
        images.path().join("0003.png"),
        b"\x89PNG\r\n\x1a\nnot really",
    )
    .unwrap();
    let d_px = write_png(&images.path().join("0004.png"), 8, 6, 200);
    let expected = [(0u64, 8u32, 6u32, &a), (1, 4, 4, &b), (3, 8, 6, &d_px)];

    let prefix = unique_prefix("cam");
    let mut d = Daemon::start(&prefix, Some(&camera_config(images.path())));
    let doc = d.wait_all_up(5);
    assert!(
        doc["stages"]
            .as_array()
            .unwrap()
            .iter()
            .any(|s| s["name"] == "camera-desk"),
        "{doc}"
    );
    let bus = observer(&prefix);
    let inlet = frame_inlet(&bus, &d, "desk");
    let mut seen = Vec::new();
    let mut last_seq = None;
    let t0 = Instant::now();
    while seen.len() < 9 && t0.elapsed() < Duration::from_secs(10) {
        while let Some(f) = inlet.recv().unwrap() {
            let h = *f.header();
            assert_eq!(h.format(), Some(PixelFormat::Rgb8));
            assert!(h.check(f.pixels().len()).is_ok(), "{h:?}");
            let (_, w, hgt, px) = expected
                .iter()
                .find(|e| e.0 == h.frame_index)
                .unwrap_or_else(|| {
                    panic!("frame index {} (the corrupt image is 2)", h.frame_index)
                });
            assert_eq!((h.width, h.height, h.stride), (*w, *hgt, w * 3));
            assert_eq!(f.pixels(), px.as_slice(), "frame {}", h.frame_index);
            if let Some(prev) = last_seq {
                assert!(h.header.sequence > prev, "sequence goes up");
            }
            last_seq = Some(h.header.sequence);
            assert!(h.header.capture_time_ns <= h.header.publish_time_ns);
            seen.push(h.frame_index);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(seen.len() >= 9, "frames seen: {seen:?}\n{}", d.stderr());
    assert!(!seen.contains(&2));
    let doc = d.wait_status("camera counters", Duration::from_secs(5), |doc| {
        counter(doc, "camera-desk", "corrupt") >= 2 && counter(doc, "camera-desk", "loops") >= 1
    });
    assert_eq!(field(&doc, "camera-desk", "restarts"), 0);
    assert!(
        d.stderr().contains("0003.png: corrupt PNG"),
        "{}",
        d.stderr()
    );
}

/// `teleopd check` of `text` written to `config`: it must fail; its error
/// and the line of the camera's `path`.
fn refused_path(config: &Path, text: &str) -> (String, usize) {
    fs::write(config, text).unwrap();
    let o = Command::new(teleopd_bin())
        .arg("check")
        .arg(config)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(1), "{err}");
    let line = text.lines().position(|l| l.starts_with("path = ")).unwrap() + 1;
    (err, line)
}

#[test]
fn a_camera_without_images_is_refused_by_check() {
    let empty = tempfile::tempdir().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("c.toml");
    let text = camera_config(empty.path());
    let (err, line) = refused_path(&config, &text);
    assert!(
        err.contains(&format!("c.toml:{line}: field `camera.path`: image folder"))
            && err.contains("no PNG or JPEG files"),
        "{err}"
    );
    let bad_rate = text.replacen("rate_hz = 60", "rate_hz = 1000", 1);
    fs::write(&config, bad_rate).unwrap();
    let o = Command::new(teleopd_bin())
        .arg("check")
        .arg(&config)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("field `camera.rate_hz`: must be in (0, 240]"),
        "{err}"
    );
}

/// A 10-frame 64×48 clip (FFmpeg's test pattern, lossless FFV1).
fn clip(dir: &Path) -> std::path::PathBuf {
    let path = dir.join("clip.mkv");
    let st = Command::new("ffmpeg")
        .args([
            "-v",
            "error",
            "-f",
            "lavfi",
            "-i",
            "testsrc2=size=64x48:rate=30",
        ])
        .args(["-frames:v", "10", "-c:v", "ffv1", "-y"])
        .arg(&path)
        .status()
        .expect("ffmpeg (scripts/system-deps.sh installs it)");
    assert!(st.success());
    path
}

fn video_config(path: &Path) -> String {
    with_camera("clip", "video", path, 90, false)
}

#[test]
fn a_video_file_is_decoded_into_shared_memory_and_loops() {
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let path = clip(dir.path());
    let prefix = unique_prefix("vid");
    let mut d = Daemon::start(&prefix, Some(&video_config(&path)));
    d.wait_all_up(5);
    let bus = observer(&prefix);
    let inlet = frame_inlet(&bus, &d, "clip");
    let mut first: Option<Vec<u8>> = None;
    let mut indices = Vec::new();
    let t0 = Instant::now();
    while indices.len() < 25 && t0.elapsed() < Duration::from_secs(10) {
        while let Some(f) = inlet.recv().unwrap() {
            let h = *f.header();
            assert_eq!((h.width, h.height, h.stride), (64, 48, 192));
            assert_eq!(h.format(), Some(PixelFormat::Rgb8));
            assert!(h.frame_index < 10, "{h:?}");
            if h.frame_index == 0 {
                // Every pass decodes the same first frame.
                match &first {
                    None => first = Some(f.pixels().to_vec()),
                    Some(p) => assert_eq!(p.as_slice(), f.pixels()),
                }
            }
            indices.push(h.frame_index);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(indices.len() >= 25, "{indices:?}\n{}", d.stderr());
    assert!(
        indices.windows(2).any(|w| w[1] < w[0]),
        "it looped: {indices:?}"
    );
    let doc = d.wait_status("video loops", Duration::from_secs(5), |doc| {
        counter(doc, "camera-clip", "loops") >= 1
    });
    assert_eq!(counter(&doc, "camera-clip", "corrupt"), 0);
    assert_eq!(field(&doc, "camera-clip", "restarts"), 0);
}

#[test]
fn a_file_that_is_not_a_video_is_refused_by_check() {
    let dir = tempfile::tempdir().unwrap();
    let bogus = dir.path().join("bogus.mp4");
    fs::write(&bogus, b"not a video").unwrap();
    let config = dir.path().join("c.toml");
    let text = video_config(&bogus);
    let (err, line) = refused_path(&config, &text);
    assert!(
        err.contains(&format!(
            "c.toml:{line}: field `camera.path`: {}: ffprobe:",
            bogus.display()
        )),
        "{err}"
    );
}

/// The recorder writes a camera's frames on the frame topic, every frame,
/// none dropped, beside the other streams: as `foxglove.CompressedImage`
/// (JPEG, the default) or `foxglove.RawImage` (`frames = "raw"`).
#[test]
fn camera_frames_are_recorded_as_jpeg_or_raw_images() {
    for (frames, schema) in [
        ("jpeg", "foxglove.CompressedImage"),
        ("raw", "foxglove.RawImage"),
    ] {
        record_camera(frames, schema);
    }
}

fn record_camera(frames: &str, schema: &str) {
    let _g = serial();
    let images = tempfile::tempdir().unwrap();
    for (i, shade) in [10u8, 80, 160].into_iter().enumerate() {
        write_png(&images.path().join(format!("{i:04}.png")), 64, 48, shade);
    }
    let config = with_camera("desk", "folder", images.path(), 30, true).replacen(
        "frames = \"jpeg\"",
        &format!("frames = {frames:?}"),
        1,
    );
    assert!(config.contains(&format!("frames = {frames:?}")));
    let prefix = unique_prefix("camrec");
    let mut d = Daemon::start(&prefix, Some(&config));
    d.wait_all_up(6);
    let doc = d.wait_status("frames recorded", Duration::from_secs(10), |doc| {
        counter(doc, "recorder", "frames") >= 30
    });
    assert_eq!(counter(&doc, "recorder", "frames_dropped"), 0);
    let (exit, _) = d
        .stop_with(nix::sys::signal::Signal::SIGTERM, Duration::from_secs(10))
        .expect("teleopd run stops on SIGTERM");
    assert!(exit.success(), "{}", d.stderr());
    let files = recordings(&d.dir.path().join("sessions"));
    assert_eq!(files.len(), 1, "{files:?}");
    let info = teleopd_recorder::inspect(&files[0]).expect("the recording reads back");
    let ch = info
        .channels
        .iter()
        .find(|c| c.topic == service::camera_frames("desk"))
        .unwrap_or_else(|| panic!("no frame channel: {:?}", info.channels));
    assert_eq!(
        (ch.schema.as_str(), ch.message_encoding.as_str()),
        (schema, "protobuf")
    );
    assert!(ch.messages >= 30, "{} frames recorded", ch.messages);
    let gaps = info.gaps.get(&service::camera_frames("desk"));
    assert!(
        gaps.is_some_and(|g| g.contains(" gaps=0 ") && g.ends_with("dropped=0")),
        "{gaps:?}"
    );
}

/// A folder whose images all become unreadable is not looped over for ever
/// (a hot loop with `pace = false`): the stage ends the pass with an error
/// and the supervisor restarts it with backoff.
#[test]
fn a_folder_with_nothing_readable_left_exits_for_the_supervisor() {
    let _g = serial();
    let images = tempfile::tempdir().unwrap();
    let png = images.path().join("0001.png");
    write_png(&png, 8, 6, 1);
    let config =
        camera_config(images.path()).replacen("rate_hz = 60", "rate_hz = 60\npace = false", 1);
    let mut d = Daemon::start(&unique_prefix("camgone"), Some(&config));
    d.wait_all_up(5);
    fs::write(&png, b"no longer an image").unwrap();
    let doc = d.wait_status("the camera restarted", Duration::from_secs(10), |doc| {
        field(doc, "camera-desk", "restarts") >= 1
    });
    assert!(counter(&doc, "camera-desk", "corrupt") <= 2, "{doc}");
    assert!(
        d.stderr().contains("no frame could be read") || d.stderr().contains("no readable image"),
        "{}",
        d.stderr()
    );
}

/// The demo (recorder off) with a V4L2 camera on `device`, plus `extra` keys.
fn with_device(device: &str, extra: &str) -> String {
    demo_config().replacen(
        "[recorder]\nenabled = true",
        "[recorder]\nenabled = false",
        1,
    ) + &format!("\n[[camera]]\nname = \"cam\"\nkind = \"v4l2\"\ndevice = {device:?}\n{extra}")
}

/// A V4L2 camera that is not there (unplugged, or not yet plugged in): the
/// stage stays up, names the device and the reason, and tries again with
/// the supervisor's backoff — a handful of tries, not a hot loop, and no
/// restarts of the stage.
#[test]
fn a_missing_v4l2_device_is_retried_with_backoff_by_a_stage_that_stays_up() {
    let _g = serial();
    let device = "/dev/video99";
    assert!(
        !Path::new(device).exists(),
        "{device} exists on this machine"
    );
    let mut d = Daemon::start(&unique_prefix("v4l"), Some(&with_device(device, "")));
    d.wait_all_up(5);
    let doc = d.wait_status("device retries", Duration::from_secs(10), |doc| {
        counter(doc, "camera-cam", "device_errors") >= 3
    });
    assert_eq!(field(&doc, "camera-cam", "restarts"), 0, "{doc}");
    // 100 ms doubling to 5 s: about ten tries in the first 20 s, whatever the
    // machine's speed (a slower one only tries less often).
    let t0 = Instant::now();
    std::thread::sleep(Duration::from_secs(1));
    let doc = d.status().expect("status");
    let tries = counter(&doc, "camera-cam", "device_errors");
    let bound = 10 + 10 * t0.elapsed().as_secs();
    assert!(tries <= bound, "{tries} tries: a hot loop\n{doc}");
    assert_eq!(counter(&doc, "camera-cam", "stalls"), 0);
    let err = d.stderr();
    assert!(
        err.contains("/dev/video99: cannot open: No such file or directory")
            && err.contains("retrying in"),
        "{err}"
    );
}

/// `teleopd check` run in the checkout (configs name paths relative to it).
fn check(config: &Path) -> (Option<i32>, String, String) {
    let o = Command::new(teleopd_bin())
        .arg("check")
        .arg(config)
        .current_dir(teleopd_tests::repo_root())
        .output()
        .unwrap();
    (
        o.status.code(),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// config/camera-webcam.toml parses and validates; without a camera on this
/// machine, `teleopd check` says it is not available now (with one, it
/// reports what the driver set).
#[test]
fn the_webcam_example_config_is_valid() {
    let path = teleopd_tests::repo_root().join("config/camera-webcam.toml");
    let (code, out, err) = check(&path);
    assert_eq!(code, Some(0), "{out}{err}");
    assert!(out.contains("camera-webcam"), "{out}");
    let line = out
        .lines()
        .find(|l| l.starts_with("camera webcam: "))
        .unwrap_or_else(|| panic!("no device line: {out}"));
    if Path::new("/dev/video0").exists() {
        assert!(line.contains("interval"), "{line}");
    } else {
        assert!(
            line.contains("not available now")
                && line.contains("/dev/video0: cannot open: No such file or directory"),
            "{line}"
        );
    }
}

/// A V4L2 camera's keys are checked where they are written: each error
/// names the line and the field.
#[test]
fn v4l2_camera_keys_are_checked_by_line() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("c.toml");
    let cases: [(&str, &str, &str, &str); 6] = [
        (
            "/dev/video0",
            "width = 640\n",
            "camera.width",
            "give `height` with `width`",
        ),
        (
            "/dev/video0",
            "format = \"h264\"\n",
            "camera.format",
            "unknown format \"h264\"",
        ),
        (
            "/dev/video0",
            "path = \"x\"\n",
            "camera.path",
            "names its `device`",
        ),
        ("video0", "", "camera.device", "not an absolute device path"),
        (
            "/dev/video0",
            "stall_ms = 5\n",
            "camera.stall_ms",
            "must be in [50, 60000]",
        ),
        (
            "/dev/video0",
            "width = 0\nheight = 480\n",
            "camera.width",
            "must be in 1..=8192",
        ),
    ];
    for (device, extra, field, msg) in cases {
        let text = with_device(device, extra);
        fs::write(&config, &text).unwrap();
        let (code, out, err) = check(&config);
        assert_eq!(code, Some(1), "{extra}: {out}{err}");
        let key = field.trim_start_matches("camera.");
        let line = text
            .lines()
            .collect::<Vec<_>>()
            .iter()
            .rposition(|l| l.starts_with(&format!("{key} =")))
            .unwrap()
            + 1;
        assert!(
            err.contains(&format!("c.toml:{line}: field `{field}`: ")) && err.contains(msg),
            "{extra}: {err}"
        );
    }
    // A folder camera with a device key: named as a v4l2-only key.
    let images = tempfile::tempdir().unwrap();
    write_png(&images.path().join("0001.png"), 4, 4, 0);
    let text = camera_config(images.path()) + "device = \"/dev/video0\"\n";
    fs::write(&config, &text).unwrap();
    let (code, _, err) = check(&config);
    assert_eq!(code, Some(1));
    assert!(
        err.contains("field `camera.device`: is for kind = \"v4l2\" cameras"),
        "{err}"
    );
    // A v4l2 camera without a device.
    let text = with_device("/dev/video0", "").replacen("device = \"/dev/video0\"\n", "", 1);
    fs::write(&config, &text).unwrap();
    let (code, _, err) = check(&config);
    assert_eq!(code, Some(1));
    assert!(err.contains("needs `device = \"/dev/videoN\"`"), "{err}");
}

/// `[[landmarks]]` keys are checked with the line and field named: a camera
/// that does not exist, a second stage on one camera, out-of-range numbers,
/// missing models, an unknown key, a camera name too long for the stage name.
#[test]
fn landmarks_keys_are_checked_by_line() {
    let dir = tempfile::tempdir().unwrap();
    let root = teleopd_tests::repo_root();
    let video = root.join("data/video/human_hand.mp4");
    let models = root.join("models/mediapipe");
    let base = |camera: &str, landmarks: &str| {
        format!(
            "[[camera]]\nname = \"{camera}\"\nkind = \"video\"\npath = \"{}\"\n\n[[landmarks]]\n{landmarks}\n\n[[hand]]\nspec = \"shadow_right\"\n",
            video.display()
        )
    };
    let m = format!("models = \"{}\"", models.display());
    let ok = base("front", &format!("camera = \"front\"\n{m}"));
    let path = dir.path().join("ok.toml");
    std::fs::write(&path, &ok).unwrap();
    let (code, out, err) = check(&path);
    assert_eq!(code, Some(0), "{out}{err}");
    assert!(out.contains("landmarks-front"), "{out}");

    let cases = [
        (
            base("front", &format!("camera = \"side\"\n{m}")),
            7,
            "landmarks.camera",
            "no [[camera]] named \"side\"",
        ),
        (
            base("front", &format!("camera = \"front\"\n{m}\nmax_hands = 3")),
            9,
            "landmarks.max_hands",
            "must be 1 or 2",
        ),
        (
            base(
                "front",
                &format!("camera = \"front\"\n{m}\nmin_detection = 1.5"),
            ),
            9,
            "landmarks.min_detection",
            "(0, 1)",
        ),
        (
            base(
                "front",
                &format!("camera = \"front\"\n{m}\nmin_presence = nan"),
            ),
            9,
            "landmarks.min_presence",
            "(0, 1)",
        ),
        (
            base("front", &format!("camera = \"front\"\n{m}\nthreads = 0")),
            9,
            "landmarks.threads",
            "1..=16",
        ),
        (
            base("front", "camera = \"front\"\nmodels = \"/nonexistent\""),
            8,
            "landmarks.models",
            "scripts/hand-models.sh",
        ),
        (
            base(
                "front",
                &format!("camera = \"front\"\n{m}\nonnxruntime = \"/nonexistent.so\""),
            ),
            9,
            "landmarks.onnxruntime",
            "no such file",
        ),
        (
            base(
                "a_camera_name_of_22_ch",
                &format!("camera = \"a_camera_name_of_22_ch\"\n{m}"),
            ),
            7,
            "landmarks.camera",
            "at most 21 bytes",
        ),
        (
            base(
                "front",
                &format!("camera = \"front\"\n{m}\nmodle = \"lite\""),
            ),
            9,
            "modle",
            "unknown field",
        ),
        (
            base(
                "front",
                &format!("camera = \"front\"\n{m}\nmodel = \"huge\""),
            ),
            9,
            "model",
            "unknown variant",
        ),
    ];
    for (i, (text, line, field, what)) in cases.iter().enumerate() {
        let path = dir.path().join(format!("bad{i}.toml"));
        std::fs::write(&path, text).unwrap();
        let (code, out, err) = check(&path);
        assert_eq!(code, Some(1), "case {i}: {out}{err}");
        let want = format!("bad{i}.toml:{line}: ");
        assert!(
            err.contains(&want) && err.contains(&format!("`{field}`")) && err.contains(what),
            "case {i}: want {want:?}, {field:?} and {what:?} in: {err}"
        );
    }
    // Two landmark stages on one camera.
    let twice = format!("{ok}\n[[landmarks]]\ncamera = \"front\"\n{m}\n");
    let path = dir.path().join("twice.toml");
    std::fs::write(&path, twice).unwrap();
    let (code, _, err) = check(&path);
    assert_eq!(code, Some(1));
    assert!(err.contains("two [[landmarks]] stages"), "{err}");
    // A model that is not the one the stage runs: refused by check, not
    // left to fail at start.
    let wrong = dir.path().join("wrong-models");
    std::fs::create_dir(&wrong).unwrap();
    for name in ["palm_detection_full.onnx", "hand_landmark_full.onnx"] {
        std::fs::copy(models.join("hand_landmark_full.onnx"), wrong.join(name)).unwrap();
    }
    let path = dir.path().join("wrong.toml");
    std::fs::write(
        &path,
        base(
            "front",
            &format!("camera = \"front\"\nmodels = \"{}\"", wrong.display()),
        ),
    )
    .unwrap();
    let (code, _, err) = check(&path);
    assert_eq!(code, Some(1));
    assert!(
        err.contains("[[landmarks]] of camera front")
            && err.contains("palm detector model")
            && err.contains("[1, 3, 192, 192]"),
        "{err}"
    );
}
