//! ROS 2 command-line arguments (`--ros-args … [--]`), the subset the graph uses: `-r __node:=NAME`,
//! `-r __ns:=/NS`, `-r from:=to`, `-p name:=value`, `--params-file FILE`, `--enclave NAME` (long
//! forms `--remap`, `--param`, short `-e` too). `--log-level` and `--enable-/--disable-*` flags are accepted and ignored (logs
//! follow `RUST_LOG`). ros2-client parses none of this.

use std::path::PathBuf;

use furuta_runtime::topics::valid_base_name;

use crate::DdsError;

/// Parsed ROS arguments.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RosArgs {
    /// `__node`.
    pub node_name: Option<String>,
    /// `__ns`, absolute.
    pub namespace: Option<String>,
    /// Topic remaps `from → to`, both resolved to absolute names.
    pub remap: Vec<(String, String)>,
    /// `-p` assignments, `name:=value`, in order.
    pub params: Vec<String>,
    pub params_files: Vec<PathBuf>,
    /// `--enclave`: the DDS security enclave of the process ([`crate::security`]).
    pub enclave: Option<String>,
}

impl RosArgs {
    /// Parse a command line: arguments before `--ros-args` are refused (the nodes take none),
    /// those after it are ROS arguments until `--` or the end; `--ros-args` may appear again.
    pub fn parse<S: AsRef<str>>(args: &[S]) -> Result<Self, DdsError> {
        let mut out = RosArgs::default();
        let mut in_ros = false;
        let mut it = args.iter().map(AsRef::as_ref);
        let usage = |m: String| Err(DdsError::Usage(m));
        while let Some(arg) = it.next() {
            if arg == "--ros-args" {
                in_ros = true;
                continue;
            }
            if !in_ros {
                return usage(format!("unexpected argument `{arg}` (node options go after --ros-args, e.g. --ros-args -p profile:=twin)"));
            }
            let mut value = |flag: &str| it.next().map(str::to_string).ok_or_else(|| DdsError::Usage(format!("{flag} needs a value")));
            match arg {
                "--" => in_ros = false,
                "-r" | "--remap" => {
                    let rule = value(arg)?;
                    out.remap_rule(&rule)?;
                }
                "-p" | "--param" => {
                    let assignment = value(arg)?;
                    if !assignment.contains(":=") {
                        return usage(format!("-p {assignment}: expected name:=value"));
                    }
                    out.params.push(assignment);
                }
                "--params-file" => out.params_files.push(PathBuf::from(value(arg)?)),
                "-e" | "--enclave" => {
                    let enclave = value(arg)?;
                    crate::security::check_enclave_name(&enclave)?;
                    out.enclave = Some(enclave);
                }
                "--log-level" => {
                    value(arg)?;
                }
                flag if flag.starts_with("--enable-") || flag.starts_with("--disable-") => {}
                other => {
                    return usage(format!("unsupported ROS argument `{other}` (supported: -r, -p, --params-file, --enclave, --log-level)"));
                }
            }
        }
        // Remap targets and sources are resolved against the namespace only once it is known.
        let ns = out.namespace.clone().unwrap_or_else(|| "/".into());
        out.remap = out.remap.iter().map(|(f, t)| (resolve(&ns, f), resolve(&ns, t))).collect();
        Ok(out)
    }

    fn remap_rule(&mut self, rule: &str) -> Result<(), DdsError> {
        let Some((from, to)) = rule.split_once(":=") else {
            return Err(DdsError::Usage(format!("-r {rule}: expected from:=to")));
        };
        if from.is_empty() || to.is_empty() {
            return Err(DdsError::Usage(format!("-r {rule}: empty name")));
        }
        match from {
            "__node" | "__name" => {
                if !valid_base_name(to) {
                    return Err(DdsError::Usage(format!(
                        "-r __node:={to}: a node name is letters, digits and _, not starting with a digit"
                    )));
                }
                self.node_name = Some(to.to_string());
            }
            "__ns" => {
                let ns = if to.starts_with('/') { to.to_string() } else { format!("/{to}") };
                let ns = if ns.len() > 1 { ns.trim_end_matches('/').to_string() } else { ns };
                if ns.len() > 1 && !ns[1..].split('/').all(valid_base_name) {
                    return Err(DdsError::Usage(format!("-r __ns:={to}: not a valid namespace")));
                }
                self.namespace = Some(ns);
            }
            f if f.starts_with("__") => return Err(DdsError::Usage(format!("-r {rule}: unknown special name {f}"))),
            _ => self.remap.push((from.to_string(), to.to_string())),
        }
        Ok(())
    }
}

/// A ROS name made absolute: `a/b` in namespace `/ns` is `/ns/a/b`; `/a` stays.
pub fn resolve(namespace: &str, name: &str) -> String {
    if name.starts_with('/') {
        name.to_string()
    } else if namespace == "/" {
        format!("/{name}")
    } else {
        format!("{namespace}/{name}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_ros_subset() {
        let a = RosArgs::parse(&[
            "--ros-args",
            "-r",
            "__node:=plant_a",
            "-r",
            "__ns:=/lab",
            "-r",
            "/qube/state:=/sim/state",
            "-r",
            "qube/command:=cmd",
            "-p",
            "profile:=twin",
            "--params-file",
            "x.yaml",
            "--log-level",
            "debug",
            "--enclave",
            "/lab/plant",
            "--",
        ])
        .unwrap();
        assert_eq!(a.enclave.as_deref(), Some("/lab/plant"));
        assert_eq!(a.node_name.as_deref(), Some("plant_a"));
        assert_eq!(a.namespace.as_deref(), Some("/lab"));
        assert_eq!(a.remap, vec![("/qube/state".into(), "/sim/state".into()), ("/lab/qube/command".into(), "/lab/cmd".into())]);
        assert_eq!(a.params, vec!["profile:=twin".to_string()]);
        assert_eq!(a.params_files, vec![PathBuf::from("x.yaml")]);
        assert_eq!(RosArgs::parse::<&str>(&[]).unwrap(), RosArgs::default());
    }

    #[test]
    fn refuses_what_it_does_not_know() {
        for bad in [
            &["-p", "a:=1"][..],
            &["--ros-args", "-p", "a=1"],
            &["--ros-args", "-r", "x"],
            &["--ros-args", "-x"],
            &["--ros-args", "-r", "__node:=9x"],
            &["--ros-args", "--enclave", "lab/plant"],
            &["--ros-args", "-e"],
            &["--ros-args", "-p"],
        ] {
            let err = RosArgs::parse(bad).unwrap_err();
            assert!(matches!(err, DdsError::Usage(_)), "{bad:?}: {err}");
        }
    }
}
