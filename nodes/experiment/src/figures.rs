//! The paper's Figs 2–3: for one robust method, every seed's observations in normalised objective
//! space (performance against each margin), the Pareto front, outliers as grey circles and the
//! tested controller as a green square. SVG, and PNG rendered from it by resvg with the labels drawn
//! as strokes (`stroke_font`).

use std::fmt::Write as _;
use std::path::Path;

use furuta_graph::train::load_front;

use crate::{ExperimentError, Plan, RunTest};

const PANEL: f64 = 260.0;
const MARGIN: f64 = 46.0;

/// One panel per seed (columns) and per margin objective (rows).
pub fn fronts_svg(out: &Path, method: &str, runs: &[&RunTest]) -> Result<String, ExperimentError> {
    let mut panels = Vec::new();
    for run in runs {
        let (checkpoint, _, front) = load_front(&Plan::run_dir(out, method, run.seed))?;
        panels.push((run, checkpoint, front));
    }
    let margins = panels.first().map_or(1, |(_, _, f)| f.objective_names.len().saturating_sub(1).max(1));
    let (cols, rows) = (panels.len().max(1), margins);
    let w = cols as f64 * (PANEL + MARGIN) + MARGIN;
    let h = rows as f64 * (PANEL + MARGIN) + MARGIN + 56.0;
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="DejaVu Sans, sans-serif" font-size="11">"#
    );
    let _ = writeln!(s, r#"<rect width="{w}" height="{h}" fill="white"/>"#);
    let _ = writeln!(
        s,
        r#"<text x="{}" y="20" text-anchor="middle" font-size="14">{method}</text><text x="{0}" y="38" text-anchor="middle">observations (blue), Pareto front (red), outliers (grey circles), tested controller (green square)</text>"#,
        w / 2.0
    );
    for (c, (run, checkpoint, front)) in panels.iter().enumerate() {
        for r in 0..rows {
            let x0 = MARGIN + c as f64 * (PANEL + MARGIN);
            let y0 = 56.0 + r as f64 * (PANEL + MARGIN);
            let robust = 1 + r;
            let to_xy = |y: &[f64]| {
                let px = y.first().copied().unwrap_or(0.0).clamp(0.0, 1.0);
                let py = y.get(robust).copied().unwrap_or(0.0).clamp(0.0, 1.0);
                (x0 + px * PANEL, y0 + PANEL - py * PANEL)
            };
            let _ = writeln!(s, r#"<rect x="{x0}" y="{y0}" width="{PANEL}" height="{PANEL}" fill="none" stroke="black"/>"#);
            for t in 0..=4 {
                let v = t as f64 / 4.0;
                let _ = writeln!(s, r#"<text x="{}" y="{}" text-anchor="middle">{v:.2}</text>"#, x0 + v * PANEL, y0 + PANEL + 13.0);
                let _ = writeln!(s, r#"<text x="{}" y="{}" text-anchor="end">{v:.2}</text>"#, x0 - 4.0, y0 + PANEL - v * PANEL + 4.0);
            }
            let name = front.objective_names.get(robust).map_or("robustness", String::as_str);
            let _ = writeln!(
                s,
                r#"<text x="{}" y="{}" text-anchor="middle">seed {}: performance vs {name}</text>"#,
                x0 + PANEL / 2.0,
                y0 + PANEL + 28.0,
                run.seed
            );
            let mut staircase: Vec<(f64, f64)> =
                checkpoint.observations.iter().zip(&front.points).filter(|(_, p)| p.on_front).map(|(o, _)| to_xy(&o.objectives)).collect();
            staircase.sort_by(|a, b| a.0.total_cmp(&b.0));
            if rows == 1 && staircase.len() > 1 {
                let mut d = format!("M {} {}", staircase[0].0, staircase[0].1);
                for p in &staircase[1..] {
                    let _ = write!(d, " H {} V {}", p.0, p.1);
                }
                let _ = writeln!(s, r#"<path d="{d}" fill="none" stroke="crimson"/>"#);
            }
            for (o, p) in checkpoint.observations.iter().zip(&front.points) {
                let (x, y) = to_xy(&o.objectives);
                if o.evaluation.outlier {
                    let _ = writeln!(s, r#"<circle cx="{x:.1}" cy="{y:.1}" r="4" fill="none" stroke="grey" stroke-width="1.5"/>"#);
                } else if p.on_front {
                    let _ = writeln!(s, r#"<circle cx="{x:.1}" cy="{y:.1}" r="3" fill="crimson"/>"#);
                } else {
                    let _ = writeln!(s, r#"<circle cx="{x:.1}" cy="{y:.1}" r="2" fill="steelblue" fill-opacity="0.5"/>"#);
                }
            }
            let (x, y) = to_xy(&run.objectives);
            let _ =
                writeln!(s, r#"<rect x="{:.1}" y="{:.1}" width="9" height="9" fill="limegreen" stroke="darkgreen"/>"#, x - 4.5, y - 4.5);
        }
    }
    s.push_str("</svg>\n");
    Ok(s)
}

/// Render an SVG to a PNG file, its `<text>` labels drawn as strokes (no fonts needed).
pub fn svg_to_png(svg: &str, path: &Path) -> Result<(), ExperimentError> {
    use resvg::{tiny_skia, usvg};
    let outlined = crate::stroke_font::outline_text(svg).map_err(ExperimentError::Invalid)?;
    let tree =
        usvg::Tree::from_str(&outlined, &usvg::Options::default()).map_err(|e| ExperimentError::Invalid(format!("figure SVG: {e}")))?;
    let size = tree.size().to_int_size();
    let mut pixmap = tiny_skia::Pixmap::new(size.width(), size.height())
        .ok_or_else(|| ExperimentError::Invalid(format!("figure of {}×{} px", size.width(), size.height())))?;
    resvg::render(&tree, tiny_skia::Transform::default(), &mut pixmap.as_mut());
    pixmap.save_png(path).map_err(|e| ExperimentError::Invalid(format!("cannot write {}: {e}", path.display())))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The PNG carries the labels: ink inside each label's box, none beside it.
    #[test]
    fn the_png_draws_its_labels_without_any_font() {
        let svg = r#"<svg xmlns="http://www.w3.org/2000/svg" width="120" height="40" font-size="14"><rect width="120" height="40" fill="white"/><text x="10" y="25">0.25</text><text x="110" y="25" text-anchor="end">seed</text></svg>"#;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("label.png");
        svg_to_png(svg, &path).unwrap();
        let png = resvg::tiny_skia::Pixmap::load_png(&path).unwrap();
        let ink = |x0: u32, x1: u32| {
            (x0..x1).flat_map(|x| (0..40).map(move |y| (x, y))).filter(|&(x, y)| png.pixel(x, y).unwrap().red() < 128).count()
        };
        // "0.25" is 70 units at 14/29 px each: x 10 … 43.8; "seed" ends at 110 and is 72 units (s 17,
        // e 18, e 18, d 19 by the table's bearings): x 75.2 … 110.
        assert!(ink(10, 44) > 20, "the digits left no ink");
        assert!(ink(76, 111) > 20, "the word left no ink");
        assert_eq!(ink(0, 9) + ink(45, 75) + ink(112, 120), 0, "ink outside the labels");
    }
}
