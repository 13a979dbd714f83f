//! The process harness of the end-to-end tests (`daemon.rs`, `recording.rs`):
//! a `teleopd run` per test with its own iceoryx2 prefix, runtime dir and
//! working dir, its status file, and clean-up of every process and
//! shared-memory file it leaves.
//!
//! The tests using it run one at a time ([`serial`]): they set the prefix in
//! this process's environment for the observer node, and the CI box has two
//! cores.

// Each test binary uses part of the harness.
#![allow(dead_code)]

use std::cell::RefCell;
use std::collections::BTreeSet;
use std::fs;
use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use serde_json::Value;
use teleopd_bus::{Bus, PREFIX_ENV};
use teleopd_tests::{repo_root, teleopd_bin};

static SERIAL: Mutex<()> = Mutex::new(());

pub fn serial() -> MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// A fresh iceoryx2 resource prefix for this process and test.
pub fn unique_prefix(tag: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!(
        "tdt{}{tag}{}_",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    )
}

pub fn free_udp_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .expect("binding an ephemeral UDP port")
        .port()
}

/// Files of iceoryx2 prefix `prefix` (in /dev/shm and under /tmp/iceoryx2).
pub fn ipc_files(prefix: &str) -> Vec<PathBuf> {
    fn walk(dir: &Path, prefix: &str, out: &mut Vec<PathBuf>) {
        let Ok(entries) = fs::read_dir(dir) else {
            return;
        };
        for e in entries.flatten() {
            let p = e.path();
            if e.file_name().to_string_lossy().contains(prefix) {
                out.push(p);
            } else if e.file_type().map(|t| t.is_dir()).unwrap_or(false) {
                walk(&p, prefix, out);
            }
        }
    }
    let mut out = Vec::new();
    walk(Path::new("/dev/shm"), prefix, &mut out);
    walk(Path::new("/tmp/iceoryx2"), prefix, &mut out);
    out.sort();
    out
}

/// Pids of the processes whose command line mentions `needle` (the stages:
/// `teleopd stage --config <runtime dir>/config-<pid>.toml ...`).
pub fn pids_mentioning(needle: &Path) -> Vec<i32> {
    let needle = needle.as_os_str().as_encoded_bytes();
    let mut pids = Vec::new();
    let Ok(entries) = fs::read_dir("/proc") else {
        return pids;
    };
    for e in entries.flatten() {
        let Some(pid) = e.file_name().to_str().and_then(|n| n.parse::<i32>().ok()) else {
            continue;
        };
        if let Ok(cmd) = fs::read(e.path().join("cmdline"))
            && cmd.windows(needle.len()).any(|w| w == needle)
        {
            pids.push(pid);
        }
    }
    pids
}

pub fn alive(pid: i32) -> bool {
    // A zombie still has /proc/<pid>; treat it as gone.
    match fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(s) => !s
            .rsplit(')')
            .next()
            .unwrap_or("")
            .trim_start()
            .starts_with('Z'),
        Err(_) => false,
    }
}

pub fn signal(pid: i32, sig: Signal) {
    let _ = kill(Pid::from_raw(pid), sig);
}

/// The test process's own node on the daemon's bus.
#[allow(unsafe_code)]
pub fn observer(prefix: &str) -> Bus {
    // SAFETY: every test in this file holds `SERIAL` for its whole run, so no
    // other thread of this process touches the environment meanwhile.
    unsafe { std::env::set_var(PREFIX_ENV, prefix) };
    Bus::new("test-observer").expect("observer node")
}

/// A running `teleopd run`, stopped and cleaned up on drop.
pub struct Daemon {
    pub child: Option<Child>,
    pub dir: tempfile::TempDir,
    pub run_dir: PathBuf,
    pub prefix: String,
    pids: RefCell<BTreeSet<i32>>,
}

impl Daemon {
    /// `teleopd run --quiet [--config <config>]`.
    pub fn start(prefix: &str, config: Option<&str>) -> Daemon {
        let dir = tempfile::tempdir().expect("tempdir");
        let run_dir = dir.path().join("run");
        fs::create_dir_all(&run_dir).expect("runtime dir");
        let mut cmd = Command::new(teleopd_bin());
        cmd.args(["run", "--quiet"]);
        if let Some(text) = config {
            let path = dir.path().join("teleopd.toml");
            fs::write(&path, text).expect("writing the config");
            cmd.arg("--config").arg(path);
        }
        let log = fs::File::create(dir.path().join("stderr.log")).expect("log file");
        daemon_env(&mut cmd, prefix, &run_dir);
        // The demo records to ./sessions: keep recordings in the test's temp dir.
        cmd.current_dir(dir.path());
        cmd.stdin(Stdio::null()).stdout(Stdio::null()).stderr(log);
        let child = cmd.spawn().expect("starting teleopd run");
        Daemon {
            child: Some(child),
            dir,
            run_dir,
            prefix: prefix.to_string(),
            pids: RefCell::new(BTreeSet::new()),
        }
    }

    pub fn pid(&self) -> i32 {
        self.child.as_ref().expect("running").id() as i32
    }

    pub fn stderr(&self) -> String {
        let s = fs::read_to_string(self.dir.path().join("stderr.log")).unwrap_or_default();
        let lines: Vec<&str> = s.lines().collect();
        lines[lines.len().saturating_sub(40)..].join("\n")
    }

    pub fn status(&self) -> Option<Value> {
        let text = fs::read_to_string(self.run_dir.join("status.json")).ok()?;
        let doc: Value = serde_json::from_str(&text).ok()?;
        if let Some(stages) = doc["stages"].as_array() {
            let mut pids = self.pids.borrow_mut();
            pids.extend(
                stages
                    .iter()
                    .filter_map(|s| s["pid"].as_i64())
                    .map(|p| p as i32),
            );
        }
        Some(doc)
    }

    /// Poll the status file until `pred` holds.
    pub fn wait_status(
        &mut self,
        what: &str,
        timeout: Duration,
        pred: impl Fn(&Value) -> bool,
    ) -> Value {
        let start = Instant::now();
        loop {
            let doc = self.status();
            if let Some(d) = &doc
                && pred(d)
            {
                return doc.unwrap();
            }
            if let Some(Ok(Some(exit))) = self.child.as_mut().map(|c| c.try_wait()) {
                panic!("{what}: teleopd run exited ({exit})\n{}", self.stderr());
            }
            if start.elapsed() > timeout {
                panic!(
                    "{what}: not within {timeout:?}; last status:\n{}\nstderr:\n{}",
                    doc.map(|d| serde_json::to_string_pretty(&d).unwrap())
                        .unwrap_or_else(|| "(none)".into()),
                    self.stderr()
                );
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    pub fn wait_all_up(&mut self, stages: usize) -> Value {
        self.wait_status("all stages up", Duration::from_secs(10), |d| {
            d["stages"]
                .as_array()
                .is_some_and(|s| s.len() == stages && s.iter().all(|s| s["up"] == true))
        })
    }

    /// Signal the supervisor and wait for it to exit.
    pub fn stop_with(&mut self, sig: Signal, timeout: Duration) -> Option<(ExitStatus, Duration)> {
        let child = self.child.as_mut()?;
        signal(child.id() as i32, sig);
        let start = Instant::now();
        while start.elapsed() < timeout {
            if let Ok(Some(exit)) = child.try_wait() {
                self.child = None;
                return Some((exit, start.elapsed()));
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        None
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        let _ = self.status();
        let mut pids: BTreeSet<i32> = self.pids.borrow().clone();
        pids.extend(pids_mentioning(&self.run_dir));
        // Stopped stages (SIGSTOP tests) must run to see SIGTERM.
        for &p in &pids {
            if pids_mentioning(&self.run_dir).contains(&p) {
                signal(p, Signal::SIGCONT);
            }
        }
        if let Some(mut child) = self.child.take() {
            if let Ok(None) = child.try_wait() {
                signal(child.id() as i32, Signal::SIGTERM);
                let start = Instant::now();
                while start.elapsed() < Duration::from_secs(3) {
                    if let Ok(Some(_)) = child.try_wait() {
                        break;
                    }
                    std::thread::sleep(Duration::from_millis(10));
                }
            }
            let _ = child.kill();
            let _ = child.wait();
        }
        // Only pids that still run a stage of this runtime dir (no pid reuse accidents).
        pids.extend(pids_mentioning(&self.run_dir));
        for p in pids {
            if pids_mentioning(&self.run_dir).contains(&p) {
                signal(p, Signal::SIGKILL);
            }
        }
        for f in ipc_files(&self.prefix) {
            let _ = fs::remove_file(&f);
        }
    }
}

pub fn daemon_env(cmd: &mut Command, prefix: &str, run_dir: &Path) {
    cmd.env(PREFIX_ENV, prefix)
        .env("TELEOPD_RUNTIME_DIR", run_dir)
        .env("RUST_LOG", "info")
        .env_remove("TELEOPD_HAND_SPECS")
        .env_remove("JOURNAL_STREAM")
        .env_remove("NOTIFY_SOCKET")
        .env_remove("WATCHDOG_USEC")
        .env_remove("RUST_BACKTRACE")
        .env_remove("RUST_LIB_BACKTRACE");
}

pub fn stage<'a>(doc: &'a Value, name: &str) -> &'a Value {
    doc["stages"]
        .as_array()
        .and_then(|s| s.iter().find(|s| s["name"] == name))
        .unwrap_or_else(|| panic!("no stage {name} in {doc}"))
}

pub fn counter(doc: &Value, stage_name: &str, counter: &str) -> u64 {
    stage(doc, stage_name)["counters"][counter]
        .as_u64()
        .unwrap_or_else(|| panic!("no counter {counter} for {stage_name}: {doc}"))
}

pub fn field(doc: &Value, stage_name: &str, key: &str) -> u64 {
    stage(doc, stage_name)[key].as_u64().unwrap_or(0)
}

pub fn stage_pid(doc: &Value, name: &str) -> i32 {
    stage(doc, name)["pid"].as_i64().expect("stage pid") as i32
}

/// The demo config (config/teleopd.toml) with stage status every 200 ms.
pub fn demo_config() -> String {
    let text = fs::read_to_string(repo_root().join("config/teleopd.toml")).expect("demo config");
    assert!(text.contains("status_interval_ms = 500"));
    text.replacen("status_interval_ms = 500", "status_interval_ms = 200", 1)
}

/// Stdout and stderr of a finished command, for assertion messages.
pub fn output_text(o: &std::process::Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// The `.mcap` files in `dir`, by name (= start time).
pub fn recordings(dir: &Path) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = fs::read_dir(dir)
        .map(|d| {
            d.flatten()
                .map(|e| e.path())
                .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
                .collect()
        })
        .unwrap_or_default();
    files.sort();
    files
}

/// A recording of the demo pipeline (config/teleopd.toml, recorder on) and
/// the directory it lives in.
pub struct DemoRecording {
    pub dir: tempfile::TempDir,
    pub file: PathBuf,
}

/// Run the demo for `seconds` once every stage is up, stop it with SIGTERM
/// and return its one recording.
pub fn record_demo(tag: &str, seconds: f64) -> DemoRecording {
    let mut d = Daemon::start(&unique_prefix(tag), Some(&demo_config()));
    d.wait_all_up(5);
    std::thread::sleep(Duration::from_secs_f64(seconds));
    let (exit, _) = d
        .stop_with(Signal::SIGTERM, Duration::from_secs(10))
        .expect("teleopd run stops on SIGTERM");
    assert!(exit.success(), "teleopd run: {exit}\n{}", d.stderr());
    let files = recordings(&d.dir.path().join("sessions"));
    assert_eq!(files.len(), 1, "one recording expected: {files:?}");
    let file = files[0].clone();
    // The daemon is done; keep its directory (and the file) for the caller.
    let dir = std::mem::replace(&mut d.dir, tempfile::tempdir().expect("tempdir"));
    DemoRecording { dir, file }
}
