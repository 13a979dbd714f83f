//! `teleopd check FILE`: validate a config and show the pipeline it makes.

use std::path::Path;

use anyhow::Result;

use crate::config::Loaded;
use crate::topology::Topology;

pub fn run(config: &Path) -> Result<()> {
    let loaded = Loaded::from_file(config)?;
    let stages = Topology::resolve(&loaded)?.stages;
    let names: Vec<&str> = stages.iter().map(|s| s.name.as_str()).collect();
    outln!(
        "{}: ok ({} stages: {})",
        config.display(),
        stages.len(),
        names.join(", ")
    )?;
    for line in crate::stage::camera::describe_devices(&loaded) {
        outln!("{line}")?;
    }
    Ok(())
}
