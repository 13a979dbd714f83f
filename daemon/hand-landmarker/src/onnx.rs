//! The two models on ONNX Runtime (the `ort` crate, `load-dynamic`): the
//! runtime library is found and loaded once per process, each model file is
//! checked against the inputs and outputs the pipeline reads before it is
//! used, and the session options suit a small machine shared with other
//! stages (one intra-op thread, no spinning) unless told otherwise.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use ort::ep::{self, ExecutionProvider};
use ort::session::Session;
use ort::session::builder::GraphOptimizationLevel;
use ort::value::{TensorElementType, TensorRef, ValueType};

use crate::anchors::ANCHORS;
use crate::landmark::{LANDMARK_INPUT, LandmarkTensors};
use crate::palm::{PALM_COORDS, PALM_INPUT};
use crate::{HandModels, LANDMARKS};

/// Why the models cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error(
        "ONNX Runtime library not found; looked at: {tried}. Run scripts/python-env.sh (it installs the onnxruntime wheel into .venv) or name the library with TELEOPD_ONNXRUNTIME or the landmark stage's `onnxruntime` setting"
    )]
    RuntimeNotFound { tried: String },
    #[error("ONNX Runtime library {path}: {reason}")]
    Runtime { path: PathBuf, reason: String },
    #[error("{what} model {path}: cannot be read: {reason}")]
    Load {
        what: &'static str,
        path: PathBuf,
        reason: String,
    },
    #[error(
        "{what} model {path}: not the model this stage runs: expected {expected}; found {found}"
    )]
    Mismatch {
        what: &'static str,
        path: PathBuf,
        expected: String,
        found: String,
    },
    #[error("{what} model: run failed: {reason}")]
    Run { what: &'static str, reason: String },
    #[error("execution provider {0} asked for but not available in this ONNX Runtime")]
    Provider(&'static str),
}

/// Where inference runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Execution {
    /// CUDA when this ONNX Runtime has it, else the CPU.
    #[default]
    Auto,
    Cpu,
    /// CUDA or an error.
    Cuda,
}

/// ONNX Runtime session options.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RuntimeSettings {
    /// Threads per model run. 1 by default: on a 2-core box shared with the
    /// other stages a second thread was measured slower, not faster.
    pub intra_threads: usize,
    /// Let ORT's worker threads spin between runs. Off: spinning burns the
    /// core the other stages need and raised p99 several-fold when measured.
    pub spinning: bool,
    pub execution: Execution,
}

impl Default for RuntimeSettings {
    fn default() -> Self {
        Self {
            intra_threads: 1,
            spinning: false,
            execution: Execution::Auto,
        }
    }
}

/// The library file names the `onnxruntime` wheel ships, newest first.
const LIBRARY_NAMES: [&str; 2] = ["libonnxruntime.so.1.31.1", "libonnxruntime.so"];

/// Finds `libonnxruntime.so`: `explicit` if given, else `TELEOPD_ONNXRUNTIME`,
/// else `ORT_DYLIB_PATH`, else a `.venv` with the `onnxruntime` wheel in the
/// current directory, the executable's directory or any of their parents
/// (a checkout's `target/release/teleopd` finds the checkout's `.venv`).
pub fn find_onnxruntime(explicit: Option<&Path>) -> Result<PathBuf, ModelError> {
    let mut tried = Vec::new();
    let named = explicit
        .map(Path::to_path_buf)
        .or_else(|| std::env::var_os("TELEOPD_ONNXRUNTIME").map(PathBuf::from))
        .or_else(|| std::env::var_os("ORT_DYLIB_PATH").map(PathBuf::from));
    if let Some(p) = named {
        if p.is_file() {
            return Ok(p);
        }
        tried.push(p.display().to_string());
        return Err(ModelError::RuntimeNotFound {
            tried: tried.join(", "),
        });
    }
    let mut roots = Vec::new();
    if let Ok(d) = std::env::current_dir() {
        roots.push(d);
    }
    if let Some(d) = std::env::current_exe()
        .ok()
        .and_then(|e| e.parent().map(Path::to_path_buf))
    {
        roots.push(d);
    }
    for root in roots {
        for dir in root.ancestors() {
            let lib = dir.join(".venv").join("lib");
            let Ok(entries) = std::fs::read_dir(&lib) else {
                continue;
            };
            let mut pythons: Vec<PathBuf> = entries
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| {
                    p.file_name()
                        .and_then(|n| n.to_str())
                        .is_some_and(|n| n.starts_with("python3"))
                })
                .collect();
            pythons.sort();
            for py in pythons {
                let capi = py.join("site-packages/onnxruntime/capi");
                for name in LIBRARY_NAMES {
                    let candidate = capi.join(name);
                    if candidate.is_file() {
                        return Ok(candidate);
                    }
                }
                tried.push(capi.display().to_string());
            }
        }
    }
    if tried.is_empty() {
        tried.push(
            "no .venv in the current directory, the executable's directory or their parents".into(),
        );
    }
    Err(ModelError::RuntimeNotFound {
        tried: tried.join(", "),
    })
}

static RUNTIME: OnceLock<Result<(PathBuf, ort::environment::Environment), String>> =
    OnceLock::new();

/// Loads the runtime library once per process (ONNX Runtime cannot be
/// loaded twice); a later call with another path gets the first one's.
fn environment(path: &Path) -> Result<&'static ort::environment::Environment, ModelError> {
    let loaded = RUNTIME.get_or_init(|| {
        let env = ort::init_from(path)
            .map_err(|e| e.to_string())?
            .with_name("teleopd")
            .build()
            .map_err(|e| e.to_string())?;
        Ok((path.to_path_buf(), env))
    });
    match loaded {
        Ok((_, env)) => Ok(env),
        Err(reason) => Err(ModelError::Runtime {
            path: path.to_path_buf(),
            reason: reason.clone(),
        }),
    }
}

/// One tensor the pipeline expects of a model: name, f32, shape.
struct Port {
    name: &'static str,
    shape: &'static [i64],
}

fn describe(ports: &[Port]) -> String {
    ports
        .iter()
        .map(|p| format!("`{}` f32 {:?}", p.name, p.shape))
        .collect::<Vec<_>>()
        .join(", ")
}

fn describe_found(outlets: &[ort::value::Outlet]) -> String {
    outlets
        .iter()
        .map(|o| match o.dtype() {
            ValueType::Tensor { ty, shape, .. } => {
                format!("`{}` {} {:?}", o.name(), ty, &**shape)
            }
            other => format!("`{}` {other}", o.name()),
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// A dimension matches when equal, or dynamic (−1) where we feed batch 1.
fn port_matches(outlet: &ort::value::Outlet, port: &Port) -> bool {
    match outlet.dtype() {
        ValueType::Tensor { ty, shape, .. } => {
            outlet.name() == port.name
                && *ty == TensorElementType::Float32
                && shape.len() == port.shape.len()
                && shape
                    .iter()
                    .zip(port.shape)
                    .enumerate()
                    .all(|(i, (&found, &want))| found == want || (i == 0 && found == -1))
        }
        _ => false,
    }
}

fn check(
    session: &Session,
    what: &'static str,
    path: &Path,
    inputs: &[Port],
    outputs: &[Port],
) -> Result<(), ModelError> {
    let ok = session.inputs().len() == inputs.len()
        && session.outputs().len() == outputs.len()
        && session
            .inputs()
            .iter()
            .zip(inputs)
            .all(|(o, p)| port_matches(o, p))
        && outputs
            .iter()
            .all(|p| session.outputs().iter().any(|o| port_matches(o, p)));
    if ok {
        return Ok(());
    }
    Err(ModelError::Mismatch {
        what,
        path: path.to_path_buf(),
        expected: format!("inputs {}; outputs {}", describe(inputs), describe(outputs)),
        found: format!(
            "inputs {}; outputs {}",
            describe_found(session.inputs()),
            describe_found(session.outputs())
        ),
    })
}

const PALM_IN: [Port; 1] = [Port {
    name: "input_1",
    shape: &[1, 3, PALM_INPUT as i64, PALM_INPUT as i64],
}];
const PALM_OUT: [Port; 2] = [
    Port {
        name: "Identity",
        shape: &[1, ANCHORS as i64, PALM_COORDS as i64],
    },
    Port {
        name: "Identity_1",
        shape: &[1, ANCHORS as i64, 1],
    },
];
const LANDMARK_IN: [Port; 1] = [Port {
    name: "input_1",
    shape: &[1, 3, LANDMARK_INPUT as i64, LANDMARK_INPUT as i64],
}];
const LANDMARK_OUT: [Port; 4] = [
    Port {
        name: "Identity",
        shape: &[1, 3 * LANDMARKS as i64],
    },
    Port {
        name: "Identity_1",
        shape: &[1, 1],
    },
    Port {
        name: "Identity_2",
        shape: &[1, 1],
    },
    Port {
        name: "Identity_3",
        shape: &[1, 3 * LANDMARKS as i64],
    },
];

/// Opens model files as sessions with one set of options: the runtime at a
/// path (loaded once per process), the thread and spinning settings, and
/// the execution provider `settings.execution` resolves to. Every model
/// teleopd runs (the hand models, TransDexNet) is opened this way.
pub struct Sessions {
    env: &'static ort::environment::Environment,
    settings: RuntimeSettings,
    cuda: bool,
}

impl Sessions {
    pub fn new(runtime: &Path, settings: RuntimeSettings) -> Result<Self, ModelError> {
        let env = environment(runtime)?;
        let cuda_available = <ep::CUDA as ExecutionProvider>::is_available().unwrap_or(false);
        let cuda = match settings.execution {
            Execution::Cpu => false,
            Execution::Auto => cuda_available,
            Execution::Cuda if cuda_available => true,
            Execution::Cuda => return Err(ModelError::Provider("CUDA")),
        };
        Ok(Self {
            env,
            settings,
            cuda,
        })
    }

    /// "CPU" or "CUDA".
    pub fn provider(&self) -> &'static str {
        if self.cuda { "CUDA" } else { "CPU" }
    }

    /// The model file at `path` (`what` names it in errors) as a session.
    pub fn open(&self, what: &'static str, path: &Path) -> Result<Session, ModelError> {
        let err = |reason: String| ModelError::Load {
            what,
            path: path.to_path_buf(),
            reason,
        };
        // Read it ourselves: a missing file or a directory is named as
        // such, and a FIFO cannot hang the runtime.
        let meta = std::fs::metadata(path).map_err(|e| err(e.to_string()))?;
        if !meta.is_file() {
            return Err(err("not a regular file".into()));
        }
        let bytes = std::fs::read(path).map_err(|e| err(e.to_string()))?;
        let mut builder = Session::builder(self.env)
            .map_err(|e| err(e.to_string()))?
            .with_optimization_level(GraphOptimizationLevel::All)
            .map_err(|e| err(e.to_string()))?
            .with_intra_threads(self.settings.intra_threads.max(1))
            .map_err(|e| err(e.to_string()))?
            .with_inter_threads(1)
            .map_err(|e| err(e.to_string()))?
            .with_intra_op_spinning(self.settings.spinning)
            .map_err(|e| err(e.to_string()))?
            .with_inter_op_spinning(false)
            .map_err(|e| err(e.to_string()))?;
        if self.cuda {
            builder = builder
                .with_execution_providers([ep::CUDA::default().build().error_on_failure()])
                .map_err(|e| err(e.to_string()))?;
        }
        builder
            .commit_from_memory(&bytes)
            .map_err(|e| err(e.to_string()))
    }
}

/// The description of a session's inputs or outputs for an error message:
/// `` `name` f32 [1, 3, 224, 224] ``, comma separated.
pub fn describe_ports(outlets: &[ort::value::Outlet]) -> String {
    describe_found(outlets)
}

/// MediaPipe's palm detector and hand landmark model as ONNX Runtime sessions.
pub struct OnnxHandModels {
    palm: Session,
    landmarks: Session,
    provider: &'static str,
}

impl std::fmt::Debug for OnnxHandModels {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OnnxHandModels")
            .field("provider", &self.provider)
            .finish_non_exhaustive()
    }
}

impl OnnxHandModels {
    /// Loads the runtime at `runtime` and both models, checking each model's
    /// inputs and outputs.
    pub fn load(
        runtime: &Path,
        palm: &Path,
        landmarks: &Path,
        settings: RuntimeSettings,
    ) -> Result<Self, ModelError> {
        let sessions = Sessions::new(runtime, settings)?;
        let open = |what, path: &Path| sessions.open(what, path);
        let palm_session = open("palm detector", palm)?;
        check(&palm_session, "palm detector", palm, &PALM_IN, &PALM_OUT)?;
        let landmark_session = open("hand landmark", landmarks)?;
        check(
            &landmark_session,
            "hand landmark",
            landmarks,
            &LANDMARK_IN,
            &LANDMARK_OUT,
        )?;
        Ok(Self {
            palm: palm_session,
            landmarks: landmark_session,
            provider: sessions.provider(),
        })
    }

    /// The execution provider the sessions run on ("CPU" or "CUDA").
    pub fn provider(&self) -> &'static str {
        self.provider
    }
}

fn copy_output(
    outputs: &ort::session::SessionOutputs<'_>,
    name: &str,
    what: &'static str,
    dst: &mut [f32],
) -> Result<(), ModelError> {
    let value = outputs.get(name).ok_or_else(|| ModelError::Run {
        what,
        reason: format!("no output `{name}`"),
    })?;
    let (_, data) = value
        .try_extract_tensor::<f32>()
        .map_err(|e| ModelError::Run {
            what,
            reason: format!("output `{name}`: {e}"),
        })?;
    if data.len() != dst.len() {
        return Err(ModelError::Run {
            what,
            reason: format!(
                "output `{name}` has {} values, expected {}",
                data.len(),
                dst.len()
            ),
        });
    }
    dst.copy_from_slice(data);
    Ok(())
}

impl HandModels for OnnxHandModels {
    type Error = ModelError;

    fn detect_palms(
        &mut self,
        input: &[f32],
        boxes: &mut [f32],
        logits: &mut [f32],
    ) -> Result<(), ModelError> {
        const WHAT: &str = "palm detector";
        let run = |e: ort::Error| ModelError::Run {
            what: WHAT,
            reason: e.to_string(),
        };
        let shape = [1usize, 3, PALM_INPUT, PALM_INPUT];
        let tensor = TensorRef::from_array_view((shape, input)).map_err(run)?;
        let outputs = self.palm.run(ort::inputs![tensor]).map_err(run)?;
        copy_output(&outputs, "Identity", WHAT, boxes)?;
        copy_output(&outputs, "Identity_1", WHAT, logits)
    }

    fn landmarks(&mut self, input: &[f32], out: &mut LandmarkTensors) -> Result<(), ModelError> {
        const WHAT: &str = "hand landmark";
        let run = |e: ort::Error| ModelError::Run {
            what: WHAT,
            reason: e.to_string(),
        };
        let shape = [1usize, 3, LANDMARK_INPUT, LANDMARK_INPUT];
        let tensor = TensorRef::from_array_view((shape, input)).map_err(run)?;
        let outputs = self.landmarks.run(ort::inputs![tensor]).map_err(run)?;
        let mut presence = [0.0f32];
        let mut left = [0.0f32];
        copy_output(&outputs, "Identity", WHAT, &mut out.landmarks)?;
        copy_output(&outputs, "Identity_1", WHAT, &mut presence)?;
        copy_output(&outputs, "Identity_2", WHAT, &mut left)?;
        copy_output(&outputs, "Identity_3", WHAT, &mut out.world)?;
        out.presence = presence[0];
        out.left = left[0];
        Ok(())
    }
}
