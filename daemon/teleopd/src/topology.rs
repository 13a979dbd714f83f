//! The configured pipeline, resolved once: every hand spec loaded, each
//! stage a [`StageKind`] that owns its name, its command line, its counter
//! names and gauges. The supervisor, the recorder, `teleopd status` and
//! `teleopd check` read this; nothing tells stages apart by their names.

use anyhow::{Context, Result, bail};
use teleopd_hand_spec::HandSpec;
use teleopd_ipc_schemas::StageStatus;
use teleopd_retarget::{LinearModel, Mode};
use teleopd_stages::{RetargetDrive, RetargetHand};

use crate::config::{HandConfig, HandSource, Loaded};
use crate::hand_specs;
use crate::stage::{camera, hand, infer, ingest, landmarks, recorder, retarget};

/// One `[[hand]]` with its spec loaded.
#[derive(Debug, Clone)]
pub struct ResolvedHand {
    /// Its index among the `[[hand]]` entries.
    pub entry: usize,
    pub config: HandConfig,
    pub spec: HandSpec,
}

impl ResolvedHand {
    /// What tells it apart (its stage is `hand-<key>`): its `name`, else its spec's name.
    pub fn key(&self) -> &str {
        self.config.key(&self.spec)
    }

    /// The `<robot>` of its `teleop/<side>/<robot>/…` services.
    pub fn robot(&self) -> &str {
        self.config.robot(&self.spec)
    }
}

/// What every stage kind declares once, in its own module (`stage/<kind>.rs`,
/// a `pub const DEF`), and lists in [`KINDS`]: everything the supervisor,
/// `teleopd status` and the hidden `stage` command need to know about it.
pub struct StageDef {
    /// The `teleopd stage` subcommand, and the stage's name (`<kind>`, or
    /// `<kind>-<arg>` for a kind with an argument).
    pub kind: &'static str,
    /// What its one argument names (`source`, `spec`), if it takes one.
    pub arg: Option<&'static str>,
    /// Names of its `StageStatus::counters` slots, in slot order.
    pub counter_names: &'static [&'static str],
    /// The slots that are gauges (current values, not summed over restarts).
    pub gauges: &'static [usize],
    /// The process: `run(loaded, topology, arg)`.
    pub run: fn(&Loaded, &Topology, Option<&str>) -> Result<()>,
    /// What a running stage shows of its status ([`StageView`]).
    pub view: fn(&StageStatus, &[String]) -> StageView,
}

/// A running stage's own part of the status: the live line after its name,
/// any extra field of `teleopd status --json`, and the text of the state
/// column of `teleopd status` (also in the JSON, as `state`).
#[derive(Debug, Clone, PartialEq)]
pub struct StageView {
    pub line: String,
    pub json: Option<(&'static str, serde_json::Value)>,
    pub state: Option<String>,
}

impl StageView {
    /// The rate alone: what a stage with nothing more to say shows.
    pub fn rate(s: &StageStatus, _: &[String]) -> Self {
        Self {
            line: format!("{:.0}Hz", s.rate_hz),
            json: None,
            state: None,
        }
    }
}

/// Every stage kind. A new kind is its module (with its `DEF`) and its
/// entry here.
pub const KINDS: [&StageDef; 7] = [
    &recorder::DEF,
    &ingest::DEF,
    &retarget::DEF,
    &hand::DEF,
    &camera::DEF,
    &landmarks::DEF,
    &infer::DEF,
];

/// One stage process: its kind and its argument. Also the hidden
/// `teleopd stage` command line that runs one ([`StageKind::args`] writes
/// it, [`StageKind::parse`] reads it).
#[derive(Clone)]
pub struct StageKind {
    def: &'static StageDef,
    arg: Option<String>,
}

impl PartialEq for StageKind {
    fn eq(&self, other: &Self) -> bool {
        self.def.kind == other.def.kind && self.arg == other.arg
    }
}
impl Eq for StageKind {}

impl std::fmt::Debug for StageKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.name())
    }
}

impl StageKind {
    /// A stage of a kind without an argument.
    pub fn of(def: &'static StageDef) -> Self {
        debug_assert!(def.arg.is_none(), "{} takes an argument", def.kind);
        Self { def, arg: None }
    }

    /// A stage of a kind with an argument (`ingest` of a source, `hand` of a spec).
    pub fn with(def: &'static StageDef, arg: impl Into<String>) -> Self {
        debug_assert!(def.arg.is_some(), "{} takes no argument", def.kind);
        Self {
            def,
            arg: Some(arg.into()),
        }
    }

    /// The stage `args` (what [`StageKind::args`] wrote) name, among [`KINDS`].
    pub fn parse(args: &[String]) -> Result<Self> {
        Self::parse_in(&KINDS, args)
    }

    /// The stage `args` name, among `kinds`.
    pub fn parse_in(kinds: &[&'static StageDef], args: &[String]) -> Result<Self> {
        let known = || {
            kinds
                .iter()
                .map(|d| match d.arg {
                    Some(a) => format!("{} <{a}>", d.kind),
                    None => d.kind.to_string(),
                })
                .collect::<Vec<_>>()
                .join(", ")
        };
        let Some((kind, rest)) = args.split_first() else {
            bail!("no stage kind given (known: {})", known());
        };
        let def = kinds
            .iter()
            .find(|d| d.kind == kind)
            .with_context(|| format!("unknown stage kind {kind:?} (known: {})", known()))?;
        match (def.arg, rest) {
            (None, []) => Ok(Self::of(def)),
            (Some(_), [arg]) => Ok(Self::with(def, arg.clone())),
            (Some(a), _) => bail!("stage {kind} takes one argument, its {a}"),
            (None, _) => bail!("stage {kind} takes no argument"),
        }
    }

    /// Whether this is a stage of kind `def`.
    pub fn is(&self, def: &StageDef) -> bool {
        self.def.kind == def.kind
    }

    /// Its argument (the source's name, the spec's name), if its kind takes one.
    pub fn arg(&self) -> Option<&str> {
        self.arg.as_deref()
    }

    /// The stage's name: its iceoryx2 node and status service.
    pub fn name(&self) -> String {
        match &self.arg {
            None => self.def.kind.to_string(),
            Some(arg) => format!("{}-{arg}", self.def.kind),
        }
    }

    /// Arguments after `teleopd stage --config FILE`.
    pub fn args(&self) -> Vec<String> {
        std::iter::once(self.def.kind.to_string())
            .chain(self.arg.clone())
            .collect()
    }

    /// Names of its `StageStatus::counters` slots, in slot order.
    pub fn counter_names(&self) -> &'static [&'static str] {
        self.def.counter_names
    }

    /// Whether counter `slot` is a gauge (a current value: not summed over
    /// the restarts of the stage).
    pub fn is_gauge(&self, slot: usize) -> bool {
        self.def.gauges.contains(&slot)
    }

    /// What it shows of its status `s` while running.
    pub fn view(&self, s: &StageStatus, hand_names: &[String]) -> StageView {
        (self.def.view)(s, hand_names)
    }

    /// Run this stage's process.
    pub fn run(&self, loaded: &Loaded, topology: &Topology) -> Result<()> {
        (self.def.run)(loaded, topology, self.arg.as_deref())
    }
}

/// One stage of the pipeline.
#[derive(Debug, Clone)]
pub struct Stage {
    pub name: String,
    pub kind: StageKind,
}

impl Stage {
    fn new(kind: StageKind) -> Self {
        Self {
            name: kind.name(),
            kind,
        }
    }
}

/// The resolved pipeline.
#[derive(Debug, Clone)]
pub struct Topology {
    /// Every `[[hand]]`, in config order.
    pub hands: Vec<ResolvedHand>,
    /// The stages in start order: recorder, hands, retarget, sources.
    /// Shutdown is the reverse.
    pub stages: Vec<Stage>,
}

impl Topology {
    /// Resolve `loaded`, specs from [`hand_specs::load`].
    pub fn resolve(loaded: &Loaded) -> Result<Self> {
        Self::resolve_with(loaded, &mut |name| hand_specs::load(name))
    }

    /// Resolve `loaded` with the hand specs (by the name or path in the
    /// config) from `load_spec`, e.g. the specs attached to a recording.
    pub fn resolve_with(
        loaded: &Loaded,
        load_spec: &mut dyn FnMut(&str) -> Result<HandSpec>,
    ) -> Result<Self> {
        let mut hands = Vec::new();
        for (entry, h) in loaded.config.hands.iter().enumerate() {
            let config = h.get_ref().clone();
            let spec = load_spec(&config.spec)
                .with_context(|| format!("[[hand]] {} (spec {:?})", entry + 1, config.spec))?;
            hands.push(ResolvedHand {
                entry,
                config,
                spec,
            });
        }
        let mut stages = Vec::new();
        // The recorder first (it must see every message), so stopped last.
        if loaded.config.recorder.enabled {
            stages.push(Stage::new(StageKind::of(&recorder::DEF)));
        }
        for h in hands.iter().filter(|h| h.config.simulate) {
            stages.push(Stage::new(StageKind::with(&hand::DEF, h.key())));
        }
        stages.push(Stage::new(StageKind::of(&retarget::DEF)));
        // Inference and landmark stages read the cameras: started before them.
        for i in &loaded.config.infer {
            let spec = load_spec(&i.get_ref().spec)?;
            stages.push(Stage::new(StageKind::with(&infer::DEF, &spec.name)));
        }
        for l in &loaded.config.landmarks {
            stages.push(Stage::new(StageKind::with(
                &landmarks::DEF,
                &l.get_ref().camera,
            )));
        }
        // Cameras and sources last (started after everything that reads them,
        // stopped first).
        for cam in &loaded.config.cameras {
            stages.push(Stage::new(StageKind::with(
                &camera::DEF,
                &cam.get_ref().name,
            )));
        }
        for source in loaded.source_names() {
            stages.push(Stage::new(StageKind::with(&ingest::DEF, source)));
        }
        Ok(Self { hands, stages })
    }

    /// The hand `key` names (its `name`, else its spec's name).
    pub fn hand(&self, key: &str) -> Option<&ResolvedHand> {
        self.hands.iter().find(|h| h.key() == key)
    }

    /// The keys of the `[[hand]]` entries (their `name`, else their spec's
    /// name), in config order (the bit order of retarget's held-hand gauges).
    pub fn hand_names(&self) -> Vec<String> {
        self.hands.iter().map(|h| h.key().to_string()).collect()
    }

    /// The hands as the retarget core takes them (linear models loaded).
    pub fn retarget_hands(&self) -> Result<Vec<RetargetHand>> {
        self.hands
            .iter()
            .map(|h| {
                let c = &h.config;
                let drive = match &c.from_shadow {
                    None if c.source == HandSource::Infer => RetargetDrive::Predicted,
                    Some(shadow) => {
                        let shadow = self
                            .hands
                            .iter()
                            .find(|o| o.config.is_named(shadow) && o.config.from_shadow.is_none())
                            .with_context(|| {
                                format!(
                                    "{} maps from {shadow:?}, which is not a configured landmark-driven hand",
                                    h.spec.name
                                )
                            })?;
                        RetargetDrive::FromShadow {
                            shadow: Box::new(shadow.spec.clone()),
                            source_entry: shadow.entry,
                        }
                    }
                    None => RetargetDrive::Solve {
                        mode: Mode::parse(&c.mode)
                            .with_context(|| format!("hand {}: mode {:?}", h.spec.name, c.mode))?,
                        free_wrist: c.free_wrist,
                        filter: c.filter,
                        linear: c
                            .linear_model
                            .as_ref()
                            .map(|p| LinearModel::load(p).map(Box::new))
                            .transpose()?,
                    },
                };
                Ok(RetargetHand {
                    entry: h.entry,
                    spec: h.spec.clone(),
                    robot: h.robot().to_string(),
                    drive,
                    speed: c.speed,
                    force: c.force,
                })
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_demo_resolves_in_start_order() {
        let loaded = Loaded::embedded_default().unwrap();
        let t = Topology::resolve(&loaded).unwrap();
        let names: Vec<&str> = t.stages.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "recorder",
                "hand-shadow_right",
                "hand-inspire_right",
                "retarget",
                "ingest-synthetic"
            ]
        );
        assert_eq!(t.hand_names(), ["shadow_right", "inspire_right"]);
        for s in &t.stages {
            assert_eq!(s.kind.name(), s.name);
            assert!(!s.kind.counter_names().is_empty());
            assert!(s.kind.counter_names().len() <= teleopd_ipc_schemas::STAGE_COUNTERS);
        }
        assert_eq!(t.retarget_hands().unwrap().len(), 2);
    }

    #[test]
    fn every_kind_parses_back_from_its_command_line() {
        let loaded = Loaded::embedded_default().unwrap();
        let t = Topology::resolve(&loaded).unwrap();
        for s in &t.stages {
            assert_eq!(StageKind::parse(&s.kind.args()).unwrap(), s.kind);
        }
        let names: std::collections::HashSet<&str> = KINDS.iter().map(|d| d.kind).collect();
        assert_eq!(names.len(), KINDS.len(), "kinds are unique");
        let args = |a: &[&str]| a.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        let e = StageKind::parse(&args(&["lidar", "x"])).unwrap_err();
        assert!(
            e.to_string().contains("unknown stage kind \"lidar\""),
            "{e}"
        );
        assert!(e.to_string().contains("hand <hand>"), "{e}");
        let e = StageKind::parse(&args(&["hand"])).unwrap_err();
        assert_eq!(e.to_string(), "stage hand takes one argument, its hand");
        let e = StageKind::parse(&args(&["retarget", "x"])).unwrap_err();
        assert_eq!(e.to_string(), "stage retarget takes no argument");
    }

    /// One spec twice, told apart by `name`: two hand stages, two sets of
    /// services, and a mapped hand that names the one it follows.
    #[test]
    fn a_spec_configured_twice_needs_names_and_gets_its_own_services() {
        let base = "[[source]]\nkind = \"synthetic\"\nside = \"right\"\n\n[[hand]]\nspec = \"shadow_right\"\n\n";
        let e = Loaded::parse(
            format!("{base}[[hand]]\nspec = \"shadow_right\"\n"),
            std::path::Path::new("t.toml"),
        )
        .unwrap_err();
        assert!(e.to_string().contains("give each a `name`"), "{e}");
        let e = Loaded::parse(
            format!("{base}[[hand]]\nspec = \"shadow_right\"\nname = \"a b\"\n"),
            std::path::Path::new("t.toml"),
        )
        .unwrap_err();
        assert!(e.to_string().contains("not a hand name"), "{e}");
        // A name that takes another hand's services.
        let e = Loaded::parse(
            format!("{base}[[hand]]\nspec = \"shadow_right\"\nname = \"shadow\"\n"),
            std::path::Path::new("t.toml"),
        )
        .unwrap_err();
        assert!(e.to_string().contains("are taken by another hand"), "{e}");
        let loaded = Loaded::parse(
            format!(
                "{base}[[hand]]\nspec = \"shadow_right\"\nname = \"shadow_b\"\n\n\
                 [[hand]]\nspec = \"inspire_right\"\nfrom_shadow = \"shadow_b\"\n"
            ),
            std::path::Path::new("t.toml"),
        )
        .unwrap();
        let t = Topology::resolve(&loaded).unwrap();
        let names: Vec<&str> = t.stages.iter().map(|s| s.name.as_str()).collect();
        assert!(names.contains(&"hand-shadow_right") && names.contains(&"hand-shadow_b"));
        assert_eq!(
            t.hand_names(),
            ["shadow_right", "shadow_b", "inspire_right"]
        );
        let hands = t.retarget_hands().unwrap();
        assert!(matches!(
            hands[2].drive,
            RetargetDrive::FromShadow {
                source_entry: 1,
                ..
            }
        ));
        let core = teleopd_stages::RetargetCore::new(&hands).unwrap();
        let services: Vec<(&str, &str)> = core.hand_services(0);
        assert_eq!(
            services,
            [
                ("teleop/right/shadow/targets", "teleop/right/shadow/command"),
                (
                    "teleop/right/shadow_b/targets",
                    "teleop/right/shadow_b/command"
                ),
                (
                    "teleop/right/inspire/targets",
                    "teleop/right/inspire/command"
                ),
            ]
        );
    }

    /// A new stage kind is its `StageDef` (in its module) and its entry in
    /// the list of kinds: nothing else tells kinds apart. Here the "module"
    /// is this test and the list is `[&PROBE]`.
    #[test]
    fn a_new_stage_kind_is_its_definition_alone() {
        use std::sync::atomic::{AtomicBool, Ordering};
        static RAN: AtomicBool = AtomicBool::new(false);
        const PROBE: StageDef = StageDef {
            kind: "probe",
            arg: Some("target"),
            counter_names: &["pings", "in_flight"],
            gauges: &[1],
            run: |_, _, arg| {
                assert_eq!(arg, Some("lab"));
                RAN.store(true, Ordering::SeqCst);
                Ok(())
            },
            view: |s, _| StageView {
                line: format!("{} pings", s.counters[0]),
                json: Some(("pinging", serde_json::json!(true))),
                state: Some("probing".into()),
            },
        };
        let args = vec!["probe".to_string(), "lab".to_string()];
        let k = StageKind::parse_in(&[&PROBE], &args).unwrap();
        assert_eq!(k.name(), "probe-lab");
        assert_eq!(k.args(), args);
        assert_eq!(k.arg(), Some("lab"));
        assert_eq!(k.counter_names(), ["pings", "in_flight"]);
        assert!(k.is_gauge(1) && !k.is_gauge(0));
        let mut st = StageStatus::default();
        st.counters[0] = 7;
        let view = k.view(&st, &[]);
        assert_eq!(view.line, "7 pings");
        assert_eq!(view.json.unwrap().0, "pinging");
        // Its report in the daemon's status, like any stage's.
        let mut report = crate::status::StageReport::new(Stage::new(k.clone()));
        report.update(st);
        let doc = report.json(Some((1, 0.5)), &[]);
        assert_eq!(doc["name"], "probe-lab");
        assert_eq!(doc["counters"]["pings"], 7);
        assert_eq!(doc["pinging"], true);
        assert_eq!(doc["state"], "probing");
        assert_eq!(report.line(true, &[]), "lab 7 pings");
        let loaded = Loaded::embedded_default().unwrap();
        let t = Topology::resolve(&loaded).unwrap();
        k.run(&loaded, &t).unwrap();
        assert!(RAN.load(Ordering::SeqCst));
    }
}
