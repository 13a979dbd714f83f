//! Recorder throughput at the full teleop load, against raw sequential writes
//! of the same bytes. Not run in tests:
//!
//!     cargo run --release -p teleopd-recorder --example throughput [-- SECONDS [DIR]]
//!
//! Load per simulated second: both hands' landmarks at 90 Hz (plus their
//! transform and scene channels), commands and states of both hands at 500 Hz
//! (plus JointState CDR), and a 640×480 rgb8 image at 60 fps written as raw
//! bytes to a schema-less channel (the foxglove.RawImage protobuf channel is
//! not implemented). Log times are synthetic, so the run goes as fast as it can.

use std::io::Write;
use std::path::Path;
use std::time::Instant;

use teleopd_ipc_schemas::{HandCommand, HandLandmarks, HandState, Header, Name};
use teleopd_recorder::{Compression, Message, MessageKind, Recorder, RecorderOptions, ServiceSpec};

fn cpu_s() -> f64 {
    // utime + stime of this process, in clock ticks (USER_HZ = 100).
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap();
    let rest = &stat[stat.rfind(')').unwrap() + 2..];
    let f: Vec<&str> = rest.split(' ').collect();
    (f[11].parse::<f64>().unwrap() + f[12].parse::<f64>().unwrap()) / 100.0
}

fn services() -> Vec<ServiceSpec> {
    let mut s = Vec::new();
    for side in ["right", "left"] {
        s.push(ServiceSpec::new(
            format!("teleop/{side}/landmarks"),
            MessageKind::HandLandmarks,
        ));
        s.push(ServiceSpec::new(
            format!("teleop/{side}/shadow/command"),
            MessageKind::HandCommand,
        ));
        s.push(ServiceSpec::new(
            format!("teleop/{side}/shadow/state"),
            MessageKind::HandState,
        ));
    }
    s
}

fn image(frame: u64) -> Vec<u8> {
    let (w, h) = (640usize, 480usize);
    let mut img = vec![0u8; w * h * 3];
    for y in 0..h {
        for x in 0..w {
            let i = (y * w + x) * 3;
            img[i] = (x as u64 + frame) as u8;
            img[i + 1] = (y as u64 + frame) as u8;
            img[i + 2] = ((x ^ y) as u64 + frame * 3) as u8;
        }
    }
    img
}

struct Load {
    landmarks: HandLandmarks,
    command: HandCommand,
    state: HandState,
    images: Vec<Vec<u8>>,
}

fn load() -> Load {
    let mut landmarks = HandLandmarks::zeroed();
    landmarks.valid = 1;
    for (i, p) in landmarks.points.iter_mut().enumerate() {
        *p = [
            0.01 * i as f64 + 0.001,
            0.02 * i as f64 - 0.3,
            0.1 / (i + 1) as f64,
        ];
    }
    landmarks.wrist_orientation = [0.0, 0.0, 0.0, 1.0];
    let mut command = HandCommand::zeroed();
    command.hand_spec = Name::new("shadow_right");
    command.count = 24;
    let mut state = HandState::zeroed();
    state.hand_spec = Name::new("shadow_right");
    state.count = 24;
    for j in 0..24 {
        command.positions[j] = 0.1234567 * j as f64;
        state.position[j] = 0.1234 * j as f64 + 1e-7;
        state.velocity[j] = -0.01 * j as f64;
        state.effort[j] = 0.5 + j as f64;
    }
    Load {
        landmarks,
        command,
        state,
        images: (0..4).map(image).collect(),
    }
}

/// Drive `seconds` of load through `rec`; returns the payload bytes.
fn drive(rec: &mut Recorder, l: &Load, seconds: u64, images: bool) -> u64 {
    let mut bytes = 0u64;
    // 500 Hz base tick (2 ms); landmarks every 11.1 ms, images every 16.7 ms.
    let ticks = seconds * 500;
    let mut lm_seq = 0u64;
    let mut img_seq = 0u64;
    for k in 0..ticks {
        let t = 1_000_000_000 + k * 2_000_000;
        for hand in 0..2 {
            let mut c = l.command;
            c.header = Header::new(hand as u32, k, t, t);
            c.positions[0] = k as f64 * 1e-3;
            rec.record_at(hand * 3 + 1, &c, t).unwrap();
            let mut s = l.state;
            s.header = Header::new(hand as u32, k, t, t);
            s.position[0] = k as f64 * 1e-3;
            rec.record_at(hand * 3 + 2, &s, t).unwrap();
        }
        while lm_seq * 1_000_000_000 / 90 <= k * 2_000_000 {
            for hand in 0..2 {
                let mut m = l.landmarks;
                m.side = hand as u8;
                m.header = Header::new(hand as u32, lm_seq, t, t);
                m.points[8][0] += lm_seq as f64 * 1e-4;
                rec.record_at(hand * 3, &m, t).unwrap();
            }
            lm_seq += 1;
        }
        while images && img_seq * 1_000_000_000 / 60 <= k * 2_000_000 {
            let img = &l.images[img_seq as usize % l.images.len()];
            rec.write_raw(
                "teleop/camera/front/frames",
                "rgb8-640x480",
                img_seq as u32,
                t,
                t,
                img,
            )
            .unwrap();
            bytes += img.len() as u64;
            img_seq += 1;
        }
        if k % 500 == 0 {
            rec.flush().unwrap();
        }
    }
    bytes
}

fn main() {
    // Arguments: SECONDS (10), DIR (temp), `noimg` to leave the image stream out.
    let args: Vec<String> = std::env::args().collect();
    let seconds: u64 = args.get(1).map(|s| s.parse().unwrap()).unwrap_or(10);
    let dir = args
        .get(2)
        .map(|s| Path::new(s).to_path_buf())
        .unwrap_or_else(std::env::temp_dir)
        .join(format!("teleopd-recorder-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let l = load();
    let images = args.get(3).is_none_or(|a| a != "noimg");
    println!("images: {images}");
    println!(
        "{seconds} s of load: 2×90 Hz landmarks, 2×500 Hz commands + states, 60 fps 640×480 rgb8"
    );
    println!(
        "{:<28} {:>9} {:>10} {:>10} {:>9} {:>12}",
        "mode", "wall s", "file MB", "MB/s", "CPU s", "CPU/load-s"
    );
    for (name, compression, fox) in [
        ("mcap none", Compression::None, true),
        ("mcap lz4", Compression::Lz4, true),
        ("mcap zstd", Compression::Zstd, true),
        ("mcap lz4, no foxglove chans", Compression::Lz4, false),
    ] {
        let sub = dir.join(name.replace([' ', ','], "_"));
        let opts = RecorderOptions {
            compression,
            foxglove_channels: fox,
            ..Default::default()
        };
        let (c0, w0) = (cpu_s(), Instant::now());
        let mut rec = Recorder::create(&sub, &services(), opts).unwrap();
        drive(&mut rec, &l, seconds, images);
        let files = rec.finish().unwrap().files;
        let wall = w0.elapsed().as_secs_f64();
        let cpu = cpu_s() - c0;
        let size: u64 = files
            .iter()
            .map(|f| std::fs::metadata(f).unwrap().len())
            .sum();
        println!(
            "{name:<28} {wall:>9.3} {:>10.1} {:>10.1} {cpu:>9.2} {:>11.1}%",
            size as f64 / 1e6,
            size as f64 / 1e6 / wall,
            cpu / seconds as f64 * 100.0
        );
    }
    // Raw sequential writes of the same payloads (pre-encoded JSON + images).
    let mut payloads: Vec<Vec<u8>> = Vec::new();
    for hand in 0..2u32 {
        let mut c = l.command;
        c.header = Header::new(hand, 1, 1, 1);
        payloads.push(teleopd_recorder::encode(&c));
        let mut s = l.state;
        s.header = Header::new(hand, 1, 1, 1);
        payloads.push(teleopd_recorder::encode(&s));
    }
    let lm = teleopd_recorder::encode(&l.landmarks);
    let (c0, w0) = (cpu_s(), Instant::now());
    let path = dir.join("raw.bin");
    let mut f = std::io::BufWriter::with_capacity(1 << 20, std::fs::File::create(&path).unwrap());
    let mut total = 0u64;
    for k in 0..seconds * 500 {
        for p in &payloads {
            f.write_all(p).unwrap();
            total += p.len() as u64;
        }
        if k % 25 < 9 {
            // ≈ 2 × 90 Hz landmarks (9 of every 25 ticks × 2 hands = 180/s... of 500 ticks)
            f.write_all(&lm).unwrap();
            f.write_all(&lm).unwrap();
            total += 2 * lm.len() as u64;
        }
        if images && k % 25 < 3 {
            let img = &l.images[(k % 4) as usize];
            f.write_all(img).unwrap();
            total += img.len() as u64;
        }
    }
    f.flush().unwrap();
    drop(f);
    let wall = w0.elapsed().as_secs_f64();
    let cpu = cpu_s() - c0;
    println!(
        "{:<28} {wall:>9.3} {:>10.1} {:>10.1} {cpu:>9.2} {:>11.1}%",
        "raw write (same payloads)",
        total as f64 / 1e6,
        total as f64 / 1e6 / wall,
        cpu / seconds as f64 * 100.0
    );
    let _ = std::fs::remove_dir_all(&dir);
}
