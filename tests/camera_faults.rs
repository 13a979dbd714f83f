//! The camera path under faults: a camera that freezes (SIGSTOP: a stalled
//! or unplugged camera looks the same downstream — no frames) takes the
//! hands through HOLD to SAFE_RAMP like any loss of input, and they come
//! back when frames do, with tracking started afresh; a killed camera or
//! landmark stage is restarted and the hands come back. Runs the real
//! pipeline on the shipped video (models from scripts/hand-models.sh).

use std::time::{Duration, Instant};

use nix::sys::signal::Signal;
use teleopd_bus::{Inlet, monotonic_ns};
use teleopd_ipc_schemas::{HandState, service, watchdog};
use teleopd_tests::repo_root;

mod harness;
use harness::*;

fn config() -> String {
    let root = repo_root();
    let models = root.join("models/mediapipe");
    assert!(
        models.join("palm_detection_full.onnx").is_file(),
        "{}: no models; run scripts/hand-models.sh",
        models.display()
    );
    format!(
        "[daemon]\nstatus_interval_ms = 200\nrestart_backoff_ms = 100\n\n[recorder]\nenabled = false\n\n\
         [[camera]]\nname = \"video\"\nkind = \"video\"\npath = \"{}\"\n\n\
         [[landmarks]]\ncamera = \"video\"\nmodel = \"lite\"\nmodels = \"{}\"\n\n\
         [[hand]]\nspec = \"shadow_right\"\n",
        root.join("data/video/human_hand.mp4").display(),
        models.display()
    )
}

/// The watchdog states of the Shadow hand with their capture times.
struct States {
    inlet: Inlet<HandState>,
    seen: Vec<(u64, u8)>,
}

impl States {
    fn pump(&mut self, d: Duration) {
        let end = Instant::now() + d;
        while Instant::now() < end {
            while let Ok(Some(s)) = self.inlet.try_recv() {
                self.seen.push((s.header.capture_time_ns, s.watchdog));
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Pump until the hand is ACTIVE again after `t`; false after `timeout`.
    fn active_after(&mut self, t: u64, timeout: Duration) -> bool {
        let end = Instant::now() + timeout;
        while Instant::now() < end {
            self.pump(Duration::from_millis(50));
            if self
                .seen
                .iter()
                .rev()
                .take(5)
                .all(|&(c, w)| c > t && w == watchdog::ACTIVE)
                && self.seen.len() >= 5
            {
                return true;
            }
        }
        false
    }

    fn first(&self, state: u8, from: u64) -> Option<f64> {
        self.seen
            .iter()
            .find(|&&(c, w)| c > from && w == state)
            .map(|&(c, _)| (c - from) as f64 * 1e-9)
    }
}

#[test]
fn a_frozen_or_killed_camera_path_takes_the_hands_to_safety_and_back() {
    let _g = serial();
    let prefix = unique_prefix("camfault");
    let mut d = Daemon::start(&prefix, Some(&config()));
    d.wait_all_up(4);
    let bus = observer(&prefix);
    let mut states = States {
        inlet: bus.inlet(&service::state("right", "shadow")).unwrap(),
        seen: Vec::new(),
    };
    assert!(
        states.active_after(0, Duration::from_secs(30)),
        "the hand never became ACTIVE from the camera's landmarks\n{}",
        d.stderr()
    );

    // Freeze the camera longer than the watchdog's hold and safe-ramp delays.
    let doc = d.wait_all_up(4);
    let camera = stage_pid(&doc, "camera-video");
    let resets_before = counter(&doc, "landmarks-video", "tracking_resets");
    let t_stop = monotonic_ns();
    signal(camera, Signal::SIGSTOP);
    states.pump(Duration::from_millis(1800));
    let t_cont = monotonic_ns();
    signal(camera, Signal::SIGCONT);
    let hold = states.first(watchdog::HOLD, t_stop);
    let safe = states.first(watchdog::SAFE_RAMP, t_stop);
    assert!(hold.is_some(), "no HOLD while the camera was frozen");
    assert!(
        safe.is_some(),
        "no SAFE_RAMP while the camera was frozen (HOLD after {hold:?} s)"
    );
    assert!(
        hold < safe,
        "HOLD ({hold:?} s) before SAFE_RAMP ({safe:?} s)"
    );
    assert!(
        states.active_after(t_cont, Duration::from_secs(20)),
        "not ACTIVE again after the camera resumed\n{}",
        d.stderr()
    );
    // The frames jumped a second and a half: the landmark stage looked for
    // the hand afresh rather than trusting a stale crop.
    let end = Instant::now() + Duration::from_secs(5);
    let mut doc = d.wait_all_up(4);
    while counter(&doc, "landmarks-video", "tracking_resets") <= resets_before
        && Instant::now() < end
    {
        std::thread::sleep(Duration::from_millis(100));
        doc = d.wait_all_up(4);
    }
    assert!(
        counter(&doc, "landmarks-video", "tracking_resets") > resets_before,
        "no tracking reset after the gap: {}",
        stage(&doc, "landmarks-video")
    );
    assert_eq!(
        stage_pid(&doc, "camera-video"),
        camera,
        "a pause is not a crash"
    );

    // Kill each stage of the camera path: restarted, hands back.
    for name in ["camera-video", "landmarks-video"] {
        let doc = d.wait_all_up(4);
        let pid = stage_pid(&doc, name);
        let restarts = field(&doc, name, "restarts");
        signal(pid, Signal::SIGKILL);
        // Restarted: a new process, counted.
        let end = Instant::now() + Duration::from_secs(20);
        let mut doc = d.wait_all_up(4);
        while (field(&doc, name, "restarts") <= restarts || stage_pid(&doc, name) == pid)
            && Instant::now() < end
        {
            states.pump(Duration::from_millis(100));
            doc = d.wait_all_up(4);
        }
        assert!(
            field(&doc, name, "restarts") > restarts,
            "{name} was not restarted\n{}",
            d.stderr()
        );
        // Landmarks flow again from the new process (the hand may have
        // stayed ACTIVE through a restart quicker than the watchdog's hold).
        let published = field(&doc, "landmarks-video", "published");
        let end = Instant::now() + Duration::from_secs(30);
        while field(&doc, "landmarks-video", "published") < published + 10 && Instant::now() < end {
            states.pump(Duration::from_millis(100));
            doc = d.wait_all_up(4);
        }
        assert!(
            field(&doc, "landmarks-video", "published") >= published + 10,
            "no landmarks after {name} was restarted\n{}",
            d.stderr()
        );
        let t_back = monotonic_ns();
        assert!(
            states.active_after(t_back, Duration::from_secs(30)),
            "not ACTIVE again after SIGKILL of {name}\n{}",
            d.stderr()
        );
        assert_ne!(stage_pid(&doc, name), pid);
    }
}
