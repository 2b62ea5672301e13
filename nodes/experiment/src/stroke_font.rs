//! The PNG figures' labels as strokes of the Hershey simplex font, so rendering needs no font files
//! and no text-shaping stack (a cold-build cost), and a machine without fonts still gets its labels.
//!
//! `hershey_simplex.jhf` is the simplex Roman of the Usenet distribution of the Hershey fonts
//! (`futural.jhf`; its full stop, comma, colon and semicolon, which sit half-way up there, are
//! `romans.jhf`'s glyphs 710–713, on the baseline), one glyph per line for ASCII 32–126 without the
//! glyph number: the vertex count (the bearing pair and pen lifts included), then pairs of
//! characters, each coordinate `c − 'R'` with y down; the first pair is the left and right
//! bearing, and " R" lifts the pen. Caps span y = −12 … 9, the baseline is y = 9.
//!
//! The distribution's terms ask that these acknowledgements go with the font data: the Hershey
//! Fonts were originally created by Dr. A. V. Hershey while working at the U. S. National Bureau
//! of Standards; the format of the font data in this distribution was originally created by
//! James Hurt, Cognition, Inc., 900 Technology Park Drive, Billerica, MA 01821.

use std::fmt::Write as _;
use std::sync::OnceLock;

const SIMPLEX: &str = include_str!("hershey_simplex.jhf");
const FIRST: u32 = 32;
/// Font units per pixel of font size: the caps (21 units) are 0.72 em, as in DejaVu Sans.
const UNITS_PER_EM: f64 = 29.0;
const BASELINE: i32 = 9;

#[derive(Debug, Clone, PartialEq)]
struct Glyph {
    left: i32,
    right: i32,
    strokes: Vec<Vec<(i32, i32)>>,
}

/// One `.jhf` line (without the glyph number), or why it is not one.
fn parse_glyph(line: &str) -> Result<Glyph, String> {
    let digits = line.find(|c: char| !c.is_ascii_digit()).ok_or("no coordinates")?;
    let count: usize = line[..digits].parse().map_err(|_| "no vertex count")?;
    let body = &line.as_bytes()[digits..];
    if body.len() != 2 * count {
        return Err(format!("{count} vertices announced, {} characters given", body.len()));
    }
    let at = |i: usize| i32::from(body[i]) - i32::from(b'R');
    let mut glyph = Glyph { left: at(0), right: at(1), strokes: Vec::new() };
    let mut stroke = Vec::new();
    for pair in (2..body.len()).step_by(2) {
        if &body[pair..pair + 2] == b" R" {
            glyph.strokes.extend((!stroke.is_empty()).then(|| std::mem::take(&mut stroke)));
        } else {
            stroke.push((at(pair), at(pair + 1)));
        }
    }
    glyph.strokes.extend((!stroke.is_empty()).then_some(stroke));
    Ok(glyph)
}

fn glyphs() -> &'static [Glyph] {
    static GLYPHS: OnceLock<Vec<Glyph>> = OnceLock::new();
    GLYPHS.get_or_init(|| {
        SIMPLEX
            .lines()
            .enumerate()
            // The table is part of the source and its test checks every line.
            .map(|(i, line)| parse_glyph(line).unwrap_or_else(|e| panic!("hershey_simplex.jhf line {}: {e}", i + 1)))
            .collect()
    })
}

/// The glyph of `c`; a character outside printable ASCII is drawn as '?'.
fn glyph(c: char) -> &'static Glyph {
    let all = glyphs();
    let index = u32::from(c).checked_sub(FIRST).map(|i| i as usize).filter(|&i| i < all.len());
    &all[index.unwrap_or((u32::from('?') - FIRST) as usize)]
}

/// Where a label sits relative to its anchor point, as SVG's `text-anchor`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Anchor {
    Start,
    Middle,
    End,
}

/// The advance of `text` in font units.
fn advance(text: &str) -> i32 {
    text.chars().map(|c| glyph(c).right - glyph(c).left).sum()
}

/// SVG path data drawing `text` with its baseline's anchor point at (`x`, `y`), `size` px high
/// as a font size.
pub fn label_path(text: &str, x: f64, y: f64, size: f64, anchor: Anchor) -> String {
    let scale = size / UNITS_PER_EM;
    let width = f64::from(advance(text)) * scale;
    let mut pen = x - match anchor {
        Anchor::Start => 0.0,
        Anchor::Middle => width / 2.0,
        Anchor::End => width,
    };
    let mut d = String::new();
    for c in text.chars() {
        let g = glyph(c);
        for stroke in &g.strokes {
            for (i, &(gx, gy)) in stroke.iter().enumerate() {
                let px = pen + f64::from(gx - g.left) * scale;
                let py = y + f64::from(gy - BASELINE) * scale;
                let _ = write!(d, "{}{px:.2} {py:.2} ", if i == 0 { "M" } else { "L" });
            }
            // A one-vertex stroke (a dot) still needs a segment for its round cap.
            if stroke.len() == 1 {
                d.push_str("l 0.01 0 ");
            }
        }
        pen += f64::from(g.right - g.left) * scale;
    }
    d.truncate(d.trim_end().len());
    d
}

/// The SVG with every `<text>` element replaced by its label drawn as strokes (x, y, font-size
/// and text-anchor as SVG inherits them; everything else copied byte for byte).
pub fn outline_text(svg: &str) -> Result<String, String> {
    let doc = roxmltree::Document::parse(svg).map_err(|e| format!("figure SVG: {e}"))?;
    let mut out = String::with_capacity(svg.len());
    let mut copied = 0;
    for text in doc.descendants().filter(|n| n.has_tag_name("text")) {
        let range = text.range();
        out.push_str(&svg[copied..range.start]);
        copied = range.end;
        let inherited = |name: &str| text.ancestors().find_map(|n| n.attribute(name));
        let number = |name: &str, value: Option<&str>, default: f64| -> Result<f64, String> {
            value.map_or(Ok(default), |v| {
                v.trim_end_matches("px").parse().map_err(|_| format!("figure SVG: <text> {name}=\"{v}\" is not a number"))
            })
        };
        let anchor = match inherited("text-anchor") {
            Some("middle") => Anchor::Middle,
            Some("end") => Anchor::End,
            _ => Anchor::Start,
        };
        let size = number("font-size", inherited("font-size"), 16.0)?;
        let (x, y) = (number("x", text.attribute("x"), 0.0)?, number("y", text.attribute("y"), 0.0)?);
        let label: String = text.descendants().filter_map(|n| n.is_text().then(|| n.text()).flatten()).collect();
        let d = label_path(&label, x, y, size, anchor);
        let fill = inherited("fill").unwrap_or("black");
        let _ = write!(
            out,
            r#"<path d="{d}" fill="none" stroke="{fill}" stroke-width="{:.2}" stroke-linecap="round" stroke-linejoin="round"/>"#,
            size / 12.0
        );
    }
    out.push_str(&svg[copied..]);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_glyph_of_the_table_has_the_vertices_it_announces() {
        let lines: Vec<&str> = SIMPLEX.lines().collect();
        assert_eq!(lines.len(), 95, "printable ASCII, space to tilde");
        for (i, line) in lines.iter().enumerate() {
            let c = char::from_u32(FIRST + i as u32).unwrap();
            parse_glyph(line).unwrap_or_else(|e| panic!("{c:?}: {e}"));
        }
        assert!(parse_glyph("9MWRFRT RRYQZR[SZR").unwrap_err().contains("9 vertices"));
    }

    #[test]
    fn glyphs_decode_to_their_hand_read_strokes() {
        // '!' is "MW RF RT ␣R RY QZ R[ SZ RY": bearings −5 … 5, a bar from y −12 to 2, a dot.
        assert_eq!(
            glyph('!'),
            &Glyph { left: -5, right: 5, strokes: vec![vec![(0, -12), (0, 2)], vec![(0, 7), (-1, 8), (0, 9), (1, 8), (0, 7)]] }
        );
        assert_eq!(glyph(' ').strokes.len(), 0);
        assert_eq!(glyph('é'), glyph('?'));
        // Digits are 20 units wide ("H\"), the full stop 10 ("MW").
        assert_eq!(advance("0.25"), 20 + 10 + 20 + 20);
        assert_eq!(glyph('.').strokes, vec![vec![(0, 7), (-1, 8), (0, 9), (1, 8), (0, 7)]], "on the baseline");
    }

    #[test]
    fn a_label_lands_where_its_anchor_says() {
        // '1' is "H\ NJ PI SF S[": bearings −10 … 10, so at scale 1 (size 29) anchored at its middle
        // (x 100) it starts at 90, its stem is at 90 + (1 + 10) = 101 and its top-left at 96.
        let d = label_path("1", 100.0, 50.0, UNITS_PER_EM, Anchor::Middle);
        let points: Vec<(f64, f64)> = d
            .split(['M', 'L'])
            .filter(|s| !s.trim().is_empty())
            .map(|s| {
                let v: Vec<f64> = s.split_whitespace().map(|n| n.parse().unwrap()).collect();
                (v[0], v[1])
            })
            .collect();
        assert_eq!(points, vec![(96.0, 33.0), (98.0, 32.0), (101.0, 29.0), (101.0, 50.0)]);
        let end = label_path("1", 100.0, 50.0, UNITS_PER_EM, Anchor::End);
        assert!(end.starts_with("M86.00 33.00"), "{end}");
    }

    #[test]
    fn text_elements_become_paths_and_the_rest_is_copied() {
        let svg = r#"<svg xmlns="http://www.w3.org/2000/svg" width="60" height="40" font-size="29"><rect width="60" height="40" fill="white"/><text x="30" y="35" text-anchor="middle">1</text></svg>"#;
        let out = outline_text(svg).unwrap();
        assert!(!out.contains("<text"), "{out}");
        assert!(out.contains(r#"<rect width="60" height="40" fill="white"/>"#));
        assert!(out.contains(r#"<path d="M26.00 18.00 L28.00 17.00 L31.00 14.00 L31.00 35.00" fill="none" stroke="black""#), "{out}");
        let bad = r#"<svg xmlns="http://www.w3.org/2000/svg" font-size="big"><text>1</text></svg>"#;
        assert!(outline_text(bad).unwrap_err().contains(r#"font-size="big""#));
    }
}
