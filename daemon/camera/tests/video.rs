//! Video files through Debian's FFmpeg (installed by scripts/system-deps.sh):
//! a generated clip decodes to its frame count, size and pattern; a file
//! that is not a video, and one cut short, end in named errors or an early
//! end, never a panic.

use std::path::Path;
use std::process::Command;

use teleopd_camera::video::{VideoReader, probe};

/// A 10-frame 64×48 clip (FFmpeg's test pattern, lossless FFV1 in Matroska).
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

#[test]
fn a_clip_decodes_frame_by_frame_into_the_callers_buffer() {
    let d = tempfile::tempdir().unwrap();
    let path = clip(d.path());
    let info = probe(&path).unwrap();
    assert_eq!((info.size.width, info.size.height), (64, 48));
    assert_eq!(info.fps, Some(30.0));
    let mut r = VideoReader::open(&path, info).unwrap();
    let mut frame = vec![0u8; info.size.rgb8_len()];
    let mut first = None;
    while r.next_frame(&mut frame).unwrap() {
        assert!(frame.iter().any(|&b| b != 0));
        first.get_or_insert_with(|| frame.clone());
    }
    assert_eq!(r.frames(), 10);
    // A second pass (a looping camera) starts at the same first frame.
    let mut again = VideoReader::open(&path, info).unwrap();
    assert!(again.next_frame(&mut frame).unwrap());
    assert_eq!(Some(&frame), first.as_ref());
}

#[test]
fn broken_videos_are_named_errors_or_end_early() {
    let d = tempfile::tempdir().unwrap();
    let garbage = d.path().join("garbage.mp4");
    std::fs::write(&garbage, b"this is not a video file at all").unwrap();
    let e = probe(&garbage).unwrap_err();
    assert!(
        e.to_string()
            .starts_with(&format!("{}: ", garbage.display())),
        "{e}"
    );

    let path = clip(d.path());
    let info = probe(&path).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let cut = d.path().join("cut.mkv");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let mut r = VideoReader::open(&cut, info).unwrap();
    let mut frame = vec![0u8; info.size.rgb8_len()];
    loop {
        match r.next_frame(&mut frame) {
            Ok(true) => {}
            Ok(false) => break,
            Err(e) => {
                assert!(e.to_string().contains("cut.mkv"), "{e}");
                break;
            }
        }
    }
    assert!(r.frames() < 10, "{} frames from half a file", r.frames());

    let e = probe(&d.path().join("missing.mp4")).unwrap_err();
    assert!(e.to_string().contains("missing.mp4"), "{e}");

    // A FIFO nobody writes (or a device): refused at once, never handed to FFmpeg.
    let fifo = d.path().join("pipe.mp4");
    assert!(
        Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap()
            .success()
    );
    for p in [fifo.as_path(), Path::new("/dev/zero")] {
        let e = probe(p).unwrap_err();
        assert!(e.to_string().contains("not a regular file"), "{e}");
        assert!(VideoReader::open(p, info).is_err());
    }
}

/// A decoder that stops producing frames (here: SIGSTOPped, as a hung
/// FFmpeg would look) is a `Stalled` error after the stall timeout, not a
/// read that waits for ever.
#[test]
fn a_stopped_decoder_is_a_stall_not_a_hang() {
    use nix::sys::signal::{Signal, kill};
    use nix::unistd::Pid;
    use std::time::Duration;

    let d = tempfile::tempdir().unwrap();
    // 640×480 frames (900 KiB): more than a pipe holds, so a stopped
    // decoder cannot have the next frame waiting in the pipe.
    let path = d.path().join("big.mkv");
    let st = Command::new("ffmpeg")
        .args([
            "-v",
            "error",
            "-f",
            "lavfi",
            "-i",
            "testsrc2=size=640x480:rate=30",
        ])
        .args(["-frames:v", "30", "-c:v", "ffv1", "-y"])
        .arg(&path)
        .status()
        .expect("ffmpeg");
    assert!(st.success());
    let info = probe(&path).unwrap();
    let mut r = VideoReader::open(&path, info).unwrap();
    let mut frame = vec![0u8; info.size.rgb8_len()];
    // FFmpeg's start-up (a busy machine) is not a stall: no deadline yet.
    assert!(r.next_frame(&mut frame).unwrap(), "the first frame comes");
    r.set_stall_timeout(Some(Duration::from_millis(300)));
    kill(Pid::from_raw(r.decoder_pid() as i32), Signal::SIGSTOP).unwrap();
    std::thread::sleep(Duration::from_millis(100));
    // At most the frame the pipe held part of can still complete.
    let mut stalled = None;
    for _ in 0..3 {
        match r.next_frame(&mut frame) {
            Ok(true) => {}
            Ok(false) => panic!("the video does not end while its decoder is stopped"),
            Err(e) => {
                stalled = Some(e);
                break;
            }
        }
    }
    let e = stalled.expect("a stall error");
    assert!(
        matches!(
            e,
            teleopd_camera::video::VideoError::Stalled { waited_ms: 300, .. }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("produced nothing for 300 ms"), "{e}");
    // Dropping the reader kills the stopped decoder.
}
