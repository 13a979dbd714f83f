//! `teleopd check FILE`: validate a config and show the pipeline it makes.

use std::path::Path;

use anyhow::{Context, Result};

use crate::config::Loaded;
use crate::topology::Topology;

pub fn run(config: &Path) -> Result<()> {
    let loaded = Loaded::from_file(config)?;
    let stages = Topology::resolve(&loaded)?.stages;
    // Load the landmark and TransDexNet models now: a wrong or broken model file is an
    // error here, not a stage that fails at start and is restarted.
    let mut models = Vec::new();
    for l in &loaded.config.landmarks {
        let lc = l.get_ref();
        let m = crate::stage::landmarks::load_models(lc).with_context(|| {
            format!(
                "{}: [[landmarks]] of camera {}",
                config.display(),
                lc.camera
            )
        })?;
        models.push(format!(
            "landmarks {}: MediaPipe {} models load and match ({} execution provider)",
            lc.camera,
            lc.model.as_str(),
            m.provider()
        ));
    }
    for i in &loaded.config.infer {
        let ic = i.get_ref();
        let spec = crate::hand_specs::load(&ic.spec)?;
        let m = crate::stage::infer::load_model(ic, &spec).with_context(|| {
            format!(
                "{}: [[infer]] of camera {} for {}",
                config.display(),
                ic.camera,
                spec.name
            )
        })?;
        models.push(format!(
            "infer {}: {} loads and drives its {} joints ({} execution provider)",
            spec.name,
            ic.model.display(),
            m.joints(),
            m.provider()
        ));
    }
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
    for line in models {
        outln!("{line}")?;
    }
    Ok(())
}
