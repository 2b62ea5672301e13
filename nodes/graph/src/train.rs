//! The training run: optimizer, evaluator, controller, simulated plant and recorder as one
//! composed graph (the default), writing a run directory that can be resumed.

use std::cell::RefCell;
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::time::Instant;

use furuta_controller::node::ControllerNode;
use furuta_evaluator::RobustnessKind;
use furuta_evaluator::node::EvaluatorNode;
use furuta_optimizer::node::{Checkpoint, OptimizerNode, ProgressFn};
use furuta_optimizer::{Method, Optimizer, OptimizerConfig};
use furuta_plant::node::PlantNode;
use furuta_recorder::node::RecorderNode;
use furuta_recorder::{BagInfo, WriterOptions};
use furuta_runtime::{ComposedExecutor, Node, RunStats, TopicSpec, topics};

use crate::graph::Shared;
use crate::{Configs, GraphError};

/// The training methods of the paper (and the upper-gain variant).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TrainMethod {
    /// MOBO over performance and the lower gain margin.
    MoboGm,
    /// MOBO over performance and the delay margin.
    MoboDm,
    /// MOBO over performance and the upper gain margin.
    MoboUgm,
    /// MOBO over performance, the lower gain margin and the delay margin (three objectives: the
    /// paper's future work).
    MoboGmDm,
    /// GP + EI on performance alone (the paper's baseline).
    ScalarBo,
}

impl TrainMethod {
    pub fn name(self) -> &'static str {
        match self {
            TrainMethod::MoboGm => "mobo-gm",
            TrainMethod::MoboDm => "mobo-dm",
            TrainMethod::MoboUgm => "mobo-ugm",
            TrainMethod::MoboGmDm => "mobo-gm-dm",
            TrainMethod::ScalarBo => "scalar-bo",
        }
    }

    pub fn robustness(self) -> RobustnessKind {
        match self {
            TrainMethod::MoboGm => RobustnessKind::Gain,
            TrainMethod::MoboDm => RobustnessKind::Delay,
            TrainMethod::MoboUgm => RobustnessKind::UpperGain,
            TrainMethod::MoboGmDm => RobustnessKind::GainDelay,
            TrainMethod::ScalarBo => RobustnessKind::None,
        }
    }

    pub fn objective_names(self) -> Vec<String> {
        std::iter::once("performance".to_string())
            .chain(self.robustness().searches().iter().map(|k| format!("{}_margin", k.as_str().replace('-', "_"))))
            .collect()
    }

    /// The optimiser config for this method: MOBO over two objectives or scalar BO over one.
    pub fn optimizer_config(self, mut cfg: OptimizerConfig) -> OptimizerConfig {
        match self {
            TrainMethod::ScalarBo => {
                cfg.method = Method::ScalarBo;
                cfg.objectives = 1;
                cfg.reference_point.truncate(1);
                cfg.scalar_objective = 0;
            }
            m => {
                let objectives = self.objective_names().len();
                debug_assert!(objectives >= 2, "{m:?}");
                cfg.method = Method::Mobo;
                cfg.objectives = objectives;
                cfg.reference_point.resize(objectives, 0.0);
            }
        }
        cfg
    }
}

impl std::str::FromStr for TrainMethod {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "mobo-gm" => Ok(Self::MoboGm),
            "mobo-dm" => Ok(Self::MoboDm),
            "mobo-ugm" => Ok(Self::MoboUgm),
            "mobo-gm-dm" => Ok(Self::MoboGmDm),
            "scalar-bo" => Ok(Self::ScalarBo),
            other => Err(format!("unknown method `{other}`; known: mobo-gm, mobo-dm, mobo-ugm, mobo-gm-dm, scalar-bo")),
        }
    }
}

/// What a training records into its bag.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Record {
    /// Every topic, the 500 Hz loop included (about 0.35 MB per 5 s episode).
    #[default]
    All,
    /// Everything but the 500 Hz streams (`/qube/state`, `/qube/command`, `/qube/joint_states`,
    /// `/tf`, `/clock`): a simulated run's streams can be regenerated bit for bit from its seed and
    /// config.
    Events,
    /// No bag at all.
    None,
}

impl Record {
    pub fn name(self) -> &'static str {
        match self {
            Record::All => "all",
            Record::Events => "events",
            Record::None => "none",
        }
    }

    /// The topics this selection leaves out of the bag.
    pub fn excluded_topics(self) -> &'static [&'static str] {
        use furuta_runtime::topics::{CLOCK, COMMAND, JOINT_STATES, STATE, TF};
        match self {
            Record::All | Record::None => &[],
            Record::Events => &[STATE, COMMAND, JOINT_STATES, TF, CLOCK],
        }
    }
}

impl std::str::FromStr for Record {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "all" => Ok(Self::All),
            "events" => Ok(Self::Events),
            "none" => Ok(Self::None),
            other => Err(format!("unknown recording `{other}`; known: all, events, none")),
        }
    }
}

/// How a training writes its bag, as `ros2 bag record` offers it.
#[derive(Debug, Clone, Default)]
pub struct BagOptions {
    pub writer: WriterOptions,
    pub filter: furuta_recorder::TopicFilter,
}

/// How to run the training.
pub struct TrainOptions {
    pub method: TrainMethod,
    /// Model-based iterations after the initial design (None: the config's).
    pub iterations: Option<usize>,
    /// Seed of the optimiser and of the evaluator (None: the configs').
    pub seed: Option<u64>,
    /// The run directory (created, or continued with `resume`).
    pub out: PathBuf,
    /// Continue the run in `out` from its checkpoint.
    pub resume: bool,
    pub profile: String,
    pub scenario: String,
    /// Publish joint states for viewers every this many samples (0: never).
    pub joint_state_every: u32,
    /// What goes into the bag.
    pub record: Record,
    /// How the bag is written (compression, splitting) and which topics (on top of `record`).
    pub bag: BagOptions,
    /// Start from this optimiser state (e.g. rebuilt from a bag) in a fresh `out`.
    pub from_checkpoint: Option<Checkpoint>,
    /// Called after every evaluation.
    pub progress: Option<ProgressFn>,
    /// Extra MCAP metadata (e.g. the command line).
    pub metadata: BTreeMap<String, String>,
    /// The namespaces of the rigs evaluating at once (`/rig1`, `/rig2`, …: see [`numbered_rigs`]);
    /// empty: one rig at the graph's root, with the graph's own topic names.
    pub rigs: Vec<String>,
}

impl TrainOptions {
    /// A fresh, fully recorded run of `method` into `out` with the configs' iterations and seed,
    /// on the nominal plant, standard scenario, no joint states; set the rest with `..`.
    pub fn new(method: TrainMethod, out: impl Into<PathBuf>) -> Self {
        Self {
            method,
            iterations: None,
            seed: None,
            out: out.into(),
            resume: false,
            profile: "nominal".into(),
            scenario: "standard".into(),
            joint_state_every: 0,
            record: Record::All,
            bag: BagOptions::default(),
            from_checkpoint: None,
            progress: None,
            metadata: BTreeMap::new(),
            rigs: Vec::new(),
        }
    }
}

impl std::fmt::Debug for TrainOptions {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TrainOptions")
            .field("method", &self.method)
            .field("iterations", &self.iterations)
            .field("out", &self.out)
            .field("resume", &self.resume)
            .finish()
    }
}

/// What a training run produced.
#[derive(Debug, Clone)]
pub struct TrainResult {
    pub checkpoint: Checkpoint,
    pub front: furuta_msgs::ParetoFront,
    pub bag: Option<BagInfo>,
    pub bag_dir: PathBuf,
    pub stats: RunStats,
    pub elapsed_s: f64,
    pub method: TrainMethod,
    pub seed: u64,
    pub scenario: String,
    pub profile: String,
    /// The parameter spread the nominal plant drew its episodes from (empty: none).
    pub spread: String,
    /// The hardware the training ran on (the run's `plant_hardware` metadata), if not simulated.
    pub hardware: Option<String>,
    /// The elbow controller in every test scenario, 5 runs each (the paper's protocol).
    pub elbow_tests: Vec<crate::scenarios::ScenarioRow>,
}

impl TrainResult {
    /// The spread the training's episodes were drawn from, if any: the twin never takes one.
    pub fn spread_in_use(&self) -> Option<&str> {
        (!self.spread.is_empty() && self.profile == "nominal").then_some(self.spread.as_str())
    }
}

pub const CHECKPOINT_FILE: &str = "checkpoint.json";
/// The run's parameters (every node's typed config, as a ROS 2 parameter file): `--resume` loads
/// them, so a resumed run is configured as it began.
pub const PARAMETERS_FILE: &str = "parameters.yaml";

/// The method a run directory was trained with (from its checkpoint).
pub fn run_method(dir: &Path) -> Result<TrainMethod, GraphError> {
    load_checkpoint(dir)?.method_name.parse().map_err(GraphError::Inconsistent)
}

/// The checkpoint of the run in `dir`, or `None` if it has none yet; an unreadable or invalid file
/// is an error naming it.
pub fn read_checkpoint(dir: &Path) -> Result<Option<Checkpoint>, GraphError> {
    let path = dir.join(CHECKPOINT_FILE);
    match std::fs::read_to_string(&path) {
        Ok(text) => {
            serde_json::from_str(&text).map(Some).map_err(|e| GraphError::Run(format!("checkpoint {} is not valid: {e}", path.display())))
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(GraphError::Run(format!("cannot read the checkpoint {}: {e}", path.display()))),
    }
}

/// The checkpoint of a run that must have one.
pub fn load_checkpoint(dir: &Path) -> Result<Checkpoint, GraphError> {
    read_checkpoint(dir)?
        .ok_or_else(|| GraphError::Run(format!("cannot read the checkpoint {}: there is none", dir.join(CHECKPOINT_FILE).display())))
}

/// A run's checkpoint with its method and its Pareto front (the elbow included), as the report,
/// the experiment's tests and its figures read a run.
pub fn load_front(dir: &Path) -> Result<(Checkpoint, TrainMethod, furuta_msgs::ParetoFront), GraphError> {
    let checkpoint = load_checkpoint(dir)?;
    let method: TrainMethod = checkpoint.method_name.parse().map_err(GraphError::Inconsistent)?;
    let node = OptimizerNode::resume("optimizer", checkpoint.clone(), method.objective_names())
        .map_err(|e| GraphError::Run(format!("checkpoint {}: {e}", dir.join(CHECKPOINT_FILE).display())))?;
    Ok((checkpoint, method, node.front_message()))
}

/// Every node's config as one ROS 2 parameter file.
pub fn parameters_yaml(configs: &Configs, optimizer: &OptimizerConfig) -> String {
    fn section<T: serde::Serialize>(node: &str, value: &T) -> String {
        let body = serde_yaml_ng::to_string(value).unwrap_or_default();
        let indented: String = body.lines().map(|l| format!("    {l}\n")).collect();
        format!("{node}:\n  ros__parameters:\n{indented}")
    }
    [
        "# The parameters this run was started with (furuta train); `furuta train --resume` reads them.\n".to_string(),
        section("plant", &configs.plant),
        section("controller", &configs.controller),
        section("evaluator", &configs.evaluator),
        section("optimizer", optimizer),
    ]
    .concat()
}

/// The optimiser config from the parameters (defaults in config/optimizer.yaml).
pub fn optimizer_config(configs: &Configs) -> Result<OptimizerConfig, GraphError> {
    let cfg: OptimizerConfig = configs.params.node("optimizer")?;
    cfg.validate().map_err(|e| GraphError::Inconsistent(format!("optimizer: {e}")))?;
    Ok(cfg)
}

/// A training run being set up: the optimiser node (fresh or resumed), the run directory, the
/// recorder; the caller runs them on an executor (composed by [`train`], or DDS), then `finish`es.
pub struct Training {
    pub configs: Configs,
    method: TrainMethod,
    out: PathBuf,
    profile: String,
    scenario: String,
    joint_state_every: u32,
    record: Record,
    bag: BagOptions,
    metadata: BTreeMap<String, String>,
    optimizer: Rc<RefCell<OptimizerNode>>,
    recorder: Option<(Rc<RefCell<RecorderNode>>, PathBuf)>,
    seed: u64,
    started: Instant,
    /// The rigs' namespaces ("" alone: one rig at the root).
    rigs: Vec<String>,
}

impl std::fmt::Debug for Training {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Training").field("method", &self.method).field("out", &self.out).field("seed", &self.seed).finish()
    }
}

/// One node of a rig and its topic remappings (under the rig's namespace).
pub type RigNode = (Box<dyn Node>, HashMap<String, String>);

impl Training {
    /// Check everything, create (or reopen) the run directory and build the optimiser node.
    pub fn prepare(configs: &Configs, mut opts: TrainOptions) -> Result<Self, GraphError> {
        let started = Instant::now();
        let mut configs = configs.clone();
        let mut opt_cfg = opts.method.optimizer_config(optimizer_config(&configs)?);
        if let Some(iterations) = opts.iterations {
            opt_cfg.iterations = iterations;
        }
        // One seed for the run: the optimiser's and the evaluator's draws both follow it.
        if let Some(seed) = opts.seed {
            opt_cfg.seed = seed;
        }
        configs.evaluator.seed = opt_cfg.seed;
        opt_cfg.validate().map_err(|e| GraphError::Inconsistent(format!("optimizer: {e}")))?;
        configs.plant.scenario(&opts.scenario)?;
        let io = |what: &str, path: &Path, e: std::io::Error| GraphError::Run(format!("{what} {}: {e}", path.display()));
        let checkpoint_path = opts.out.join(CHECKPOINT_FILE);
        let optimizer = if opts.resume {
            let mut checkpoint = load_checkpoint(&opts.out)?;
            if checkpoint.method_name != opts.method.name() {
                return Err(GraphError::Inconsistent(format!(
                    "run {} was trained with {}, not {}",
                    opts.out.display(),
                    checkpoint.method_name,
                    opts.method.name()
                )));
            }
            // A resumed run may extend the budget; everything else stays as it was, the seed included.
            checkpoint.optimizer.config.iterations = opt_cfg.iterations.max(checkpoint.optimizer.config.iterations);
            configs.evaluator.seed = checkpoint.optimizer.config.seed;
            OptimizerNode::resume("optimizer", checkpoint, opts.method.objective_names())
                .map_err(|e| GraphError::Run(format!("resume: {e}")))?
        } else if let Some(mut checkpoint) = opts.from_checkpoint.take() {
            if checkpoint_path.exists() {
                return Err(GraphError::Inconsistent(format!("{} already holds a run: choose another --out", opts.out.display())));
            }
            if checkpoint.method_name != opts.method.name() {
                return Err(GraphError::Inconsistent(format!(
                    "the bag's run was trained with {}, not {}",
                    checkpoint.method_name,
                    opts.method.name()
                )));
            }
            checkpoint.optimizer.config.iterations = opt_cfg.iterations.max(checkpoint.optimizer.config.iterations);
            configs.evaluator.seed = checkpoint.optimizer.config.seed;
            std::fs::create_dir_all(&opts.out).map_err(|e| io("cannot create", &opts.out, e))?;
            let parameters = opts.out.join(PARAMETERS_FILE);
            std::fs::write(&parameters, parameters_yaml(&configs, &checkpoint.optimizer.config))
                .map_err(|e| io("cannot write", &parameters, e))?;
            OptimizerNode::resume("optimizer", checkpoint, opts.method.objective_names())
                .map_err(|e| GraphError::Run(format!("resume from bag: {e}")))?
        } else {
            if checkpoint_path.exists() {
                return Err(GraphError::Inconsistent(format!(
                    "{} already holds a run: pass --resume to continue it, or choose another --out",
                    opts.out.display()
                )));
            }
            std::fs::create_dir_all(&opts.out).map_err(|e| io("cannot create", &opts.out, e))?;
            let parameters = opts.out.join(PARAMETERS_FILE);
            std::fs::write(&parameters, parameters_yaml(&configs, &opt_cfg)).map_err(|e| io("cannot write", &parameters, e))?;
            let optimizer = Optimizer::new(opt_cfg.clone()).map_err(|e| GraphError::Inconsistent(format!("optimizer: {e}")))?;
            OptimizerNode::new("optimizer", optimizer, opts.method.name(), opts.method.objective_names())
        };
        let seed = optimizer.optimizer().config().seed;
        let (optimizer, rigs) = if opts.rigs.is_empty() {
            (optimizer, vec![String::new()])
        } else {
            (optimizer.with_rigs(&opts.rigs).map_err(|e| GraphError::Inconsistent(format!("rigs: {e}")))?, opts.rigs.clone())
        };
        let mut optimizer = optimizer.with_checkpoint(checkpoint_path);
        if let Some(progress) = opts.progress.take() {
            optimizer = optimizer.with_progress(progress);
        }
        Ok(Self {
            configs,
            method: opts.method,
            out: opts.out,
            profile: opts.profile,
            scenario: opts.scenario,
            joint_state_every: opts.joint_state_every,
            record: opts.record,
            bag: opts.bag,
            metadata: opts.metadata,
            optimizer: Rc::new(RefCell::new(optimizer)),
            recorder: None,
            seed,
            started,
            rigs,
        })
    }

    /// The rigs' namespaces: `/rig1`, `/rig2`, …, or "" alone for one rig at the graph's root.
    pub fn rig_namespaces(&self) -> &[String] {
        &self.rigs
    }

    /// The run's seed (optimiser and evaluator).
    pub fn seed(&self) -> u64 {
        self.seed
    }

    pub fn method(&self) -> TrainMethod {
        self.method
    }

    pub fn out(&self) -> &Path {
        &self.out
    }

    /// The optimiser node (shared: `finish` reads its results).
    pub fn optimizer_node(&self) -> Box<dyn Node> {
        Shared::boxed(&self.optimizer)
    }

    /// The evaluator, controller and simulated plant of this run (of its one rig at the root).
    pub fn simulation_nodes(&self) -> Result<Vec<Box<dyn Node>>, GraphError> {
        Ok(self.rig_nodes("")?.into_iter().map(|(node, _)| node).collect())
    }

    /// The evaluator, controller and simulated plant of the rig in `namespace`, each with the
    /// remap that puts its topics there (the composed executor's `-r`).
    pub fn rig_nodes(&self, namespace: &str) -> Result<Vec<RigNode>, GraphError> {
        let c = &self.configs;
        let evaluator = EvaluatorNode::new("evaluator", c.evaluator.clone(), self.method.robustness(), &self.scenario)?;
        let nodes: Vec<Box<dyn Node>> = vec![
            Box::new(if namespace.is_empty() { evaluator } else { evaluator.with_rig(&format!("{namespace}/evaluator")) }),
            Box::new(ControllerNode::new("controller", c.controller.clone())?),
            Box::new(PlantNode::new("plant", c.plant.clone(), &self.profile, self.joint_state_every)?),
        ];
        Ok(nodes
            .into_iter()
            .map(|node| {
                let remap = topics::namespace_remap(namespace, &node.interface());
                (node, remap)
            })
            .collect())
    }

    /// The recorder of this run, into a new bag directory of the run (`bag`, then `bag_resume_N`,
    /// so a resume never touches what was recorded); `topics` gives their QoS. None with
    /// [`Record::None`].
    pub fn recorder_node(&mut self, topics: &[TopicSpec]) -> Result<Option<Box<dyn Node>>, GraphError> {
        if self.record == Record::None {
            return Ok(None);
        }
        let bag_dir = (0..)
            .map(|i| self.out.join(if i == 0 { "bag".to_string() } else { format!("bag_resume_{i}") }))
            .find(|p| !p.exists())
            .expect("unbounded");
        let mut metadata = self.metadata.clone();
        metadata.insert("method".into(), self.method.name().into());
        metadata.insert("seed".into(), self.seed.to_string());
        metadata.insert("scenario".into(), self.scenario.clone());
        metadata.insert("plant_profile".into(), self.profile.clone());
        metadata.insert("version".into(), env!("CARGO_PKG_VERSION").into());
        metadata.insert("record".into(), self.record.name().into());
        let c = &self.configs;
        let config_record = BTreeMap::from([
            ("plant".to_string(), serde_yaml_ng::to_string(&c.plant).unwrap_or_default()),
            ("controller".to_string(), serde_yaml_ng::to_string(&c.controller).unwrap_or_default()),
            ("evaluator".to_string(), serde_yaml_ng::to_string(&c.evaluator).unwrap_or_default()),
            ("optimizer".to_string(), serde_yaml_ng::to_string(self.optimizer.borrow().optimizer().config()).unwrap_or_default()),
        ]);
        // Each rig's streams (`/rig2/qube/state`, …).
        let excluded: Vec<String> =
            self.rigs.iter().flat_map(|ns| self.record.excluded_topics().iter().map(|t| topics::in_namespace(ns, t))).collect();
        let recorder = RecorderNode::create(
            "recorder",
            &bag_dir,
            "bag",
            self.bag.writer,
            topics,
            &[("furuta_run".into(), metadata), ("furuta_config".into(), config_record)],
        )
        .map_err(|e| GraphError::Run(format!("recorder: {e}")))?
        .with_filter(self.bag.filter.clone())
        .excluding(&excluded.iter().map(String::as_str).collect::<Vec<_>>());
        let recorder = Rc::new(RefCell::new(recorder));
        let node = Shared::boxed(&recorder);
        self.recorder = Some((recorder, bag_dir));
        Ok(Some(node))
    }

    /// After the executor has stopped: close the bag, test the elbow controller, collect results.
    pub fn finish(self, stats: RunStats) -> Result<TrainResult, GraphError> {
        let (bag, bag_dir) = match &self.recorder {
            Some((recorder, dir)) => (recorder.borrow_mut().finish().map_err(|e| GraphError::Run(format!("recorder: {e}")))?, dir.clone()),
            None => (None, PathBuf::new()),
        };
        let node = self.optimizer.borrow();
        if let Some(why) = node.stopped() {
            return Err(GraphError::Run(format!(
                "{why}; {} evaluations were observed and kept in {} (continue with --resume once the rig is fixed)",
                node.observations().len(),
                self.out.join(CHECKPOINT_FILE).display()
            )));
        }
        if !node.optimizer().finished() {
            let budget = node.optimizer().config().n_init + node.optimizer().config().iterations;
            return Err(GraphError::Run(format!(
                "the graph stopped after {} of {budget} evaluations (node errors: {})",
                node.observations().len(),
                stats.node_errors
            )));
        }
        let front = node.front_message();
        let elbow = node.observations().iter().find(|o| o.candidate_id == front.elbow_candidate_id);
        let elbow_tests = match elbow {
            Some(e) => {
                let runner = crate::DirectRunner::new(self.configs.clone(), &self.profile)?;
                crate::scenarios::scenario_table(&runner, e.gains, crate::scenarios::TEST_SCENARIOS, 5, self.seed)?
            }
            None => Vec::new(),
        };
        Ok(TrainResult {
            checkpoint: node.checkpoint_data(),
            front,
            bag,
            bag_dir,
            stats,
            elapsed_s: self.started.elapsed().as_secs_f64(),
            method: self.method,
            seed: self.seed,
            scenario: self.scenario.clone(),
            profile: self.profile.clone(),
            spread: self.configs.plant.spread.clone(),
            hardware: self.metadata.get("plant_hardware").cloned(),
            elbow_tests,
        })
    }
}

/// The namespaces of `n` rigs: none for one (the graph's root), else `/rig1` … `/rigN`.
pub fn numbered_rigs(n: usize) -> Vec<String> {
    if n <= 1 { Vec::new() } else { (1..=n).map(topics::rig_namespace).collect() }
}

/// Run (or resume) a training in `opts.out` over the composed graph.
pub fn train(configs: &Configs, opts: TrainOptions) -> Result<TrainResult, GraphError> {
    train_with(configs, opts, Vec::new())
}

/// [`train`] with `extra` nodes in the graph (a viewer), added after the recorder.
pub fn train_with(configs: &Configs, opts: TrainOptions, extra: Vec<Box<dyn Node>>) -> Result<TrainResult, GraphError> {
    let mut training = Training::prepare(configs, opts)?;
    let mut exec = ComposedExecutor::new();
    let none = HashMap::new();
    exec.add(training.optimizer_node(), &none)?;
    for namespace in training.rig_namespaces().to_vec() {
        for (node, remap) in training.rig_nodes(&namespace)? {
            exec.add(node, &remap)?;
        }
    }
    if let Some(recorder) = training.recorder_node(&exec.topics())? {
        exec.add(recorder, &none)?;
    }
    for node in extra {
        exec.add(node, &none)?;
    }
    exec.run(None);
    let stats = exec.shutdown();
    training.finish(stats)
}

/// The result of a run from its directory alone (checkpoint, parameters, bag), e.g. for a run
/// driven by a launch file: `furuta report DIR`.
pub fn load_result(dir: &Path, profile: &str, scenario: &str) -> Result<TrainResult, GraphError> {
    let (checkpoint, method, front) = load_front(dir)?;
    let mut configs = Configs::load(&[&dir.join(PARAMETERS_FILE)])?;
    let seed = checkpoint.optimizer.config.seed;
    configs.evaluator.seed = seed;
    let elbow_tests = match checkpoint.observations.iter().find(|o| o.candidate_id == front.elbow_candidate_id) {
        Some(e) => crate::scenarios::scenario_table(
            &crate::DirectRunner::new(configs.clone(), profile)?,
            e.gains,
            crate::scenarios::TEST_SCENARIOS,
            5,
            seed,
        )?,
        None => Vec::new(),
    };
    let bag_dir = dir.join("bag");
    let bag = furuta_recorder::info(&bag_dir).ok();
    Ok(TrainResult {
        checkpoint,
        front,
        bag,
        bag_dir,
        stats: RunStats::default(),
        elapsed_s: 0.0,
        method,
        seed,
        scenario: scenario.to_string(),
        profile: profile.to_string(),
        spread: configs.plant.spread.clone(),
        hardware: None,
        elbow_tests,
    })
}
