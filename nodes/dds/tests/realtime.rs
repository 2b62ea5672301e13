//! The realtime loop closed over DDS (`loop:=dds`, the middleware option), three processes: the
//! plant on its own 500 Hz clock, the controller, and the evaluator here. The controller process is killed with SIGKILL mid-episode: the plant
//! must switch to 0 V within its hold limit and end the episode as a communication fault, the
//! evaluator must report the fault and re-run the episode once a controller is back, and the
//! evaluation must complete. Domain 160.

mod support;

use std::cell::RefCell;
use std::rc::Rc;
use std::time::{Duration, Instant};

use furuta_dds::{DdsOptions, Ready, run_nodes};
use furuta_evaluator::RobustnessKind;
use furuta_evaluator::node::EvaluatorNode;
use furuta_graph::CandidateSource;
use furuta_msgs::{EpisodeResult, Message, QubeState, RosMessage};
use furuta_runtime::{Context, Interface, Node, NodeError, TopicSpec, topics};
use support::*;

/// Records states, commands and episode results; kills and restarts the controller process when
/// the first episode to get half-way through does (on a loaded machine a loopback stall can fault
/// an episode earlier; that one is re-run like any other).
struct Saboteur {
    states: Vec<QubeState>,
    results: Vec<EpisodeResult>,
    controller: Option<NodeProcess>,
    restart: Box<dyn Fn() -> NodeProcess>,
    /// (episode, step) of the kill.
    killed_at: Option<(u32, u32)>,
    restarted: bool,
}

impl Node for Saboteur {
    fn name(&self) -> &str {
        "saboteur"
    }
    fn interface(&self) -> Interface {
        Interface {
            publishes: vec![],
            subscribes: vec![
                TopicSpec::new(topics::STATE, QubeState::TYPE_NAME, topics::LOOP),
                TopicSpec::new(topics::EPISODE_RESULT, EpisodeResult::TYPE_NAME, topics::EPISODE),
            ],
        }
    }
    fn on_message(&mut self, _: &str, message: &Message, _: &mut dyn Context) -> Result<(), NodeError> {
        match message {
            Message::QubeState(s) => {
                self.states.push(*s);
                if self.killed_at.is_none() && s.step == 400 {
                    if let Some(mut controller) = self.controller.take() {
                        controller.child.take().map(|mut c| {
                            c.kill().unwrap(); // SIGKILL: no on_shutdown, no goodbye
                            c.wait().unwrap()
                        });
                    }
                    self.killed_at = Some((s.episode_id, s.step));
                }
            }
            Message::EpisodeResult(r) => {
                self.results.push(r.clone());
                if r.fault && !self.restarted {
                    self.restarted = true;
                    self.controller = Some((self.restart)());
                }
            }
            _ => {}
        }
        Ok(())
    }
}

#[test]
fn a_killed_controller_means_zero_volts_a_fault_and_a_rerun() {
    init_logs();
    let domain = 160;
    let dir = scratch("realtime");
    let params = fast_params(&dir);
    let mut configs = fast_configs(&params);
    // Loopback DDS on a loaded 2-core machine stalls for several ms now and then (README): a hold
    // limit of 25 samples (50 ms) keeps those from faulting most episodes, while the dead
    // controller still trips it. Re-runs without a bound: until the new controller process is
    // started and discovered, every re-run faults within ~60 ms, and on a starved machine that can
    // take seconds; the run's 120 s guard is the "no progress" limit.
    configs.evaluator.max_fault_retries = 100_000;
    let params_arg = params.to_str().unwrap().to_string();
    let mut plant = NodeProcess::start(
        &dir,
        "plant",
        &["--ros-args", "--params-file", &params_arg, "-p", "timing:=realtime", "-p", "loop:=dds", "-p", "hold_limit:=25"],
        domain,
    );
    let start_controller = {
        let (dir, params_arg) = (dir.clone(), params_arg.clone());
        move || NodeProcess::start(&dir, "controller", &["--ros-args", "--params-file", &params_arg], domain)
    };
    let saboteur = Rc::new(RefCell::new(Saboteur {
        states: Vec::new(),
        results: Vec::new(),
        controller: Some(start_controller()),
        restart: Box::new(start_controller),
        killed_at: None,
        restarted: false,
    }));
    let source = Rc::new(RefCell::new(CandidateSource::new(&[LQR], "manual")));
    let evaluator = EvaluatorNode::new("evaluator", configs.evaluator.clone(), RobustnessKind::None, "standard").unwrap();
    let mut opts = DdsOptions::localhost(domain);
    opts.ready = Ready::evaluator();
    opts.ready_timeout = Duration::from_secs(60);
    opts.max_duration = Some(Duration::from_secs(120));
    let t0 = Instant::now();
    let stats = run_nodes(vec![Shared::boxed(&saboteur), Shared::boxed(&source), Box::new(evaluator)], &opts).unwrap();
    let plant_log = plant.log_text();
    plant.terminate();

    let s = saboteur.borrow();
    let evaluations = &source.borrow().evaluations;
    assert_eq!(evaluations.len(), 1, "the evaluation completed despite the fault ({:?}, {stats:?}); plant log:\n{plant_log}", t0.elapsed());
    let (episode, killed) = s.killed_at.expect("the controller was killed");
    // That episode ended as a communication fault after the kill (how many samples after depends
    // on scheduling: the hold limit counts from the last command that arrived).
    let fault = s.states.iter().find(|x| x.episode_id == episode && x.status == QubeState::STATUS_COMM_FAULT).expect("a comm-fault sample");
    assert!(fault.step > killed, "fault at step {} after the kill at {killed}", fault.step);
    assert!(s.states.iter().filter(|x| x.episode_id == episode).all(|x| x.step <= fault.step), "the plant ran on after the fault");
    // The evaluator reported the fault and re-ran that episode (same spec, new id) to the end.
    let killed_result = s.results.iter().find(|r| r.episode_id == episode).expect("a result of the killed episode");
    assert!(killed_result.fault, "{killed_result:?}");
    let performance_episodes = configs.evaluator.performance_episodes as usize;
    let clean: Vec<_> = s.results.iter().filter(|r| !r.fault).collect();
    assert_eq!(clean.len(), performance_episodes, "{:?}", s.results);
    assert!(clean.iter().all(|r| r.stable), "LQR with the realtime loop's extra sample of delay is stable: {:?}", s.results);
    // The realised delay is measured from the stamps: a command is stamped after its state (its
    // size is scheduling's; `furuta bench realtime --loop dds` prints it).
    assert!(clean.iter().all(|r| r.realised_delay > 0.0), "{:?}", s.results);
    // Every faulted episode was re-run (the first re-run may fault too, while the new controller
    // is still being discovered): episodes = clean ones + faulted ones.
    let faults = s.results.iter().filter(|r| r.fault).count();
    assert!(
        evaluations[0].stable_nominal && evaluations[0].episodes as usize == performance_episodes + faults,
        "{:?} {:?}",
        evaluations[0],
        s.results
    );
}
