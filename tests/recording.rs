//! Recording a live `teleopd run`: the demo session is complete, has no
//! sequence gaps at the default load and reads back with the Python `mcap`
//! package; a replay of it drives the simulated hands of another daemon
//! exactly as the live source did; SIGKILL of the recorder mid-session leaves
//! a file that `teleopd recover` turns into a valid one while the restarted
//! recorder goes on in a new file; a stream that appears while recording is
//! picked up.

mod harness;

use std::collections::HashMap;
use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use nix::sys::signal::Signal;
use serde_json::Value;
use teleopd_ipc_schemas::{HandCommand, HandState, command_kind, service, watchdog};
use teleopd_recorder::{BusMessage, read_session};
use teleopd_tests::{repo_root, teleopd_bin};

use harness::*;

/// Every bus stream the demo pipeline publishes.
const DEMO_TOPICS: &[&str] = &[
    "teleop/right/landmarks",
    "teleop/right/wrist_pose",
    "teleop/right/shadow/targets",
    "teleop/right/shadow/command",
    "teleop/right/shadow/state",
    "teleop/right/inspire/targets",
    "teleop/right/inspire/command",
    "teleop/right/inspire/state",
    "teleop/stage/ingest-synthetic/status",
    "teleop/stage/retarget/status",
];

fn teleopd(args: &[&str], file: &Path) -> Output {
    Command::new(teleopd_bin())
        .args(args)
        .arg(file)
        .env_remove("RUST_BACKTRACE")
        .env_remove("RUST_LIB_BACKTRACE")
        .output()
        .expect("running teleopd")
}

fn inspect_json(file: &Path) -> Value {
    let o = teleopd(&["inspect", "--json"], file);
    assert!(
        o.status.success(),
        "inspect {}: {}",
        file.display(),
        output_text(&o)
    );
    serde_json::from_slice(&o.stdout).expect("inspect --json prints JSON")
}

fn channel_messages(inspection: &Value, topic: &str) -> u64 {
    inspection["channels"]
        .as_array()
        .expect("channels")
        .iter()
        .find(|c| c["topic"] == topic)
        .and_then(|c| c["messages"].as_u64())
        .unwrap_or(0)
}

/// The demo recorded once per test process (4 s).
fn demo_recording() -> &'static DemoRecording {
    static R: OnceLock<DemoRecording> = OnceLock::new();
    R.get_or_init(|| record_demo("rec", 4.0))
}

#[test]
fn demo_recording_is_complete_gap_free_and_readable_by_python() {
    let _g = serial();
    let rec = demo_recording();
    let i = inspect_json(&rec.file);
    for topic in DEMO_TOPICS {
        assert!(
            channel_messages(&i, topic) > 0,
            "{topic}: no messages in {i:#}"
        );
    }
    // ~4 s of 90 Hz landmarks and 500 Hz states.
    assert!(
        channel_messages(&i, "teleop/right/landmarks") > 250,
        "{i:#}"
    );
    assert!(
        channel_messages(&i, "teleop/right/shadow/state") > 1500,
        "{i:#}"
    );
    // Zero sequence gaps at the default load, on every channel.
    let gaps = i["gaps"].as_object().expect("gaps metadata");
    for topic in DEMO_TOPICS {
        let g = gaps[*topic]
            .as_str()
            .unwrap_or_else(|| panic!("{topic}: no gaps entry"));
        assert!(g.contains(" gaps=0 "), "{topic}: {g}");
    }
    assert!(
        !gaps.keys().any(|k| k.contains('#')),
        "some source lost messages: {gaps:?}"
    );
    // Self-describing: the config and both hand specs are attached.
    let attachments: Vec<&str> = i["attachments"]
        .as_array()
        .expect("attachments")
        .iter()
        .filter_map(Value::as_str)
        .collect();
    for a in [
        "teleopd.toml",
        "hand-specs/shadow_right.toml",
        "hand-specs/inspire_right.toml",
    ] {
        assert!(attachments.contains(&a), "{a} not in {attachments:?}");
    }
    assert!(
        i["config_text"]
            .as_str()
            .is_some_and(|t| t.contains("[[hand]]"))
    );

    // The PyPI `mcap` reader decodes every channel against its schema.
    let python = repo_root().join(".venv/bin/python");
    assert!(
        python.exists(),
        "{} missing: run scripts/python-env.sh (scripts/test.sh does)",
        python.display()
    );
    let script = repo_root().join("daemon/recorder/tests/read_with_python.py");
    let o = Command::new(&python)
        .arg(&script)
        .arg(&rec.file)
        .output()
        .expect("python");
    assert!(o.status.success(), "{}", output_text(&o));
    let bus_messages: u64 = i["channels"]
        .as_array()
        .expect("channels")
        .iter()
        .filter(|c| {
            c["schema"]
                .as_str()
                .is_some_and(|s| s.starts_with("teleopd."))
        })
        .map(|c| c["messages"].as_u64().unwrap_or(0))
        .sum();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains(&format!("messages={bus_messages} ")),
        "python read {out}, inspect counts {bus_messages}"
    );
}

#[test]
fn replay_drives_the_simulated_hands() {
    let _g = serial();
    let rec = demo_recording();
    let session = read_session(&rec.file).expect("reading the demo recording");
    let command_topic = service::command("right", "shadow");
    let ci = session.channel(&command_topic).expect("a command channel");
    let recorded: HashMap<u64, HandCommand> = session
        .messages
        .iter()
        .filter(|m| m.channel == ci)
        .filter_map(|m| match m.msg {
            BusMessage::Command(c) => Some((c.header.sequence, c)),
            _ => None,
        })
        .collect();
    assert!(recorded.len() > 250);

    // The demo's hands and retarget stage, fed by a tracker that stays silent:
    // only the replay moves them.
    let port = free_udp_port();
    let demo = demo_config();
    let start = demo.find("[[source]]").expect("a source block");
    let end = start + demo[start..].find("[wrist]").expect("a [wrist] block");
    let mut config = demo.clone();
    config.replace_range(
        start..end,
        &format!("[[source]]\nkind = \"udp\"\nname = \"vr\"\nbind = \"127.0.0.1:{port}\"\n\n"),
    );
    let config = config.replace("enabled = true", "enabled = false");
    let prefix = unique_prefix("rpl");
    let mut d = Daemon::start(&prefix, Some(&config));
    d.wait_all_up(4);
    let bus = observer(&prefix);
    let commands = bus.inlet::<HandCommand>(&command_topic).expect("inlet");
    let states = bus
        .inlet::<HandState>(&service::state("right", "shadow"))
        .expect("inlet");

    let mut replay = Command::new(teleopd_bin());
    replay
        .arg("replay")
        .arg(&rec.file)
        .args([
            "--speed",
            "2",
            "--topics",
            "teleop/right/landmarks,teleop/right/wrist_pose",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    daemon_env(&mut replay, &prefix, &d.run_dir);
    let mut child = replay.spawn().expect("teleopd replay");
    let mut got: Vec<HandCommand> = Vec::new();
    // States received after the first command, with when they arrived.
    let mut states_seen: Vec<(u64, HandState)> = Vec::new();
    let mut last_command_at = 0;
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut finished_at = None;
    // Keep reading a little after the replay ends (the last commands).
    while finished_at.is_none_or(|t: Instant| t.elapsed() < Duration::from_millis(80)) {
        while let Some(c) = commands.try_recv().expect("recv") {
            got.push(c);
            last_command_at = teleopd_bus::monotonic_ns();
        }
        while let Some(s) = states.try_recv().expect("recv") {
            if !got.is_empty() {
                states_seen.push((teleopd_bus::monotonic_ns(), s));
            }
        }
        if finished_at.is_none() && child.try_wait().expect("wait").is_some() {
            finished_at = Some(Instant::now());
        }
        assert!(Instant::now() < deadline, "replay did not finish");
        std::thread::sleep(Duration::from_micros(500));
    }
    // While commands flowed: up to 50 ms after the last one (the watchdog
    // holds after 100 ms without commands; the replay lingers 300 ms).
    let during: Vec<HandState> = states_seen
        .iter()
        .filter(|(t, _)| *t <= last_command_at + 50_000_000)
        .map(|(_, s)| *s)
        .collect();
    let out = child.wait_with_output().expect("replay output");
    assert!(out.status.success(), "{}", output_text(&out));

    // Downstream cannot tell a replay from the live source: the same inputs
    // give the same commands, bit for bit, for every frame.
    assert!(
        got.len() as f64 >= 0.95 * recorded.len() as f64,
        "{} commands from the replay, {} recorded",
        got.len(),
        recorded.len()
    );
    // The recorded run was stopped with SIGTERM: its retarget stage may have
    // stopped before answering the last frame or two, which the replay
    // answers. Anything else must have been recorded.
    let last_recorded = recorded.keys().max().copied().unwrap_or(0);
    let mut same = 0;
    let mut compared = 0;
    for c in &got {
        let Some(r) = recorded.get(&c.header.sequence) else {
            assert!(
                c.header.sequence > last_recorded,
                "command for frame {} not recorded",
                c.header.sequence
            );
            continue;
        };
        compared += 1;
        assert_eq!(c.kind, command_kind::POSITIONS);
        let n = c.count as usize;
        if c.positions[..n]
            .iter()
            .zip(&r.positions[..n])
            .all(|(a, b)| a.to_bits() == b.to_bits())
        {
            same += 1;
        }
    }
    assert!(
        got.len() - compared <= 3,
        "{} unrecorded tail commands",
        got.len() - compared
    );
    assert_eq!(
        same, compared,
        "replayed commands differ from the recorded ones"
    );

    // The simulated hand followed them: active watchdog while commands flowed,
    // real motion (the demo closes a fist), and it applied the last command.
    assert!(!during.is_empty());
    let active = during
        .iter()
        .filter(|s| s.watchdog == watchdog::ACTIVE)
        .count();
    assert!(
        active as f64 >= 0.95 * during.len() as f64,
        "watchdog not active during the replay: {active} of {}",
        during.len()
    );
    let n = during[0].count as usize;
    let range = (0..n)
        .map(|j| {
            let (lo, hi) = during.iter().fold((f64::MAX, f64::MIN), |(lo, hi), s| {
                (lo.min(s.position[j]), hi.max(s.position[j]))
            });
            hi - lo
        })
        .fold(0.0, f64::max);
    assert!(
        range > 0.5,
        "the hand barely moved: largest joint range {range} rad"
    );
    let last = got.last().expect("commands");
    assert!(
        during
            .iter()
            .any(|s| s.last_command_sequence == last.header.sequence),
        "the hand never applied the last replayed command"
    );
}

#[test]
fn sigkill_of_the_recorder_leaves_a_recoverable_file() {
    let _g = serial();
    let mut d = Daemon::start(&unique_prefix("kil"), Some(&demo_config()));
    let doc = d.wait_all_up(5);
    let recorder_pid = stage_pid(&doc, "recorder");
    // Two and a half seconds: at least two flushes (every second).
    std::thread::sleep(Duration::from_millis(2500));
    signal(recorder_pid, Signal::SIGKILL);
    d.wait_status("recorder restarted", Duration::from_secs(10), |doc| {
        field(doc, "recorder", "restarts") >= 1
            && stage(doc, "recorder")["up"] == true
            && stage_pid(doc, "recorder") != recorder_pid
    });
    std::thread::sleep(Duration::from_millis(1500));
    let (exit, _) = d
        .stop_with(Signal::SIGTERM, Duration::from_secs(10))
        .expect("teleopd run stops on SIGTERM");
    assert!(exit.success(), "{exit}\n{}", d.stderr());

    let files = recordings(&d.dir.path().join("sessions"));
    assert_eq!(
        files.len(),
        2,
        "the killed file and the restarted one: {files:?}"
    );
    let (killed, restarted) = (&files[0], &files[1]);

    // The killed file has no footer: a clear error that says what to do.
    let o = teleopd(&["inspect"], killed);
    assert!(!o.status.success());
    let msg = output_text(&o);
    assert!(msg.contains("teleopd recover"), "{msg}");
    assert!(msg.contains(&*killed.to_string_lossy()), "{msg}");

    let out = d.dir.path().join("recovered.mcap");
    let o = Command::new(teleopd_bin())
        .arg("recover")
        .arg(killed)
        .arg("-o")
        .arg(&out)
        .output()
        .expect("teleopd recover");
    assert!(o.status.success(), "{}", output_text(&o));
    let i = inspect_json(&out);
    // Everything up to the last flush (≥ 1 s of the ~2.5 s) survived.
    let landmarks = channel_messages(&i, "teleop/right/landmarks");
    let states = channel_messages(&i, "teleop/right/shadow/state");
    assert!(landmarks >= 90, "{landmarks} landmark frames recovered");
    assert!(states >= 500, "{states} shadow states recovered");
    assert!(i["config_text"].as_str().is_some(), "config lost");
    // And the recovered messages decode (replay reads them all).
    let session = read_session(&out).expect("the recovered file reads back");
    assert!(session.messages.len() as u64 >= landmarks + states);

    // The restarted recorder wrote a complete file of its own.
    let i = inspect_json(restarted);
    assert!(
        channel_messages(&i, "teleop/right/shadow/state") > 250,
        "{i:#}"
    );
}

#[test]
fn a_stream_that_appears_later_is_recorded_too() {
    let _g = serial();
    let prefix = unique_prefix("dis");
    let mut d = Daemon::start(&prefix, Some(&demo_config()));
    d.wait_all_up(5);
    // A plug-in (this test) starts publishing a stream the demo does not have:
    // a left Shadow hand's state, 2.5 s at 200 Hz.
    let topic = service::state("left", "shadow");
    let bus = observer(&prefix);
    let outlet = bus.outlet::<HandState>(&topic).expect("outlet");
    let mut m = <HandState as teleopd_recorder::Message>::zeroed();
    m.hand_spec = teleopd_ipc_schemas::Name::new("shadow_left");
    m.count = 24;
    let start = Instant::now();
    let mut seq = 0;
    while start.elapsed() < Duration::from_millis(2500) {
        let t = teleopd_bus::monotonic_ns();
        m.header = teleopd_ipc_schemas::Header::new(0x5eed, seq, t, t);
        m.position[3] = seq as f64 * 1e-3;
        outlet.send(&m).expect("send");
        seq += 1;
        std::thread::sleep(Duration::from_millis(5));
    }
    let (exit, _) = d
        .stop_with(Signal::SIGTERM, Duration::from_secs(10))
        .expect("teleopd run stops on SIGTERM");
    assert!(exit.success(), "{exit}\n{}", d.stderr());
    let files = recordings(&d.dir.path().join("sessions"));
    assert_eq!(files.len(), 1, "{files:?}");
    let i = inspect_json(&files[0]);
    // Found within about a second (the recorder lists the bus once a second);
    // everything after that is in the file, without gaps.
    let n = channel_messages(&i, &topic);
    assert!(
        (150..=seq).contains(&n),
        "{n} of {seq} late-stream messages recorded"
    );
    let g = i["gaps"][&topic]
        .as_str()
        .expect("gaps entry for the late stream");
    assert!(g.contains(" gaps=0 "), "{g}");
    // With the Foxglove JointState derived from it, named from shadow_left.
    let js = format!("{topic}/joint_state");
    assert_eq!(channel_messages(&i, &js), n, "{i:#}");
    // And the demo's own streams are unaffected.
    assert!(channel_messages(&i, "teleop/right/shadow/state") > 1000);
}

#[test]
fn an_unwritable_recording_path_stops_recording_not_the_pipeline() {
    let _g = serial();
    // A path below a regular file cannot be created, not even by root.
    let blocker = tempfile::NamedTempFile::new().expect("temp file");
    let dir = blocker.path().join("sessions");
    let config = demo_config().replacen(
        "dir = \"sessions\"",
        &format!("dir = \"{}\"", dir.display()),
        1,
    );
    assert!(config.contains(&*dir.to_string_lossy()));
    let mut d = Daemon::start(&unique_prefix("unw"), Some(&config));
    // Not held up by the recorder: every stage up well within the supervisor's
    // 5 s wait for a recorder that never subscribes.
    let started = Instant::now();
    d.wait_all_up(5);
    assert!(
        started.elapsed() < Duration::from_secs(4),
        "{:?}",
        started.elapsed()
    );
    // Commands keep reaching the hands; the recorder stays up, idle, flagged.
    let doc = d.wait_status("hands receive commands", Duration::from_secs(10), |doc| {
        field(doc, "hand-shadow_right", "received") > 50 && counter(doc, "recorder", "failed") == 1
    });
    assert_eq!(field(&doc, "recorder", "restarts"), 0, "{doc:#}");
    assert_eq!(stage(&doc, "recorder")["up"], true);
    let (exit, _) = d
        .stop_with(Signal::SIGTERM, Duration::from_secs(10))
        .expect("teleopd run stops on SIGTERM");
    assert!(exit.success(), "{exit}\n{}", d.stderr());
    let log = d.stderr();
    assert!(
        log.contains("recording stopped") && log.contains(&*dir.to_string_lossy()),
        "{log}"
    );
}
