//! The stage processes. Each is a thin loop around its core in
//! `teleopd-stages`: receive, call the core, publish.
pub mod camera;
pub mod hand;
pub mod infer;
pub mod ingest;
pub mod landmarks;
pub mod metrics;
pub mod recorder;
pub mod retarget;
