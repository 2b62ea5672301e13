//! The run directory's human- and tool-readable outputs: the data set and the Pareto front as CSV
//! and JSON, a plot of the front (SVG, no plotting crate needed), and a Markdown summary.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use furuta_optimizer::node::Observation;

use crate::{GraphError, TrainResult};

/// Files written by [`write_run_dir`].
#[derive(Debug, Clone)]
pub struct RunFiles {
    pub observations_csv: PathBuf,
    pub front_csv: PathBuf,
    pub front_json: PathBuf,
    pub plot_svg: PathBuf,
    pub summary_md: PathBuf,
    /// The run's figures for tools: rig time, wall time, evaluations.
    pub summary_json: PathBuf,
}

fn csv_header(objective_names: &[String]) -> String {
    let mut h = "candidate_id,theta_alpha,theta_beta,theta_alpha_dot,theta_beta_dot".to_string();
    for name in objective_names {
        h.push(',');
        h.push_str(name);
    }
    h.push_str(",performance_raw,robustness_raw,robustness_kind,episodes,stable_nominal,outlier,on_front,used,not_used_because,rig,episode_s,reset_s\n");
    h
}

/// An evaluation attempt that is not data (abandoned): its row has no objectives, `used` false and
/// the reason, quoted as CSV quotes text with commas.
fn abandoned_row(a: &furuta_optimizer::node::AbandonedAttempt, objectives: usize) -> String {
    let mut row = format!("{},{},{},{},{}", a.candidate_id, a.gains[0], a.gains[1], a.gains[2], a.gains[3]);
    row.push_str(&",".repeat(objectives));
    let _ = writeln!(
        row,
        ",,,{},{},,,false,false,\"{}\",{},{},{}",
        furuta_optimizer::node::ABANDONED_KIND,
        a.episodes,
        a.reason.replace('"', "'"),
        a.rig,
        a.episode_time,
        a.reset_time
    );
    row
}

fn csv_row(o: &Observation, on_front: bool) -> String {
    let mut row = format!("{},{},{},{},{}", o.candidate_id, o.gains[0], o.gains[1], o.gains[2], o.gains[3]);
    for y in &o.objectives {
        let _ = write!(row, ",{y}");
    }
    let e = &o.evaluation;
    let _ = writeln!(
        row,
        ",{},{},{},{},{},{},{},true,,{},{},{}",
        e.performance_raw,
        e.robustness_raw,
        e.robustness_kind,
        e.episodes,
        e.stable_nominal,
        e.outlier,
        on_front,
        e.rig,
        e.episode_time,
        e.reset_time
    );
    row
}

/// Write the outputs of a finished training into `dir`.
pub fn write_run_dir(dir: &Path, result: &TrainResult) -> Result<RunFiles, GraphError> {
    let files = RunFiles {
        observations_csv: dir.join("observations.csv"),
        front_csv: dir.join("pareto_front.csv"),
        front_json: dir.join("pareto_front.json"),
        plot_svg: dir.join("pareto_front.svg"),
        summary_md: dir.join("summary.md"),
        summary_json: dir.join("summary.json"),
    };
    let write = |path: &Path, text: String| {
        std::fs::write(path, text).map_err(|e| GraphError::Run(format!("cannot write {}: {e}", path.display())))
    };
    let observations = &result.checkpoint.observations;
    let on_front: Vec<bool> = result.front.points.iter().map(|p| p.on_front).collect();
    let names = &result.front.objective_names;

    let mut all = csv_header(names);
    let mut front = csv_header(names);
    for (o, &f) in observations.iter().zip(&on_front) {
        all.push_str(&csv_row(o, f));
        if f {
            front.push_str(&csv_row(o, f));
        }
    }
    for a in &result.checkpoint.abandoned {
        all.push_str(&abandoned_row(a, names.len()));
    }
    write(&files.observations_csv, all)?;
    write(&files.front_csv, front)?;

    let elbow = observations.iter().find(|o| o.candidate_id == result.front.elbow_candidate_id);
    let json = serde_json::json!({
        "method": result.method.name(),
        "seed": result.seed,
        "scenario": result.scenario,
        "plant": result.hardware.as_deref().unwrap_or(&result.profile),
        "spread": result.spread_in_use(),
        "evaluations": observations.len(),
        "hypervolume": result.front.hypervolume,
        "objective_names": names,
        "elbow": elbow,
        "elbow_tests": result.elbow_tests,
        "front": observations.iter().zip(&on_front).filter(|(_, f)| **f).map(|(o, _)| o).collect::<Vec<_>>(),
        "set": observations,
    });
    write(&files.front_json, serde_json::to_string_pretty(&json).unwrap_or_default())?;
    write(&files.plot_svg, front_svg(observations, &on_front, elbow.map(|e| e.candidate_id), names))?;
    write(&files.summary_md, summary(result, elbow, &files))?;
    write(&files.summary_json, serde_json::to_string_pretty(&summary_json(result)).unwrap_or_default())?;
    Ok(files)
}

/// A scatter of every observation (grey), the front (red, joined by its staircase), outliers
/// (crosses) and the elbow controller (ringed), in normalised objective space.
pub fn front_svg(observations: &[Observation], on_front: &[bool], elbow: Option<u32>, names: &[String]) -> String {
    let (w, h, m) = (640.0, 480.0, 60.0);
    let two_d = names.len() >= 2;
    let point = |o: &Observation, i: usize| -> (f64, f64) {
        let x = o.objectives.first().copied().unwrap_or(0.0).clamp(0.0, 1.0);
        // Scalar BO: plot performance against the evaluation index.
        let y = if two_d { o.objectives[1].clamp(0.0, 1.0) } else { i as f64 / observations.len().max(1) as f64 };
        (m + x * (w - 2.0 * m), h - m - y * (h - 2.0 * m))
    };
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="sans-serif" font-size="12">"#
    );
    let _ = writeln!(s, r#"<rect width="{w}" height="{h}" fill="white"/>"#);
    let _ = writeln!(s, r#"<rect x="{m}" y="{m}" width="{}" height="{}" fill="none" stroke="black"/>"#, w - 2.0 * m, h - 2.0 * m);
    for t in 0..=4 {
        let v = t as f64 / 4.0;
        let x = m + v * (w - 2.0 * m);
        let y = h - m - v * (h - 2.0 * m);
        let _ = writeln!(s, r#"<text x="{x}" y="{}" text-anchor="middle">{v:.2}</text>"#, h - m + 16.0);
        let _ = writeln!(s, r#"<text x="{}" y="{}" text-anchor="end">{v:.2}</text>"#, m - 6.0, y + 4.0);
    }
    let x_label = names.first().map_or("performance", String::as_str);
    let y_label = if two_d { names[1].as_str() } else { "evaluation (fraction of the run)" };
    let _ = writeln!(s, r#"<text x="{}" y="{}" text-anchor="middle">{x_label} (normalised)</text>"#, w / 2.0, h - 15.0);
    let _ = writeln!(
        s,
        r#"<text x="15" y="{}" text-anchor="middle" transform="rotate(-90 15 {})">{y_label} (normalised)</text>"#,
        h / 2.0,
        h / 2.0
    );
    let _ = writeln!(
        s,
        r#"<text x="{}" y="30" text-anchor="middle" font-size="14">{} evaluations, {} on the front</text>"#,
        w / 2.0,
        observations.len(),
        on_front.iter().filter(|f| **f).count()
    );
    // The front's staircase, in order of the first objective.
    let mut front: Vec<(f64, f64)> = observations.iter().enumerate().filter(|(i, _)| on_front[*i]).map(|(i, o)| point(o, i)).collect();
    front.sort_by(|a, b| a.0.total_cmp(&b.0));
    if two_d && front.len() > 1 {
        let mut path = format!("M {} {}", front[0].0, front[0].1);
        for p in &front[1..] {
            let _ = write!(path, " H {} V {}", p.0, p.1);
        }
        let _ = writeln!(s, r#"<path d="{path}" fill="none" stroke="crimson" stroke-width="1"/>"#);
    }
    for (i, o) in observations.iter().enumerate() {
        let (x, y) = point(o, i);
        if o.evaluation.outlier {
            let _ = writeln!(
                s,
                r#"<path d="M {} {} L {} {} M {} {} L {} {}" stroke="darkorange" stroke-width="2"/>"#,
                x - 4.0,
                y - 4.0,
                x + 4.0,
                y + 4.0,
                x - 4.0,
                y + 4.0,
                x + 4.0,
                y - 4.0
            );
        } else if on_front[i] {
            let _ = writeln!(s, r#"<circle cx="{x}" cy="{y}" r="4" fill="crimson"/>"#);
        } else {
            let _ = writeln!(s, r#"<circle cx="{x}" cy="{y}" r="3" fill="grey" fill-opacity="0.6"/>"#);
        }
        if Some(o.candidate_id) == elbow {
            let _ = writeln!(s, r#"<circle cx="{x}" cy="{y}" r="9" fill="none" stroke="navy" stroke-width="2"/>"#);
            // Label on the side with room.
            let (lx, anchor) = if x > w - m - 90.0 { (x - 11.0, "end") } else { (x + 11.0, "start") };
            let _ = writeln!(s, r#"<text x="{lx}" y="{}" fill="navy" text-anchor="{anchor}">elbow #{}</text>"#, y - 8.0, o.candidate_id);
        }
    }
    let legend =
        [("grey", "observation"), ("crimson", "Pareto front"), ("darkorange", "outlier (failed re-check)"), ("navy", "elbow controller")];
    for (k, (colour, label)) in legend.iter().enumerate() {
        let y = m + 16.0 + 16.0 * k as f64;
        // Upper left: low performance with a high margin is the emptiest corner.
        let _ = writeln!(
            s,
            r#"<circle cx="{}" cy="{}" r="4" fill="{colour}"/><text x="{}" y="{}">{label}</text>"#,
            m + 12.0,
            y - 4.0,
            m + 22.0,
            y
        );
    }
    s.push_str("</svg>\n");
    s
}

/// `summary.json`: the training's time on the rigs and on the wall clock. Rig-seconds are on the
/// rigs' clocks (simulated seconds on a simulated rig); `wall_s` is this session's (from its start
/// or its resume to the end of the training), 0 for a report made from a run directory afterwards.
pub fn summary_json(result: &TrainResult) -> serde_json::Value {
    let (total, rigs) = result.checkpoint.rig_time();
    serde_json::json!({
        "method": result.method.name(),
        "seed": result.seed,
        "wall_s": result.elapsed_s,
        "rig_s": total.rig_s,
        "episode_s": total.episode_s,
        "reset_s": total.reset_s,
        "evaluations": total.evaluations,
        "abandoned": total.abandoned,
        "rig_s_per_evaluation": if total.evaluations > 0 { total.rig_s / total.evaluations as f64 } else { 0.0 },
        "hypervolume": result.front.hypervolume,
        "rigs": rigs,
    })
}

fn summary(result: &TrainResult, elbow: Option<&Observation>, files: &RunFiles) -> String {
    let mut s = String::new();
    let n = result.checkpoint.observations.len();
    let cfg = &result.checkpoint.optimizer.config;
    let _ = writeln!(s, "# Training run: {}\n", result.method.name());
    let _ = writeln!(s, "| | |\n|---|---|");
    let _ = writeln!(s, "| method | {} (evaluator robustness: {}) |", result.method.name(), result.method.robustness().as_str());
    let _ = writeln!(s, "| evaluations | {n} ({} Sobol + {} model-based) |", cfg.n_init, n.saturating_sub(cfg.n_init));
    let _ = writeln!(s, "| seed | {} |", result.seed);
    let plant = match (&result.hardware, result.spread_in_use()) {
        (Some(hardware), _) => format!("{hardware} (the test scenarios below: on the simulated {})", result.profile),
        (None, Some(spread)) => format!("{} (each episode drawn from spread `{spread}`)", result.profile),
        (None, None) => result.profile.clone(),
    };
    let _ = writeln!(s, "| plant, scenario | {plant}, {} |", result.scenario);
    let _ = writeln!(s, "| gain box | {:?} |", cfg.bounds);
    let _ = writeln!(s, "| hypervolume (reference {:?}) | {:.4} |", cfg.reference_point, result.front.hypervolume);
    if result.elapsed_s > 0.0 {
        let _ = writeln!(s, "| wall time | {:.1} s |", result.elapsed_s);
    }
    let episodes: u32 = result.checkpoint.observations.iter().map(|o| o.evaluation.episodes).sum();
    let _ = writeln!(s, "| episodes run | {episodes} |");
    let (total, rigs) = result.checkpoint.rig_time();
    let per_evaluation = if total.evaluations > 0 { total.rig_s / total.evaluations as f64 } else { 0.0 };
    let _ = writeln!(
        s,
        "| rig time | {:.1} rig-s: {:.1} s in episodes, {:.1} s in resets; {per_evaluation:.1} rig-s per evaluation (`summary.json`) |",
        total.rig_s, total.episode_s, total.reset_s
    );
    if rigs.len() > 1 {
        for r in &rigs {
            let _ = writeln!(
                s,
                "| rig `{}` | {} evaluations, {:.1} rig-s ({:.1} episodes, {:.1} resets) |",
                r.rig, r.evaluations, r.rig_s, r.episode_s, r.reset_s
            );
        }
    }
    let abandoned = &result.checkpoint.abandoned;
    if !abandoned.is_empty() {
        let wasted: u32 = abandoned.iter().map(|a| a.episodes).sum();
        let _ = writeln!(
            s,
            "| attempts not used as data | {} abandoned evaluations ({wasted} episodes), each tried again; listed below and in `observations.csv` (used = false) |",
            abandoned.len()
        );
    }
    if let Some(bag) = &result.bag {
        let _ =
            writeln!(s, "| bag | `{}`: {} messages, {:.1} MB |", result.bag_dir.display(), bag.message_count, bag.size_bytes as f64 / 1e6);
    }
    let _ = writeln!(s);
    if !abandoned.is_empty() {
        let _ = writeln!(s, "## Evaluation attempts not used as data\n");
        for a in abandoned {
            let _ = writeln!(s, "- candidate {} (after {} observations): {}", a.candidate_id, a.after_observations, a.reason);
        }
        let _ = writeln!(s);
    }
    match elbow {
        Some(e) => {
            let _ = writeln!(s, "## Elbow controller (candidate {})\n", e.candidate_id);
            let _ = writeln!(s, "θ = [{:.4}, {:.4}, {:.4}, {:.4}] (u = θ·[α, β, α̇, β̇])\n", e.gains[0], e.gains[1], e.gains[2], e.gains[3]);
            let _ = writeln!(s, "- performance: return {:.3}, normalised {:.3}", e.evaluation.performance_raw, e.evaluation.performance);
            let ev = &e.evaluation;
            if ev.margins.len() > 1 {
                let _ = writeln!(s, "- robustness ({}): raw {:.4?}, normalised {:.3?}", ev.robustness_kind, ev.margins_raw, ev.margins);
            } else {
                let _ = writeln!(s, "- robustness ({}): raw {:.4}, normalised {:.3}", ev.robustness_kind, ev.robustness_raw, ev.robustness);
            }
            let _ = writeln!(
                s,
                "\nReproduce its evaluation: `furuta evaluate --gains={},{},{},{} --robustness {} --seed {} --candidate {}{}`\n",
                e.gains[0],
                e.gains[1],
                e.gains[2],
                e.gains[3],
                if e.evaluation.robustness_kind == "none" { "none" } else { e.evaluation.robustness_kind.as_str() },
                result.seed,
                e.candidate_id,
                match (&result.hardware, result.spread_in_use()) {
                    (Some(_), _) => " --plant qube".to_string(),
                    (None, Some(n)) => format!(" --spread {n}"),
                    (None, None) if result.profile != "nominal" => format!(" --plant {}", result.profile),
                    (None, None) => String::new(),
                }
            );
        }
        None => {
            let _ = writeln!(s, "No stable controller was found: the front is empty.\n");
        }
    }
    if !result.elbow_tests.is_empty() {
        let _ = writeln!(s, "### The elbow controller in the test scenarios (5 runs each, reward angles in radians)\n");
        s.push_str(&crate::scenarios::scenario_markdown(&result.elbow_tests));
        s.push('\n');
    }
    let _ = writeln!(s, "## Pareto front\n");
    let names = &result.front.objective_names;
    // With several rigs, which one evaluated each point.
    let several_rigs = result.checkpoint.rig_time().1.len() > 1;
    let (rig_head, rig_rule) = if several_rigs { (" rig |", "---|") } else { ("", "") };
    let _ = writeln!(s, "| candidate |{rig_head} θ | {} | outlier |", names.join(" | "));
    let _ = writeln!(s, "|---|{rig_rule}---|{}---|", "---|".repeat(names.len()));
    for (o, p) in result.checkpoint.observations.iter().zip(&result.front.points) {
        if p.on_front {
            let ys: Vec<String> = o.objectives.iter().map(|y| format!("{y:.3}")).collect();
            let rig = if several_rigs { format!(" `{}` |", o.evaluation.rig) } else { String::new() };
            let _ = writeln!(
                s,
                "| {} |{rig} [{:.3}, {:.3}, {:.3}, {:.3}] | {} | {} |",
                o.candidate_id,
                o.gains[0],
                o.gains[1],
                o.gains[2],
                o.gains[3],
                ys.join(" | "),
                o.evaluation.outlier
            );
        }
    }
    let outliers = result.checkpoint.observations.iter().filter(|o| o.evaluation.outlier).count();
    let _ = writeln!(s, "\n{outliers} outlier(s) (kept in the data, left off the front).\n");
    let file = |p: &Path| p.file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default();
    let bag = match &result.bag {
        Some(_) => format!("the bag in `{}`", file(&result.bag_dir)),
        None => "no bag (recorded with `--record none`)".to_string(),
    };
    let _ = writeln!(
        s,
        "Files: `{}` (all evaluations), `{}`, `{}`, `{}`, `{}` (resume with `--resume`), and {bag}.",
        file(&files.observations_csv),
        file(&files.front_csv),
        file(&files.front_json),
        file(&files.plot_svg),
        crate::train::CHECKPOINT_FILE,
    );
    s
}
