//! Commands on the Qube (`furuta evaluate | episode | scenarios --plant qube`): the bridge and the
//! node that asks for and judges the episodes run in this one process, so the 500 Hz loop runs in the
//! bridge's own thread and the judgement beside it, as in the rig of a hardware training. The run
//! goes over DDS all the same (loopback unless ROS_AUTOMATIC_DISCOVERY_RANGE says otherwise), so a
//! recorder, a viewer or `ros2 topic echo` on the lab PC sees it. Before every episode the bridge
//! resets the pendulum upright (README "On the lab PC").
//!
//! The card is opened for each run and closed (0 V, amplifier off) after it; between two runs the
//! motor is off, which is when `scenarios` asks the operator to change the hardware.

use std::io::BufRead;
use std::path::PathBuf;

use clap::Args;
use furuta_dds::launch::{InnerLoopOption, NodeOptions, build_node};
use furuta_dds::{DdsExecutor, DdsOptions};
use furuta_graph::Configs;
use furuta_runtime::Node;

use crate::common::input_error;

/// The card and the SDK of a command on the Qube.
#[derive(Debug, Clone, Args)]
pub struct QubeArgs {
    /// With --plant qube: the HIL SDK's libhil.so (default: QUANSER_HIL_LIBRARY, else the SDK's
    /// install locations).
    #[arg(long, value_name = "PATH")]
    pub hil_library: Option<PathBuf>,
    /// With --plant qube: the card type.
    #[arg(long, default_value = "qube_servo2_usb")]
    pub card: String,
    /// With --plant qube: the card's id.
    #[arg(long, default_value = "0")]
    pub card_id: String,
    /// With --plant qube: the DDS domain of the run's topics (default: ROS_DOMAIN_ID, else 0).
    #[arg(long)]
    pub domain_id: Option<u16>,
    /// With --plant qube: the operator's answers, one line each, instead of the terminal (`-` or a
    /// file; e.g. a script that changes the rig, or a test's): each prompt reads one line.
    #[arg(long, value_name = "FILE")]
    pub answers: Option<PathBuf>,
}

impl QubeArgs {
    /// Where the card is named, for reports: `qube_servo2_usb card 0`.
    pub fn card_name(&self) -> String {
        format!("{} card {}", self.card, self.card_id)
    }
}

/// Run `nodes` beside the Qube bridge until one of them asks to stop (or a signal, or the bridge's
/// own stop). The card is closed safely when this returns, whatever happened.
pub fn run_beside_the_qube(configs: &Configs, qube: &QubeArgs, nodes: Vec<Box<dyn Node>>) -> anyhow::Result<()> {
    let mut dds = DdsOptions::from_env().map_err(|e| input_error(e.to_string()))?;
    if let Some(domain) = qube.domain_id {
        dds.domain_id = domain;
    }
    dds.handle_signals = true;
    let options = NodeOptions {
        profile: "qube".into(),
        card: furuta_qube::CardOptions { card: qube.card.clone(), card_id: qube.card_id.clone(), hil_library: qube.hil_library.clone() },
        inner_loop: InnerLoopOption::Local,
        ..NodeOptions::default()
    };
    let (plant, _) = build_node("plant", configs, &options).map_err(|e| {
        if e.is_input() { input_error(e.one_line()) } else { anyhow::anyhow!("cannot start the Qube bridge: {}", e.one_line()) }
    })?;
    let mut exec = DdsExecutor::new(dds)?;
    // The bridge first: it hears the first request, published from the next node's on_start.
    exec.add(plant)?;
    for node in nodes {
        exec.add(node)?;
    }
    let stats = exec.run()?;
    if let Some(reason) = furuta_qube::fatal_error() {
        anyhow::bail!("the Qube bridge stopped the run: {reason}");
    }
    if stats.signalled {
        anyhow::bail!("stopped by a signal: the run is incomplete (the motor is off)");
    }
    Ok(())
}

/// The operator: prompts on stderr, answers from the terminal or from `--answers`.
pub struct Operator {
    answers: Box<dyn BufRead>,
}

impl Operator {
    pub fn new(qube: &QubeArgs) -> anyhow::Result<Self> {
        let answers: Box<dyn BufRead> = match &qube.answers {
            None => Box::new(std::io::BufReader::new(std::io::stdin())),
            Some(p) if p.as_os_str() == "-" => Box::new(std::io::BufReader::new(std::io::stdin())),
            Some(p) => Box::new(std::io::BufReader::new(
                std::fs::File::open(p).map_err(|e| input_error(format!("--answers {}: {e}", p.display())))?,
            )),
        };
        Ok(Self { answers })
    }

    /// Say what to do, and wait for one line (Enter); the line itself is ignored. No more answers
    /// is an error: the rig would run in a state nobody confirmed.
    pub fn ask(&mut self, what: &str) -> anyhow::Result<()> {
        eprintln!("\n>>> {what}, then press Enter.");
        let mut line = String::new();
        if self.answers.read_line(&mut line)? == 0 {
            anyhow::bail!("no answer to \"{what}\": stopped with the motor off");
        }
        Ok(())
    }
}

/// What the operator is asked before each of `scenarios` is run (None: nothing to change), and at
/// the end: tape a scenario's mass on where it differs from what is on, take it off where the next
/// one has none, and take it off when done.
pub fn operator_steps(configs: &Configs, scenarios: &[&str]) -> anyhow::Result<(Vec<Option<String>>, Option<String>)> {
    // What is on the pendulum: (mass, distance beyond the tip).
    let mut taped = (0.0, 0.0);
    let mut steps = Vec::new();
    for name in scenarios {
        let s = configs.plant.scenario(name).map_err(|e| input_error(e.to_string()))?;
        let wanted = (s.added_mass, s.added_mass_beyond_tip);
        steps.push(match hardware_change(configs, name)? {
            _ if wanted == taped => None,
            Some(what) if taped.0 > 0.0 => Some(what.replacen(": ", ": take the added mass off, then ", 1)),
            Some(what) => Some(what),
            None => Some(format!("Scenario {name}: take every added mass off the pendulum; let it hang still")),
        });
        taped = wanted;
    }
    Ok((steps, (taped.0 > 0.0).then(|| "Done: take the added mass off the pendulum".to_string())))
}

/// What the operator must do to the hardware for a scenario, in words: the added mass of its
/// parts (noise is injected by the bridge). None when nothing is to be taped.
pub fn hardware_change(configs: &Configs, scenario: &str) -> anyhow::Result<Option<String>> {
    let s = configs.plant.scenario(scenario).map_err(|e| input_error(e.to_string()))?;
    if s.added_mass == 0.0 {
        return Ok(None);
    }
    let grams = s.added_mass * 1e3;
    Ok(Some(if s.added_mass_beyond_tip > 0.0 {
        format!(
            "Scenario {scenario}: lengthen the pendulum by {:.0} cm and tape {grams:.0} g at its new tip; let it hang still",
            s.added_mass_beyond_tip * 1e2
        )
    } else {
        format!("Scenario {scenario}: tape {grams:.0} g at the pendulum's tip; let it hang still")
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_operator_is_asked_to_tape_each_mass_on_and_off_once() {
        let configs = Configs::load(&[]).unwrap();
        let names = ["standard", "mass_5g", "mass_5g+motor_noise+encoder_noise", "mass_10g_long", "motor_noise", "encoder_noise"];
        let (steps, end) = operator_steps(&configs, &names).unwrap();
        assert_eq!(steps[0], None, "nothing taped for the standard scenario");
        assert_eq!(steps[1].as_deref(), Some("Scenario mass_5g: tape 5 g at the pendulum's tip; let it hang still"));
        // The same 5 g stay on for the noisy +5 g.
        assert_eq!(steps[2], None);
        assert_eq!(
            steps[3].as_deref(),
            Some(
                "Scenario mass_10g_long: take the added mass off, then lengthen the pendulum by 8 cm and tape 10 g at its new tip; let it hang still"
            )
        );
        assert!(steps[4].as_deref().is_some_and(|s| s.starts_with("Scenario motor_noise: take every added mass off")));
        assert_eq!(steps[5], None);
        assert_eq!(end, None, "nothing left on");
        let (_, end) = operator_steps(&configs, &["mass_2g"]).unwrap();
        assert!(end.is_some_and(|s| s.contains("take the added mass off")));
        assert!(operator_steps(&configs, &["mass_3g"]).unwrap_err().to_string().contains("mass_3g"));
    }
}
