//! The stage processes. Each is a thin loop: receive, call the core, publish.
pub mod hand;
pub mod ingest;
pub mod metrics;
pub mod recorder;
pub mod retarget;
