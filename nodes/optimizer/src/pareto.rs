//! Pareto filtering, exact hypervolume, the box decomposition of the non-dominated region
//! and the knee (elbow) of a front. Everything here is in MAXIMISATION form.

use serde::{Deserialize, Serialize};

/// a dominates b: a ≥ b everywhere and a > b somewhere.
pub fn dominates(a: &[f64], b: &[f64]) -> bool {
    a.iter().zip(b).all(|(x, y)| x >= y) && a.iter().zip(b).any(|(x, y)| x > y)
}

/// Indices of the non-dominated points (the first of exact duplicates is kept).
pub fn pareto_indices(points: &[Vec<f64>]) -> Vec<usize> {
    (0..points.len())
        .filter(|&i| !points.iter().enumerate().any(|(j, q)| (dominates(q, &points[i])) || (j < i && q == &points[i])))
        .collect()
}

/// The non-dominated observations strictly better than the reference point in every
/// objective (those are the ones that contribute hypervolume).
pub fn front_above(points: &[Vec<f64>], reference: &[f64]) -> Vec<Vec<f64>> {
    let above: Vec<Vec<f64>> = points.iter().filter(|p| p.iter().zip(reference).all(|(a, r)| a > r)).cloned().collect();
    pareto_indices(&above).into_iter().map(|i| above[i].clone()).collect()
}

/// Exact hypervolume dominated by `points` above `reference`: a sweep in 2-D, slicing
/// along the last objective for 3-D and more (exact; fine for the front sizes of BO).
pub fn hypervolume(points: &[Vec<f64>], reference: &[f64]) -> f64 {
    let front = front_above(points, reference);
    hv_rec(front, reference)
}

fn hv_rec(mut pts: Vec<Vec<f64>>, r: &[f64]) -> f64 {
    let m = r.len();
    if pts.is_empty() {
        return 0.0;
    }
    if m == 1 {
        return pts.iter().map(|p| p[0]).fold(f64::NEG_INFINITY, f64::max) - r[0];
    }
    if m == 2 {
        // Sort by f1 descending; each point adds the stripe above the previous f2.
        pts.sort_by(|a, b| b[0].total_cmp(&a[0]).then(b[1].total_cmp(&a[1])));
        let mut hv = 0.0;
        let mut top = r[1];
        for p in &pts {
            if p[1] > top {
                hv += (p[0] - r[0]) * (p[1] - top);
                top = p[1];
            }
        }
        return hv;
    }
    // Slice along the last objective: between consecutive levels the cross-section is the
    // (m−1)-D hypervolume of the points at or above the upper level.
    pts.sort_by(|a, b| b[m - 1].total_cmp(&a[m - 1]));
    let mut hv = 0.0;
    for i in 0..pts.len() {
        let hi = pts[i][m - 1];
        let lo = if i + 1 < pts.len() { pts[i + 1][m - 1] } else { r[m - 1] };
        if hi > lo {
            let slice: Vec<Vec<f64>> = pts[..=i].iter().map(|p| p[..m - 1].to_vec()).collect();
            let slice = pareto_indices(&slice).into_iter().map(|k| slice[k].clone()).collect();
            hv += (hi - lo) * hv_rec(slice, &r[..m - 1]);
        }
    }
    hv
}

/// Disjoint boxes [lower, upper) covering the region above `reference` that `front` does
/// not dominate (upper may be +∞). Grid cells on the front's coordinates, merged along
/// the last objective: (n+1)^(m−1) boxes; for m = 2 these are the n+1 EHVI stripes.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BoxDecomposition {
    pub lower: Vec<Vec<f64>>,
    pub upper: Vec<Vec<f64>>,
}

impl BoxDecomposition {
    pub fn new(front: &[Vec<f64>], reference: &[f64]) -> Self {
        let m = reference.len();
        let front = front_above(front, reference);
        // Per objective: reference, sorted front coordinates, +∞.
        let grid: Vec<Vec<f64>> = (0..m)
            .map(|j| {
                let mut g: Vec<f64> = front.iter().map(|p| p[j]).collect();
                g.sort_by(f64::total_cmp);
                g.dedup();
                let mut v = vec![reference[j]];
                v.extend(g);
                v.push(f64::INFINITY);
                v
            })
            .collect();
        let (mut lower, mut upper) = (Vec::new(), Vec::new());
        let cells: Vec<usize> = (0..m - 1).map(|j| grid[j].len() - 1).collect();
        let total: usize = cells.iter().product();
        for flat in 0..total {
            let mut idx = vec![0usize; m - 1];
            let mut r = flat;
            for j in (0..m - 1).rev() {
                idx[j] = r % cells[j];
                r /= cells[j];
            }
            // Upper corner of the cell in the first m−1 objectives.
            let corner: Vec<f64> = (0..m - 1).map(|j| grid[j][idx[j] + 1]).collect();
            // Points dominating that corner dominate the cell up to their last coordinate.
            let top = front.iter().filter(|p| (0..m - 1).all(|j| p[j] >= corner[j])).map(|p| p[m - 1]).fold(reference[m - 1], f64::max);
            let mut lo: Vec<f64> = (0..m - 1).map(|j| grid[j][idx[j]]).collect();
            lo.push(top);
            let mut hi = corner;
            hi.push(f64::INFINITY);
            lower.push(lo);
            upper.push(hi);
        }
        Self { lower, upper }
    }

    /// Hypervolume improvement of one point y (exact).
    pub fn improvement(&self, y: &[f64]) -> f64 {
        self.lower
            .iter()
            .zip(&self.upper)
            .map(|(l, u)| {
                let mut v = 1.0;
                for j in 0..y.len() {
                    let s = y[j].min(u[j]) - l[j];
                    if s <= 0.0 {
                        return 0.0;
                    }
                    v *= s;
                }
                v
            })
            .sum()
    }

    /// Improvement and its gradient with respect to y.
    pub fn improvement_grad(&self, y: &[f64]) -> (f64, Vec<f64>) {
        let m = y.len();
        let mut g = vec![0.0; m];
        let mut total = 0.0;
        let mut side = vec![0.0; m];
        'boxes: for (l, u) in self.lower.iter().zip(&self.upper) {
            for j in 0..m {
                side[j] = y[j].min(u[j]) - l[j];
                if side[j] <= 0.0 {
                    continue 'boxes;
                }
            }
            total += side.iter().product::<f64>();
            for j in 0..m {
                if y[j] < u[j] {
                    g[j] += (0..m).filter(|&k| k != j).map(|k| side[k]).product::<f64>();
                }
            }
        }
        (total, g)
    }
}

/// The front as output: objective values and the inputs that produced them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ParetoFront {
    /// Indices into the observation list.
    pub indices: Vec<usize>,
    pub values: Vec<Vec<f64>>,
    pub inputs: Vec<Vec<f64>>,
    pub hypervolume: f64,
    /// Position (in `indices`) of the knee, if the front is non-empty.
    pub knee: Option<usize>,
}

impl ParetoFront {
    pub fn from_observations(inputs: &[Vec<f64>], values: &[Vec<f64>], reference: &[f64]) -> Self {
        let indices = pareto_indices(values);
        let vals: Vec<Vec<f64>> = indices.iter().map(|&i| values[i].clone()).collect();
        let knee = knee_index(&vals);
        Self {
            values: vals,
            inputs: indices.iter().map(|&i| inputs[i].clone()).collect(),
            hypervolume: hypervolume(values, reference),
            indices,
            knee,
        }
    }
}

/// Knee (elbow) of a front, the controller the paper picks: objectives normalised to
/// [0, 1] over the front; in 2-D the point farthest beyond the chord joining the two
/// extreme points; otherwise (or when the front has ≤ 2 points, or lies on the chord) the
/// point closest to the normalised utopia (1, …, 1).
pub fn knee_index(front: &[Vec<f64>]) -> Option<usize> {
    if front.is_empty() {
        return None;
    }
    let m = front[0].len();
    let lo: Vec<f64> = (0..m).map(|j| front.iter().map(|p| p[j]).fold(f64::INFINITY, f64::min)).collect();
    let hi: Vec<f64> = (0..m).map(|j| front.iter().map(|p| p[j]).fold(f64::NEG_INFINITY, f64::max)).collect();
    let norm = |p: &[f64]| -> Vec<f64> { (0..m).map(|j| if hi[j] > lo[j] { (p[j] - lo[j]) / (hi[j] - lo[j]) } else { 1.0 }).collect() };
    let z: Vec<Vec<f64>> = front.iter().map(|p| norm(p)).collect();
    if m == 2 && front.len() > 2 {
        // Extremes: best in f1, best in f2; chord from A = (1, a2) to B = (b1, 1).
        let ia = (0..z.len()).max_by(|&a, &b| z[a][0].total_cmp(&z[b][0]).then(z[a][1].total_cmp(&z[b][1]))).unwrap();
        let ib = (0..z.len()).max_by(|&a, &b| z[a][1].total_cmp(&z[b][1]).then(z[a][0].total_cmp(&z[b][0]))).unwrap();
        let (a, b) = (&z[ia], &z[ib]);
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let len = (dx * dx + dy * dy).sqrt();
        if len > 0.0 {
            // Signed distance, positive on the utopia side of the chord.
            let dist = |p: &[f64]| ((p[1] - a[1]) * dx - (p[0] - a[0]) * dy) / len;
            let s = if dist(&[1.0, 1.0]) >= 0.0 { 1.0 } else { -1.0 };
            let best = (0..z.len()).max_by(|&i, &j| (s * dist(&z[i])).total_cmp(&(s * dist(&z[j])))).unwrap();
            if s * dist(&z[best]) > 1e-12 {
                return Some(best);
            }
        }
    }
    (0..z.len()).min_by(|&i, &j| {
        let d = |p: &[f64]| p.iter().map(|v| (1.0 - v).powi(2)).sum::<f64>();
        d(&z[i]).total_cmp(&d(&z[j]))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_pcg::Pcg64;

    fn int_points(n: usize, m: usize, seed: u64) -> Vec<Vec<f64>> {
        let mut rng = Pcg64::seed_from_u64(seed);
        (0..n).map(|_| (0..m).map(|_| rng.random_range(0..=10) as f64).collect()).collect()
    }

    /// Brute force: count the unit cells of the integer grid that some point dominates.
    fn brute_hv(points: &[Vec<f64>], r: &[f64]) -> f64 {
        let m = r.len();
        let mut count = 0usize;
        let cells = 12usize.pow(m as u32);
        for flat in 0..cells {
            let mut c = vec![0.0; m];
            let mut f = flat;
            for j in 0..m {
                c[j] = r[j] + (f % 12) as f64 + 1.0; // upper corner of the cell
                f /= 12;
            }
            if points.iter().any(|p| p.iter().zip(&c).all(|(a, b)| a >= b)) {
                count += 1;
            }
        }
        count as f64
    }

    #[test]
    fn hypervolume_matches_brute_force_count() {
        for m in 2..=4 {
            for seed in 0..5 {
                let pts = int_points(12, m, seed * 10 + m as u64);
                let r = vec![-1.0; m];
                assert_eq!(hypervolume(&pts, &r), brute_hv(&pts, &r), "m={m} seed={seed}");
            }
        }
    }

    #[test]
    fn pareto_filter_matches_pairwise_check() {
        let pts = int_points(60, 3, 3);
        let idx = pareto_indices(&pts);
        for i in 0..pts.len() {
            let dominated = pts.iter().any(|q| q.iter().zip(&pts[i]).all(|(a, b)| a >= b) && q != &pts[i]);
            let dup_earlier = pts[..i].contains(&pts[i]);
            assert_eq!(idx.contains(&i), !dominated && !dup_earlier, "point {i}");
        }
    }

    #[test]
    fn box_improvement_matches_hypervolume_difference() {
        let mut rng = Pcg64::seed_from_u64(5);
        for m in 2..=3 {
            let pts: Vec<Vec<f64>> = (0..8).map(|_| (0..m).map(|_| rng.random::<f64>()).collect()).collect();
            let r = vec![0.1; m];
            let boxes = BoxDecomposition::new(&pts, &r);
            for _ in 0..50 {
                let y: Vec<f64> = (0..m).map(|_| rng.random::<f64>() * 1.2).collect();
                let mut with = pts.clone();
                with.push(y.clone());
                let want = hypervolume(&with, &r) - hypervolume(&pts, &r);
                assert!((boxes.improvement(&y) - want).abs() < 1e-12, "m={m}");
                let (v, g) = boxes.improvement_grad(&y);
                assert!((v - want).abs() < 1e-12);
                for j in 0..m {
                    let h = 1e-7;
                    let mut yp = y.clone();
                    yp[j] += h;
                    let mut ym = y.clone();
                    ym[j] -= h;
                    let fd = (boxes.improvement(&yp) - boxes.improvement(&ym)) / (2.0 * h);
                    assert!((fd - g[j]).abs() < 1e-6, "grad m={m}: {fd} vs {}", g[j]);
                }
            }
        }
    }

    #[test]
    fn knee_of_an_l_shaped_front_is_its_corner() {
        let front = vec![vec![1.0, 0.0], vec![0.95, 0.3], vec![0.9, 0.9], vec![0.3, 0.95], vec![0.0, 1.0]];
        assert_eq!(knee_index(&front), Some(2));
        // On a straight front the chord rule has no preference; utopia distance picks the middle.
        let line = vec![vec![1.0, 0.0], vec![0.5, 0.5], vec![0.0, 1.0]];
        assert_eq!(knee_index(&line), Some(1));
        assert_eq!(knee_index(&[]), None);
    }
}
