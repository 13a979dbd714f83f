//! The TransDexNet path end to end, as processes: the shipped video →
//! camera → landmark stage (the crop) → infer stage (the shipped tiny model)
//! → retarget's filter chain → simulated Shadow and Inspire hands. And what
//! it does with a model that misbehaves (NaN, far outside the limits, the
//! wrong joints: hand-written models, `teleopd_tests::onnx_fixture`) and
//! with an infer stage killed with SIGKILL.

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use nix::sys::signal::Signal;
use teleopd_bus::{Inlet, monotonic_ns};
use teleopd_ipc_schemas::{
    HandCommand, HandState, JointPrediction, JointTargets, command_kind, filter_outcome, service,
    watchdog,
};
use teleopd_tests::{load_spec, onnx_fixture, repo_root, teleopd_bin};

mod harness;
use harness::*;

const STAGES: usize = 6; // hands ×2, retarget, infer, landmarks, camera

/// The pipeline of config/camera-transdexnet.toml with `model`, absolute
/// paths (the daemon runs in a temp dir), no recorder, the lite landmark
/// model (quicker on a busy machine), and `backoff_ms` between restarts.
fn config(model: &Path, backoff_ms: u64) -> String {
    let root = repo_root();
    let models = root.join("models/mediapipe");
    assert!(
        models.join("palm_detection_lite.onnx").is_file(),
        "{}: no models; run scripts/hand-models.sh",
        models.display()
    );
    format!(
        "[daemon]\nstatus_interval_ms = 200\nrestart_backoff_ms = {backoff_ms}\n\n\
         [recorder]\nenabled = false\n\n\
         [[camera]]\nname = \"video\"\nkind = \"video\"\npath = \"{}\"\nloop = true\n\n\
         [[landmarks]]\ncamera = \"video\"\nmodel = \"lite\"\nmodels = \"{}\"\n\n\
         [[infer]]\ncamera = \"video\"\nspec = \"shadow_right\"\nmodel = \"{}\"\n\n\
         [[hand]]\nspec = \"shadow_right\"\nsource = \"infer\"\n\n\
         [[hand]]\nspec = \"inspire_right\"\nfrom_shadow = \"shadow_right\"\n",
        root.join("data/video/human_hand.mp4").display(),
        models.display(),
        model.display()
    )
}

fn shipped_model() -> std::path::PathBuf {
    repo_root().join("model/shipped/transdexnet-tiny.onnx")
}

fn shadow_joints() -> Vec<String> {
    load_spec("shadow_right")
        .dofs
        .iter()
        .filter(|d| d.locked.is_none())
        .map(|d| d.name.clone())
        .collect()
}

fn write_model(
    dir: &Path,
    name: &str,
    joints: &[String],
    weight: f32,
    bias: f32,
) -> std::path::PathBuf {
    let names: Vec<&str> = joints.iter().map(String::as_str).collect();
    let path = dir.join(name);
    std::fs::write(&path, onnx_fixture::joint_model(&names, weight, bias)).unwrap();
    path
}

fn drain<T: std::fmt::Debug + Copy + teleopd_bus::ZeroCopySend + 'static>(
    inlet: &Inlet<T>,
    into: &mut Vec<T>,
) {
    while let Ok(Some(m)) = inlet.try_recv() {
        into.push(m);
    }
}

#[test]
fn the_transdexnet_demo_drives_both_hands_with_filtered_model_joints() {
    let _g = serial();
    let prefix = unique_prefix("infer");
    let mut d = Daemon::start(&prefix, Some(&config(&shipped_model(), 100)));
    d.wait_all_up(STAGES);
    let bus = observer(&prefix);
    let predicted: Inlet<JointPrediction> =
        bus.inlet(&service::predicted("right", "shadow")).unwrap();
    let targets: Inlet<JointTargets> = bus.inlet(&service::targets("right", "shadow")).unwrap();
    let shadow_cmd: Inlet<HandCommand> = bus.inlet(&service::command("right", "shadow")).unwrap();
    let inspire_cmd: Inlet<HandCommand> = bus.inlet(&service::command("right", "inspire")).unwrap();
    let states: [Inlet<HandState>; 2] = [
        bus.inlet(&service::state("right", "shadow")).unwrap(),
        bus.inlet(&service::state("right", "inspire")).unwrap(),
    ];
    let (mut p, mut t, mut sc, mut ic) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut st: [Vec<HandState>; 2] = [Vec::new(), Vec::new()];
    let end = Instant::now() + Duration::from_secs(60);
    while Instant::now() < end && (t.len() < 40 || ic.len() < 40) {
        std::thread::sleep(Duration::from_millis(20));
        drain(&predicted, &mut p);
        drain(&targets, &mut t);
        drain(&shadow_cmd, &mut sc);
        drain(&inspire_cmd, &mut ic);
        for (i, s) in states.iter().enumerate() {
            drain(s, &mut st[i]);
        }
    }
    assert!(
        t.len() >= 40 && ic.len() >= 40,
        "{} targets, {} Inspire commands in 60 s\n{}",
        t.len(),
        ic.len(),
        d.stderr()
    );
    let shadow = load_spec("shadow_right");
    let inspire = load_spec("inspire_right");
    // The targets' raw joints are the model's, as it published them.
    let valid: Vec<&JointPrediction> = p.iter().filter(|m| m.valid == 1).collect();
    assert!(!valid.is_empty(), "no prediction with a hand");
    let mut matched = 0;
    for tm in &t {
        if let Some(pm) = valid
            .iter()
            .find(|m| m.header.sequence == tm.header.sequence)
        {
            let n = shadow.dofs.len();
            assert_eq!(pm.count as usize, n);
            assert_eq!(&tm.raw[..n], &pm.joints[..n], "raw = the model's output");
            assert_eq!(tm.header.capture_time_ns, pm.header.capture_time_ns);
            matched += 1;
        }
    }
    assert!(
        matched > 10,
        "{matched} targets matched to their predictions"
    );
    // Every command finite and within the spec's limits.
    for c in &sc {
        assert_eq!(c.kind, command_kind::POSITIONS);
        for (i, dof) in shadow.dofs.iter().enumerate() {
            let q = c.positions[i];
            assert!(
                q.is_finite() && q >= dof.lower - 1e-9 && q <= dof.upper + 1e-9,
                "{}: {q} outside [{}, {}]",
                dof.name,
                dof.lower,
                dof.upper
            );
        }
    }
    for c in &ic {
        assert_eq!(c.kind, command_kind::REGISTERS);
        for k in 0..inspire.actuators.len() {
            let a = c.registers.angle[k];
            assert!((0..=1000).contains(&a), "actuator {k}: register {a}");
        }
    }
    // Both hands follow: ACTIVE, and the Shadow hand moves with the model.
    for (i, s) in st.iter().enumerate() {
        assert!(
            s.iter()
                .rev()
                .take(20)
                .all(|m| m.watchdog == watchdog::ACTIVE),
            "hand {i} not ACTIVE"
        );
    }
    let doc = d.wait_all_up(STAGES);
    assert!(counter(&doc, "infer-shadow_right", "inferred") > 10);
    assert_eq!(counter(&doc, "infer-shadow_right", "non_finite"), 0);
    // Its capture → publish latency is in the status.
    let p50 = stage(&doc, "infer-shadow_right")["latency_us"]["p50"].as_f64();
    assert!(
        p50.is_some_and(|v| v > 0.0),
        "{}",
        stage(&doc, "infer-shadow_right")
    );
}

#[test]
fn a_model_emitting_nan_or_values_far_outside_the_limits_is_held_and_counted() {
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let joints = shadow_joints();
    for (name, weight, bias, counted) in [
        ("nan.onnx", f32::NAN, 0.0, "non_finite"),
        ("far.onnx", 0.0, 50.0, "inferred"),
    ] {
        let model = write_model(dir.path(), name, &joints, weight, bias);
        let prefix = unique_prefix("infernan");
        let mut d = Daemon::start(&prefix, Some(&config(&model, 100)));
        d.wait_all_up(STAGES);
        let bus = observer(&prefix);
        let states: Inlet<HandState> = bus.inlet(&service::state("right", "shadow")).unwrap();
        let commands: Inlet<HandCommand> = bus.inlet(&service::command("right", "shadow")).unwrap();
        let targets: Inlet<JointTargets> = bus.inlet(&service::targets("right", "shadow")).unwrap();
        let doc = d.wait_status(
            &format!("{name}: held and counted"),
            Duration::from_secs(60),
            |doc| {
                stage(doc, "infer-shadow_right")["counters"][counted]
                    .as_u64()
                    .is_some_and(|n| n >= 10)
                    && stage(doc, "retarget")["counters"]["filter_held"]
                        .as_u64()
                        .is_some_and(|n| n >= 10)
            },
        );
        if name == "nan.onnx" {
            assert!(counter(&doc, "infer-shadow_right", "non_finite") >= 10);
        }
        // Nothing the model said reached the hand: every command is the
        // held one (the rest pose the chain starts from), finite, in limits,
        // and every target says why it was held.
        let (mut cmds, mut tgts) = (Vec::new(), Vec::new());
        // The counts above may be reached before this test's inlets saw
        // anything: collect a few frames' worth after them.
        let end = Instant::now() + Duration::from_secs(30);
        while tgts.len() < 5 && Instant::now() < end {
            std::thread::sleep(Duration::from_millis(20));
            drain(&commands, &mut cmds);
            drain(&targets, &mut tgts);
        }
        assert!(!tgts.is_empty(), "{name}: no targets\n{}", d.stderr());
        let want = if name == "nan.onnx" {
            filter_outcome::REJECTED_NON_FINITE
        } else {
            filter_outcome::REJECTED_OUT_OF_RANGE
        };
        assert!(
            tgts.iter().all(|t| t.filter == want),
            "{name}: filter outcomes {:?}",
            tgts.iter().map(|t| t.filter).collect::<Vec<_>>()
        );
        let rest = load_spec("shadow_right").rest_pose();
        for c in &cmds {
            assert_eq!(
                &c.positions[..rest.len()],
                &rest[..],
                "{name}: a command moved"
            );
        }
        let mut seen = Vec::new();
        std::thread::sleep(Duration::from_millis(300));
        drain(&states, &mut seen);
        let shadow = load_spec("shadow_right");
        for s in &seen {
            for (i, joint) in shadow.state_joints().enumerate() {
                let q = s.position[i];
                let jt = &shadow.joints[joint];
                assert!(
                    q.is_finite() && q >= jt.lower - 1e-6 && q <= jt.upper + 1e-6,
                    "{name}: {} at {q}",
                    jt.name
                );
            }
        }
        let retarget = stage(&doc, "retarget");
        assert!(
            retarget["holding"].to_string().contains("shadow_right"),
            "{name}: retarget does not say it holds the hand: {retarget}"
        );
    }
}

#[test]
fn a_wrong_model_is_refused_naming_what_was_expected_and_found() {
    let dir = tempfile::tempdir().unwrap();
    let joints = shadow_joints();
    let check = |model: &Path| {
        let cfg = dir.path().join("c.toml");
        std::fs::write(&cfg, config(model, 100)).unwrap();
        Command::new(teleopd_bin())
            .arg("check")
            .arg(&cfg)
            .output()
            .unwrap()
    };
    // A model that runs, with the contract: accepted.
    let good = write_model(dir.path(), "good.onnx", &joints, 0.0, 0.0);
    let o = check(&good);
    assert!(o.status.success(), "{}", output_text(&o));
    assert!(
        output_text(&o).contains("drives its 22 joints"),
        "{}",
        output_text(&o)
    );
    // Twenty joints: the output shape is wrong.
    let short = write_model(dir.path(), "short.onnx", &joints[..20], 0.0, 0.0);
    let o = check(&short);
    assert!(!o.status.success());
    let text = output_text(&o);
    assert!(text.contains("[1, 22]") && text.contains("20"), "{text}");
    // The joints in another order.
    let mut swapped = joints.clone();
    swapped.swap(0, 1);
    let o = check(&write_model(dir.path(), "swapped.onnx", &swapped, 0.0, 0.0));
    assert!(!o.status.success());
    let text = output_text(&o);
    assert!(
        text.contains("transdexnet.joint_names = FFJ4,FFJ3") && text.contains("FFJ3,FFJ4"),
        "{text}"
    );
    // MediaPipe's landmark model is not a TransDexNet model.
    let o = check(&repo_root().join("models/mediapipe/hand_landmark_lite.onnx"));
    assert!(!o.status.success());
    assert!(output_text(&o).contains("expected"), "{}", output_text(&o));
    // Not a model at all.
    let junk = dir.path().join("junk.onnx");
    std::fs::write(&junk, b"not a model").unwrap();
    let o = check(&junk);
    assert!(!o.status.success());
    assert!(output_text(&o).contains("junk.onnx"), "{}", output_text(&o));
}

#[test]
fn a_killed_infer_stage_takes_the_hands_to_safety_and_is_restarted() {
    let _g = serial();
    let prefix = unique_prefix("inferkill");
    // A restart slower than the watchdog's hold and ramp delays, so the
    // hands pass through both before commands return.
    let mut d = Daemon::start(&prefix, Some(&config(&shipped_model(), 2500)));
    d.wait_all_up(STAGES);
    let bus = observer(&prefix);
    let states: Inlet<HandState> = bus.inlet(&service::state("right", "shadow")).unwrap();
    let mut seen: Vec<(u64, u8)> = Vec::new();
    let pump = |seen: &mut Vec<(u64, u8)>, for_: Duration| {
        let end = Instant::now() + for_;
        while Instant::now() < end {
            while let Ok(Some(s)) = states.try_recv() {
                seen.push((s.header.capture_time_ns, s.watchdog));
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    };
    let active_after = |seen: &[(u64, u8)], t: u64| {
        seen.len() >= 5
            && seen
                .iter()
                .rev()
                .take(5)
                .all(|&(c, w)| c > t && w == watchdog::ACTIVE)
    };
    let end = Instant::now() + Duration::from_secs(60);
    while !active_after(&seen, 0) && Instant::now() < end {
        pump(&mut seen, Duration::from_millis(100));
    }
    assert!(active_after(&seen, 0), "never ACTIVE\n{}", d.stderr());
    let doc = d.wait_all_up(STAGES);
    let pid = stage_pid(&doc, "infer-shadow_right");
    let t_kill = monotonic_ns();
    signal(pid, Signal::SIGKILL);
    let end = Instant::now() + Duration::from_secs(60);
    let mut back = false;
    while Instant::now() < end {
        pump(&mut seen, Duration::from_millis(100));
        let doc = d.status().unwrap_or_default();
        let restarted = doc["stages"].as_array().is_some_and(|s| {
            s.iter().any(|s| {
                s["name"] == "infer-shadow_right"
                    && s["up"] == true
                    && s["pid"].as_i64().is_some_and(|p| p as i32 != pid)
            })
        });
        if restarted && active_after(&seen, t_kill) {
            back = true;
            break;
        }
    }
    let first = |state: u8| {
        seen.iter()
            .find(|&&(c, w)| c > t_kill && w == state)
            .map(|&(c, _)| (c - t_kill) as f64 * 1e-9)
    };
    let (hold, safe) = (first(watchdog::HOLD), first(watchdog::SAFE_RAMP));
    assert!(hold.is_some(), "no HOLD after the infer stage was killed");
    assert!(safe.is_some(), "no SAFE_RAMP (HOLD after {hold:?} s)");
    assert!(hold < safe, "HOLD {hold:?} s before SAFE_RAMP {safe:?} s");
    assert!(back, "not restarted and ACTIVE again\n{}", d.stderr());
    let doc = d.wait_all_up(STAGES);
    assert!(field(&doc, "infer-shadow_right", "restarts") >= 1);

    // A killed camera comes back with its frame numbering started afresh:
    // the infer stage follows it (frames are ordered by capture time).
    let camera = stage_pid(&doc, "camera-video");
    let inferred = counter(&doc, "infer-shadow_right", "inferred");
    signal(camera, Signal::SIGKILL);
    d.wait_status(
        "the model runs on the restarted camera's frames",
        Duration::from_secs(60),
        |doc| {
            let infer = stage(doc, "infer-shadow_right");
            let cam = stage(doc, "camera-video");
            cam["pid"].as_i64().is_some_and(|p| p as i32 != camera)
                && infer["counters"]["inferred"]
                    .as_u64()
                    .is_some_and(|n| n >= inferred + 20)
        },
    );
}

/// A recording of the model-driven pipeline holds the model's raw joints
/// and the frames: `teleopd replay --rerun infer` runs the model again on
/// the recorded frames with the recorded crops and gets the same joints bit
/// for bit, and `--rerun retarget` reproduces every Shadow and Inspire
/// target and command from them.
#[test]
fn a_recorded_model_run_reruns_infer_and_retarget_bit_for_bit() {
    let _g = serial();
    let text = config(&shipped_model(), 100).replace(
        "[recorder]\nenabled = false\n",
        "[recorder]\nenabled = true\ndir = \"sessions\"\nframes = \"raw\"\n",
    );
    let mut d = Daemon::start(&unique_prefix("inferrec"), Some(&text));
    d.wait_all_up(STAGES + 1);
    d.wait_status("predictions flowing", Duration::from_secs(60), |doc| {
        stage(doc, "retarget")["published"]
            .as_u64()
            .is_some_and(|n| n >= 60)
    });
    let (exit, _) = d
        .stop_with(Signal::SIGTERM, Duration::from_secs(10))
        .expect("teleopd run stops on SIGTERM");
    assert!(exit.success(), "{exit}\n{}", d.stderr());
    let files = recordings(&d.dir.path().join("sessions"));
    assert_eq!(files.len(), 1, "{files:?}");
    let o = Command::new(teleopd_bin())
        .args(["inspect", "--json"])
        .arg(&files[0])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", output_text(&o));
    let doc: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let predicted = doc["channels"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["topic"] == "teleop/right/shadow/predicted")
        .unwrap_or_else(|| panic!("no prediction channel: {doc}"));
    assert!(predicted["messages"].as_u64().unwrap() > 10, "{predicted}");
    let o = Command::new(teleopd_bin())
        .args(["replay", "--rerun", "retarget"])
        .arg(&files[0])
        .output()
        .unwrap();
    let text = output_text(&o);
    assert!(o.status.success(), "{text}");
    assert!(text.contains("bit-identical"), "{text}");
    assert!(text.contains("teleop/right/inspire/command"), "{text}");
    let o = Command::new(teleopd_bin())
        .args(["replay", "--rerun", "infer"])
        .arg(&files[0])
        .output()
        .unwrap();
    let text = output_text(&o);
    assert!(o.status.success(), "{text}");
    let line = text
        .lines()
        .find(|l| l.starts_with("rerun infer shadow_right"))
        .unwrap_or_else(|| panic!("{text}"));
    let number = |key: &str| -> u64 {
        let rest = &line[line.find(key).unwrap_or_else(|| panic!("{key}: {line}")) + key.len()..];
        rest.split_whitespace().next().unwrap().parse().unwrap()
    };
    eprintln!("{text}");
    assert!(number("  rerun ") >= 10, "{line}");
    assert_eq!(number("  rerun "), number("bit-identical "), "{text}");
    assert_eq!(number("  differ "), 0, "{text}");
}

/// HandIK and the model side by side on one camera (the layout of
/// config/camera-compare.toml): two simulated Shadow hands of one spec, told
/// apart by `name`, each driven by its own path from the same frames.
#[test]
fn handik_and_the_model_drive_two_shadow_hands_side_by_side() {
    let _g = serial();
    let text = config(&shipped_model(), 100).replace(
        "[[hand]]\nspec = \"shadow_right\"\nsource = \"infer\"\n",
        "[[hand]]\nspec = \"shadow_right\"\nmode = \"vector\"\n\n\
         [[hand]]\nspec = \"shadow_right\"\nname = \"shadow_model\"\nsource = \"infer\"\n",
    );
    assert!(text.contains("shadow_model"));
    let prefix = unique_prefix("infercmp");
    let mut d = Daemon::start(&prefix, Some(&text));
    d.wait_all_up(STAGES + 1);
    let bus = observer(&prefix);
    let handik: Inlet<JointTargets> = bus.inlet(&service::targets("right", "shadow")).unwrap();
    let model: Inlet<JointTargets> = bus
        .inlet(&service::targets("right", "shadow_model"))
        .unwrap();
    let states: Inlet<HandState> = bus.inlet(&service::state("right", "shadow_model")).unwrap();
    let (mut a, mut b, mut s) = (Vec::new(), Vec::new(), Vec::new());
    let end = Instant::now() + Duration::from_secs(60);
    while Instant::now() < end && (a.len() < 30 || b.len() < 30) {
        std::thread::sleep(Duration::from_millis(20));
        drain(&handik, &mut a);
        drain(&model, &mut b);
        drain(&states, &mut s);
    }
    assert!(
        a.len() >= 30 && b.len() >= 30,
        "HandIK {} targets, model {}\n{}",
        a.len(),
        b.len(),
        d.stderr()
    );
    // Both from the same camera frames: capture times in common.
    let common = b
        .iter()
        .filter(|t| {
            a.iter()
                .any(|u| u.header.capture_time_ns == t.header.capture_time_ns)
        })
        .count();
    assert!(common >= 10, "{common} frames seen by both paths");
    // The HandIK hand solves (iterations), the model hand does not.
    assert!(a.iter().any(|t| t.iterations > 0));
    assert!(b.iter().all(|t| t.iterations == 0));
    assert!(
        s.iter()
            .rev()
            .take(10)
            .all(|m| m.watchdog == watchdog::ACTIVE)
    );
    let doc = d.wait_all_up(STAGES + 1);
    assert!(field(&doc, "hand-shadow_model", "published") > 0);
}
