//! Launch XML → the node processes to start, with every substitution resolved.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::LaunchError;

/// One node process: the program, its arguments (ROS arguments included), and how it ends.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodeProcess {
    /// The node's name (`name=`, else the exec).
    pub name: String,
    pub pkg: String,
    pub exec: String,
    /// Arguments before `--ros-args` (the `args=` attribute, split on white space).
    pub args: Vec<String>,
    /// `--ros-args` and what follows: `-r __node:=`, `-r __ns:=`, `-p`, `--params-file`, `-r from:=to`.
    pub ros_args: Vec<String>,
    /// `on_exit="shutdown"`: when this node ends, the whole launch ends.
    pub shutdown_on_exit: bool,
}

impl NodeProcess {
    /// `furuta node KIND --ros-args ROS_ARGS…`, ended with the launch when it ends.
    pub fn furuta_node(kind: &str, ros_args: Vec<String>) -> Self {
        let mut all = vec!["--ros-args".to_string()];
        all.extend(ros_args);
        Self {
            name: kind.into(),
            pkg: "furuta_mobo".into(),
            exec: "furuta".into(),
            args: vec!["node".into(), kind.into()],
            ros_args: all,
            shutdown_on_exit: true,
        }
    }
}

/// A parsed launch file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LaunchPlan {
    pub file: PathBuf,
    pub args: BTreeMap<String, String>,
    pub nodes: Vec<NodeProcess>,
    /// Environment variables set for every node (e.g. ROS_DOMAIN_ID), on top of the launcher's.
    pub env: Vec<(String, String)>,
}

struct Ctx<'a> {
    file: String,
    dir: String,
    vars: BTreeMap<String, String>,
    doc: &'a roxmltree::Document<'a>,
}

impl Ctx<'_> {
    fn err(&self, node: roxmltree::Node, message: impl Into<String>) -> LaunchError {
        let line = self.doc.text_pos_at(node.range().start).row;
        LaunchError::At { file: self.file.clone(), line, message: message.into() }
    }

    fn attr(&self, node: roxmltree::Node, name: &str) -> Result<Option<String>, LaunchError> {
        node.attribute(name).map(|v| self.substitute(node, v)).transpose()
    }

    fn required(&self, node: roxmltree::Node, name: &str) -> Result<String, LaunchError> {
        self.attr(node, name)?.ok_or_else(|| self.err(node, format!("<{}> needs the attribute `{name}`", node.tag_name().name())))
    }

    fn only(&self, node: roxmltree::Node, allowed: &[&str]) -> Result<(), LaunchError> {
        for a in node.attributes() {
            if !allowed.contains(&a.name()) {
                return Err(self.err(
                    node,
                    format!(
                        "<{}> has no attribute `{}` in this launcher (known: {})",
                        node.tag_name().name(),
                        a.name(),
                        allowed.join(", ")
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Resolve `$(var X)`, `$(env X [D])`, `$(dirname)`.
    fn substitute(&self, node: roxmltree::Node, text: &str) -> Result<String, LaunchError> {
        let mut out = String::new();
        let mut rest = text;
        while let Some(start) = rest.find("$(") {
            out.push_str(&rest[..start]);
            let after = &rest[start + 2..];
            let end = after.find(')').ok_or_else(|| self.err(node, format!("unclosed substitution in `{text}`")))?;
            let mut words = after[..end].split_whitespace();
            let value = match (words.next(), words.next(), words.next()) {
                (Some("var"), Some(name), None) => self
                    .vars
                    .get(name)
                    .cloned()
                    .ok_or_else(|| self.err(node, format!("$(var {name}): no such argument (pass {name}:=VALUE)")))?,
                (Some("env"), Some(name), default) => std::env::var(name)
                    .ok()
                    .or(default.map(str::to_string))
                    .ok_or_else(|| self.err(node, format!("$(env {name}): not set and no default")))?,
                (Some("dirname"), None, None) => self.dir.clone(),
                _ => return Err(self.err(node, format!("substitution `$({})` is not supported (var, env, dirname)", &after[..end]))),
            };
            out.push_str(&value);
            rest = &after[end + 1..];
        }
        out.push_str(rest);
        Ok(out)
    }
}

/// Parse `text` (the launch file at `file`) with the command line's `name:=value` arguments.
pub fn parse_launch(text: &str, file: &Path, cli_args: &[(String, String)]) -> Result<LaunchPlan, LaunchError> {
    let file_name = file.display().to_string();
    let doc = roxmltree::Document::parse(text)
        .map_err(|e| LaunchError::File { file: file_name.clone(), message: format!("not valid XML: {e}") })?;
    let dir =
        file.parent().map(|d| if d.as_os_str().is_empty() { Path::new(".") } else { d }).unwrap_or(Path::new(".")).display().to_string();
    let mut ctx = Ctx { file: file_name.clone(), dir, vars: BTreeMap::new(), doc: &doc };
    let root = doc.root_element();
    if root.tag_name().name() != "launch" {
        return Err(ctx.err(root, format!("the root element is <{}>, expected <launch>", root.tag_name().name())));
    }
    let given: BTreeMap<String, String> = cli_args.iter().cloned().collect();
    let mut declared = Vec::new();
    let mut nodes = Vec::new();
    for element in root.children().filter(roxmltree::Node::is_element) {
        match element.tag_name().name() {
            "arg" => {
                ctx.only(element, &["name", "default", "description"])?;
                let name = ctx.required(element, "name")?;
                let value = match (given.get(&name), ctx.attr(element, "default")?) {
                    (Some(v), _) => v.clone(),
                    (None, Some(d)) => d,
                    (None, None) => return Err(ctx.err(element, format!("argument `{name}` has no default: pass {name}:=VALUE"))),
                };
                declared.push(name.clone());
                ctx.vars.insert(name, value);
            }
            "let" => {
                ctx.only(element, &["name", "value"])?;
                let name = ctx.required(element, "name")?;
                let value = ctx.required(element, "value")?;
                ctx.vars.insert(name, value);
            }
            "node" => nodes.push(parse_node(&ctx, element)?),
            other => return Err(ctx.err(element, format!("<{other}> is not supported by this launcher (arg, let, node)"))),
        }
    }
    for name in given.keys() {
        if !declared.contains(name) {
            return Err(LaunchError::File {
                file: file_name,
                message: format!("argument `{name}` is not declared (declared: {})", declared.join(", ")),
            });
        }
    }
    if nodes.is_empty() {
        return Err(LaunchError::File { file: file_name, message: "no <node> to launch".into() });
    }
    Ok(LaunchPlan { file: file.to_path_buf(), args: ctx.vars.clone(), nodes, env: Vec::new() })
}

fn parse_node(ctx: &Ctx, element: roxmltree::Node) -> Result<NodeProcess, LaunchError> {
    ctx.only(element, &["pkg", "exec", "name", "namespace", "args", "output", "on_exit"])?;
    let pkg = ctx.required(element, "pkg")?;
    let exec = ctx.required(element, "exec")?;
    let name = ctx.attr(element, "name")?.unwrap_or_else(|| exec.clone());
    let args = ctx.attr(element, "args")?.map(|a| a.split_whitespace().map(str::to_string).collect()).unwrap_or_default();
    let shutdown_on_exit = match ctx.attr(element, "on_exit")?.as_deref() {
        None => false,
        Some("shutdown") => true,
        Some(other) => return Err(ctx.err(element, format!("on_exit=\"{other}\" is not supported (shutdown)"))),
    };
    let args: Vec<String> = args;
    // A process of several nodes (`node plant+evaluator`, a rig) keeps its nodes' own names: its
    // launch name only names the process.
    let composite = args.iter().any(|a| a.contains('+'));
    let mut ros_args = vec!["--ros-args".to_string()];
    if !composite {
        ros_args.extend(["-r".into(), format!("__node:={name}")]);
    }
    if let Some(ns) = ctx.attr(element, "namespace")? {
        ros_args.extend(["-r".into(), format!("__ns:={ns}")]);
    }
    for child in element.children().filter(roxmltree::Node::is_element) {
        match child.tag_name().name() {
            "param" => {
                ctx.only(child, &["name", "value", "from"])?;
                match (ctx.attr(child, "name")?, ctx.attr(child, "value")?, ctx.attr(child, "from")?) {
                    (Some(n), Some(v), None) => ros_args.extend(["-p".into(), format!("{n}:={v}")]),
                    (None, None, Some(f)) => {
                        if !Path::new(&f).is_file() {
                            return Err(ctx.err(child, format!("parameter file `{f}` does not exist")));
                        }
                        ros_args.extend(["--params-file".into(), f]);
                    }
                    _ => return Err(ctx.err(child, "<param> takes either name and value, or from")),
                }
            }
            "remap" => {
                ctx.only(child, &["from", "to"])?;
                let from = ctx.required(child, "from")?;
                let to = ctx.required(child, "to")?;
                ros_args.extend(["-r".into(), format!("{from}:={to}")]);
            }
            other => return Err(ctx.err(child, format!("<{other}> inside <node> is not supported (param, remap)"))),
        }
    }
    Ok(NodeProcess { name, pkg, exec, args, ros_args, shutdown_on_exit })
}

#[cfg(test)]
mod tests {
    use super::*;

    const FILE: &str = r#"<launch>
  <arg name="profile" default="nominal" description="plant profile"/>
  <arg name="domain"/>
  <let name="cfg" value="$(dirname)/cfg.yaml"/>
  <node pkg="furuta_mobo" exec="furuta" name="plant" namespace="/qube1" args="node plant" on_exit="shutdown">
    <param name="profile" value="$(var profile)"/>
    <remap from="/qube/state" to="/qube1/state"/>
  </node>
  <node pkg="furuta_mobo" exec="furuta" name="controller" args="node controller">
    <param name="domain_hint" value="$(var domain)"/>
  </node>
</launch>"#;

    #[test]
    fn nodes_become_ros_arguments() {
        let plan = parse_launch(FILE, Path::new("launch_scripts/x.launch.xml"), &[("domain".into(), "7".into())]).unwrap();
        assert_eq!(plan.nodes.len(), 2);
        let plant = &plan.nodes[0];
        assert_eq!(plant.args, vec!["node", "plant"]);
        assert!(plant.shutdown_on_exit);
        assert_eq!(
            plant.ros_args,
            vec!["--ros-args", "-r", "__node:=plant", "-r", "__ns:=/qube1", "-p", "profile:=nominal", "-r", "/qube/state:=/qube1/state"]
        );
        assert_eq!(plan.nodes[1].ros_args[3..], ["-p".to_string(), "domain_hint:=7".to_string()]);
        assert_eq!(plan.args["cfg"], "launch_scripts/cfg.yaml");
        let twin =
            parse_launch(FILE, Path::new("x.launch.xml"), &[("domain".into(), "1".into()), ("profile".into(), "twin".into())]).unwrap();
        assert_eq!(twin.nodes[0].ros_args[6], "profile:=twin");
    }

    #[test]
    fn errors_name_file_line_and_problem() {
        let cases = [
            (FILE.to_string(), vec![], "argument `domain` has no default"),
            (FILE.to_string(), vec![("domian".to_string(), "1".to_string())], "line 3: argument `domain` has no default"),
            (FILE.replace("<let ", "<group "), vec![("domain".into(), "1".into())], "line 4: <group> is not supported"),
            (FILE.replace("namespace=", "namespase="), vec![("domain".into(), "1".into())], "no attribute `namespase`"),
            (FILE.replace("$(var profile)", "$(var profil)"), vec![("domain".into(), "1".into())], "$(var profil): no such argument"),
            (FILE.replace("</launch>", ""), vec![], "not valid XML"),
            (
                FILE.replace("<remap from=\"/qube/state\" to=\"/qube1/state\"/>", "<param from=\"/nonexistent.yaml\"/>"),
                vec![("domain".into(), "1".into())],
                "`/nonexistent.yaml` does not exist",
            ),
        ];
        for (text, args, needle) in cases {
            let err = parse_launch(&text, Path::new("f.launch.xml"), &args).unwrap_err().to_string();
            assert!(err.contains(needle) && err.starts_with("f.launch.xml"), "expected `{needle}` in: {err}");
        }
        let err = parse_launch(FILE, Path::new("f.launch.xml"), &[("domain".into(), "1".into()), ("extra".into(), "2".into())])
            .unwrap_err()
            .to_string();
        assert!(err.contains("argument `extra` is not declared"), "{err}");
    }
}
