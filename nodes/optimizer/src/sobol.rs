//! Sobol sequence with Joe–Kuo direction numbers (new-joe-kuo-6.21201), optionally
//! scrambled by a random linear matrix scramble plus a digital shift (Matoušek), the
//! scrambling scipy uses. Points are addressed by index (Gray code), so a run can resume.

use crate::error::{OptError, Result};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

/// (s, a, m_1..m_s) for dimensions 2..=32, from Joe & Kuo (2008).
const JOE_KUO: [(u32, u32, &[u32]); 31] = [
    (1, 0, &[1]),
    (2, 1, &[1, 3]),
    (3, 1, &[1, 3, 1]),
    (3, 2, &[1, 1, 1]),
    (4, 1, &[1, 1, 3, 3]),
    (4, 4, &[1, 3, 5, 13]),
    (5, 2, &[1, 1, 5, 5, 17]),
    (5, 4, &[1, 1, 5, 5, 5]),
    (5, 7, &[1, 1, 7, 11, 19]),
    (5, 11, &[1, 1, 5, 1, 1]),
    (5, 13, &[1, 1, 1, 3, 11]),
    (5, 14, &[1, 3, 5, 5, 31]),
    (6, 1, &[1, 3, 3, 9, 7, 49]),
    (6, 13, &[1, 1, 1, 15, 21, 21]),
    (6, 16, &[1, 3, 1, 13, 27, 49]),
    (6, 19, &[1, 1, 1, 15, 7, 5]),
    (6, 22, &[1, 3, 1, 15, 13, 25]),
    (6, 25, &[1, 1, 5, 5, 19, 61]),
    (7, 1, &[1, 3, 7, 11, 23, 15, 103]),
    (7, 4, &[1, 3, 7, 13, 13, 15, 69]),
    (7, 7, &[1, 1, 3, 13, 7, 35, 63]),
    (7, 8, &[1, 3, 5, 9, 1, 25, 53]),
    (7, 14, &[1, 3, 1, 13, 9, 35, 107]),
    (7, 19, &[1, 3, 1, 5, 27, 61, 31]),
    (7, 21, &[1, 1, 5, 11, 19, 41, 61]),
    (7, 28, &[1, 3, 5, 3, 3, 13, 69]),
    (7, 31, &[1, 1, 7, 13, 1, 19, 1]),
    (7, 32, &[1, 3, 7, 5, 13, 19, 59]),
    (7, 37, &[1, 1, 3, 9, 25, 29, 41]),
    (7, 41, &[1, 3, 5, 13, 23, 1, 55]),
    (7, 42, &[1, 3, 7, 3, 13, 59, 17]),
];

const BITS: usize = 32;
pub const MAX_DIM: usize = JOE_KUO.len() + 1;

#[derive(Clone, Debug)]
pub struct Sobol {
    dim: usize,
    /// v[j][k]: direction number k of dimension j, bit 31 = first binary digit.
    v: Vec<[u32; BITS]>,
    shift: Vec<u32>,
    /// Scrambled points are centred in their 2^-32 cell, so none is exactly 0 (the
    /// inverse normal CDF needs the open interval).
    offset: f64,
}

impl Sobol {
    /// Plain (unscrambled) Sobol sequence; point 0 is the origin.
    pub fn new(dim: usize) -> Result<Self> {
        if dim == 0 || dim > MAX_DIM {
            return Err(OptError::SobolDimension { max: MAX_DIM, asked: dim });
        }
        let mut v = Vec::with_capacity(dim);
        let mut first = [0u32; BITS];
        for (k, e) in first.iter_mut().enumerate() {
            *e = 1u32 << (31 - k);
        }
        v.push(first);
        for &(s, a, m) in JOE_KUO.iter().take(dim - 1) {
            let s = s as usize;
            let mut d = [0u32; BITS];
            for k in 0..s {
                d[k] = m[k] << (31 - k);
            }
            for k in s..BITS {
                let mut x = d[k - s] ^ (d[k - s] >> s);
                for i in 1..s {
                    if (a >> (s - 1 - i)) & 1 == 1 {
                        x ^= d[k - i];
                    }
                }
                d[k] = x;
            }
            v.push(d);
        }
        Ok(Self { dim, v, shift: vec![0; dim], offset: 0.0 })
    }

    /// Scrambled Sobol: random lower-triangular binary matrix (unit diagonal) applied to
    /// the digits of every direction number, then a random digital shift. Keeps the
    /// (t, m, s)-net property, so stratification tests still hold exactly.
    pub fn scrambled(dim: usize, seed: u64) -> Result<Self> {
        let mut s = Self::new(dim)?;
        let mut rng = Pcg64::seed_from_u64(seed ^ 0x5eed_50b0_1000_0000);
        for j in 0..dim {
            // rows[i]: which input digits feed output digit i (digit 0 = bit 31).
            let rows: Vec<u32> = (0..BITS)
                .map(|i| {
                    let diag = 1u32 << (31 - i);
                    let above = if i == 0 { 0 } else { rng.random::<u32>() & (u32::MAX << (32 - i)) };
                    diag | above
                })
                .collect();
            for k in 0..BITS {
                let x = s.v[j][k];
                let mut y = 0u32;
                for (i, row) in rows.iter().enumerate() {
                    if (x & row).count_ones() & 1 == 1 {
                        y |= 1u32 << (31 - i);
                    }
                }
                s.v[j][k] = y;
            }
            s.shift[j] = rng.random::<u32>();
        }
        s.offset = 0.5;
        Ok(s)
    }

    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Point `index` (index < 2^32).
    pub fn point(&self, index: u64) -> Vec<f64> {
        let gray = (index ^ (index >> 1)) as u32;
        (0..self.dim)
            .map(|j| {
                let mut x = self.shift[j];
                let mut g = gray;
                let mut k = 0;
                while g != 0 {
                    if g & 1 == 1 {
                        x ^= self.v[j][k];
                    }
                    g >>= 1;
                    k += 1;
                }
                (x as f64 + self.offset) / 4_294_967_296.0
            })
            .collect()
    }

    pub fn points(&self, start: u64, count: usize) -> Vec<Vec<f64>> {
        (0..count as u64).map(|i| self.point(start + i)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_points_match_published_sequence() {
        // The classic 2-D Sobol points (e.g. Bratley & Fox; scipy scramble=False).
        let want = [[0.0, 0.0], [0.5, 0.5], [0.75, 0.25], [0.25, 0.75], [0.375, 0.375], [0.875, 0.875], [0.625, 0.125], [0.125, 0.625]];
        let s = Sobol::new(2).unwrap();
        for (i, w) in want.iter().enumerate() {
            assert_eq!(s.point(i as u64), w.to_vec(), "point {i}");
        }
        // Dimension 3 (s=2, a=1, m=1,3): third coordinates 0, .5, .25, .75, .625, .125, .875, .375.
        let s3 = Sobol::new(3).unwrap();
        let third: Vec<f64> = (0..8).map(|i| s3.point(i)[2]).collect();
        assert_eq!(third, vec![0.0, 0.5, 0.25, 0.75, 0.625, 0.125, 0.875, 0.375]);
    }

    /// Every 1-D projection of the first 2^m points has one point per 2^-m interval,
    /// scrambled or not, in every dimension.
    #[test]
    fn one_dimensional_stratification() {
        for s in [Sobol::new(MAX_DIM).unwrap(), Sobol::scrambled(MAX_DIM, 7).unwrap()] {
            let m = 10;
            let n = 1usize << m;
            for j in 0..MAX_DIM {
                let mut seen = vec![false; n];
                for i in 0..n {
                    let c = (s.point(i as u64)[j] * n as f64) as usize;
                    assert!(!seen[c], "dim {j}: cell {c} twice");
                    seen[c] = true;
                }
            }
        }
    }

    /// Dimensions 1 and 2 form a (0, m, 2)-net: every elementary box of area 2^-m holds
    /// exactly one of the first 2^m points.
    #[test]
    fn two_dimensional_net_property() {
        let s = Sobol::scrambled(2, 99).unwrap();
        let m = 8;
        let n = 1usize << m;
        let pts = s.points(0, n);
        for a in 0..=m {
            let (nx, ny) = (1usize << a, 1usize << (m - a));
            let mut count = vec![0u32; n];
            for p in &pts {
                let cx = (p[0] * nx as f64) as usize;
                let cy = (p[1] * ny as f64) as usize;
                count[cx * ny + cy] += 1;
            }
            assert!(count.iter().all(|&c| c == 1), "split {a}");
        }
    }

    #[test]
    fn too_many_dimensions_is_an_error() {
        assert!(matches!(Sobol::new(MAX_DIM + 1), Err(OptError::SobolDimension { .. })));
    }
}
