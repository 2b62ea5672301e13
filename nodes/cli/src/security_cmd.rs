//! `furuta security`: an SROS2 keystore and its enclaves where `ros2 security` (sros2) is not
//! installed, laid out as it writes them (furuta_dds::keystore), so either tool's work serves both.

use std::path::PathBuf;

use clap::{Args, Subcommand};
use furuta_dds::keystore::{self, Domains, Grant};

use crate::common::input_error;

#[derive(Debug, Subcommand)]
pub enum SecurityCommand {
    /// A new keystore: its CA (identity and permissions) and the domain's signed governance
    /// (as `ros2 security create_keystore DIR`).
    CreateKeystore(KeystoreArgs),
    /// Identities and signed permissions for enclaves (as `ros2 security create_enclave DIR NAME`).
    /// An enclave named after the node kinds of a process (`/rig1/plant_evaluator`,
    /// `/optimizer_recorder`: the names a secured furuta process uses by default) may publish and
    /// subscribe only what those nodes do, in its namespace.
    CreateEnclave(EnclaveArgs),
}

#[derive(Debug, Args)]
pub struct KeystoreArgs {
    /// The keystore directory (ROS_SECURITY_KEYSTORE).
    pub dir: PathBuf,
    /// The DDS domain the governance covers, D or a range D1-D2 (default: ROS_DOMAIN_ID, else 0,
    /// as sros2).
    #[arg(long, value_name = "D[-D2]")]
    pub domain_id: Option<String>,
}

#[derive(Debug, Args)]
pub struct EnclaveArgs {
    /// The keystore directory (made by create-keystore or by sros2).
    pub dir: PathBuf,
    /// Enclave names, e.g. /optimizer_recorder /rig1/plant_evaluator.
    #[arg(required = true, value_name = "ENCLAVE")]
    pub enclaves: Vec<String>,
    /// Grant every topic and service (sros2's default policy): for tools such as a bag player,
    /// `ros2` CLI enclaves or benchmarks, not for a node that drives a motor.
    #[arg(long)]
    pub allow_all: bool,
    /// The DDS domain the permissions cover, D or a range D1-D2 (default: ROS_DOMAIN_ID, else 0,
    /// as sros2).
    #[arg(long, value_name = "D[-D2]")]
    pub domain_id: Option<String>,
}

fn domain(given: Option<&str>) -> anyhow::Result<Domains> {
    match given {
        Some(d) => Domains::parse(d).map_err(dds_error),
        None => Ok(Domains::one(furuta_dds::DdsOptions::from_env().map_err(|e| input_error(e.to_string()))?.domain_id)),
    }
}

fn dds_error(e: furuta_dds::DdsError) -> anyhow::Error {
    match e {
        furuta_dds::DdsError::Usage(m) => input_error(m),
        other => anyhow::anyhow!(other.to_string()),
    }
}

pub fn run(command: &SecurityCommand) -> anyhow::Result<()> {
    match command {
        SecurityCommand::CreateKeystore(args) => {
            let domain = domain(args.domain_id.as_deref())?;
            keystore::create_keystore(&args.dir, domain).map_err(dds_error)?;
            println!("keystore {} (domain {domain}): CA in public/ and private/, governance in enclaves/", args.dir.display());
        }
        SecurityCommand::CreateEnclave(args) => {
            let domain = domain(args.domain_id.as_deref())?;
            for enclave in &args.enclaves {
                let grant = if args.allow_all {
                    Grant::AllowAll
                } else {
                    furuta_dds::launch::grant_of_enclave(enclave).map_err(|e| input_error(e.one_line()))?
                };
                let dir = keystore::create_enclave(&args.dir, enclave, &grant, domain).map_err(dds_error)?;
                println!("enclave {enclave} (domain {domain}): {}", dir.display());
            }
        }
    }
    Ok(())
}
