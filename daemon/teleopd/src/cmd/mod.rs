//! The commands of the `teleopd` binary, one module each.
pub mod calibrate;
pub mod check;
pub mod infer;
pub mod landmarks;
pub mod plot;
pub mod recording;
pub mod replay;
pub mod rerun_infer;
pub mod retarget;
pub mod specs;
