//! Integration test support: repository paths, the shipped hand specs, a
//! deterministic PRNG, pose sampling and the `teleopd` binary.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use teleopd_hand_spec::HandSpec;

/// ONNX models with the TransDexNet contract that misbehave on purpose.
#[path = "onnx_fixture.rs"]
pub mod onnx_fixture;

/// The four shipped hand specs.
pub const SPECS: [&str; 4] = [
    "shadow_right",
    "shadow_left",
    "inspire_right",
    "inspire_left",
];

/// Repository root (the workspace directory).
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent")
        .to_path_buf()
}

/// `tests/data/<name>`.
pub fn data_path(name: &str) -> PathBuf {
    repo_root().join("tests").join("data").join(name)
}

/// `hand-specs/<name>.toml`.
pub fn spec_path(name: &str) -> PathBuf {
    repo_root().join("hand-specs").join(format!("{name}.toml"))
}

/// Load a shipped spec by name (the daemon's lookup, without the
/// `$TELEOPD_HAND_SPECS` override: tests judge the shipped specs), panicking
/// with the spec error.
pub fn load_spec(name: &str) -> HandSpec {
    HandSpec::lookup_in(name, None).unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// SplitMix64 (Steele, Lea & Flood 2014): small, fast, deterministic.
#[derive(Debug, Clone)]
pub struct SplitMix64(pub u64);

impl SplitMix64 {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in [lo, hi).
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next_f64()
    }
}

/// A random valid pose: every free DoF uniform within its limits, locked DoFs
/// at their lock, and each distal coupling satisfied (J1 uniform in
/// [lower, min(upper, J2)]).
pub fn sample_pose(spec: &HandSpec, rng: &mut SplitMix64) -> Vec<f64> {
    let mut q: Vec<f64> = spec
        .dofs
        .iter()
        .map(|d| d.locked.unwrap_or_else(|| rng.uniform(d.lower, d.upper)))
        .collect();
    for c in &spec.couplings {
        let d = &spec.dofs[c.distal];
        let hi = d.upper.min(q[c.middle]);
        if d.locked.is_none() && hi > d.lower {
            q[c.distal] = rng.uniform(d.lower, hi);
        } else {
            q[c.distal] = d.lower.max(hi.min(q[c.distal]));
        }
    }
    q
}

/// Assert `q` lies within the spec's limits (`tol` slack) and satisfies its couplings.
pub fn assert_within_limits(spec: &HandSpec, q: &[f64], tol: f64, context: &str) {
    assert_eq!(q.len(), spec.dofs.len(), "{context}: DoF count");
    for (d, v) in spec.dofs.iter().zip(q) {
        assert!(v.is_finite(), "{context}: {} = {v} is not finite", d.name);
        assert!(
            *v >= d.lower - tol && *v <= d.upper + tol,
            "{context}: {} = {v} outside [{}, {}]",
            d.name,
            d.lower,
            d.upper
        );
    }
    for c in &spec.couplings {
        assert!(
            q[c.distal] <= q[c.middle] + tol,
            "{context}: coupling {} = {} > {} = {}",
            spec.dofs[c.distal].name,
            q[c.distal],
            spec.dofs[c.middle].name,
            q[c.middle]
        );
    }
}

/// Path of the `teleopd` binary, built (once per process) into the target
/// directory of the running test executable, with the profile that built it.
pub fn teleopd_bin() -> &'static Path {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    BIN.get_or_init(|| {
        if let Some(p) = std::env::var_os("TELEOPD_BIN") {
            return PathBuf::from(p);
        }
        // <target>/<profile>/deps/<test-exe>
        let exe = std::env::current_exe().expect("current_exe");
        let profile_dir = exe
            .parent()
            .and_then(Path::parent)
            .expect("test executable lives in <target>/<profile>/deps");
        let target_dir = profile_dir.parent().expect("<target>/<profile>");
        // Tests under target/debug are built with the `test` profile (opt-level 2 here):
        // building the binary with it reuses the already compiled dependencies.
        let profile = match profile_dir.file_name().and_then(|n| n.to_str()) {
            Some("debug") => "test".to_string(),
            Some(other) => other.to_string(),
            None => "dev".to_string(),
        };
        let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
        let status = Command::new(cargo)
            .args(["build", "--quiet", "-p", "teleopd", "--profile", &profile])
            .arg("--target-dir")
            .arg(target_dir)
            .current_dir(repo_root())
            .status()
            .expect("running cargo build -p teleopd");
        assert!(status.success(), "cargo build -p teleopd failed");
        let bin = profile_dir.join(format!("teleopd{}", std::env::consts::EXE_SUFFIX));
        assert!(bin.exists(), "{} was not built", bin.display());
        bin
    })
}
