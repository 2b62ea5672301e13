use std::collections::VecDeque;

/// A measurement delay of `d` samples: at step k it returns the measurement of step k − d, and before
/// d samples have arrived it returns the first one (the plant was at rest there before the episode).
#[derive(Debug, Clone)]
pub struct DelayLine {
    delay: usize,
    queue: VecDeque<[f64; 2]>,
}

impl DelayLine {
    pub fn new(delay_steps: u32) -> Self {
        let delay = delay_steps as usize;
        Self { delay, queue: VecDeque::with_capacity(delay + 1) }
    }

    pub fn delay_steps(&self) -> u32 {
        self.delay as u32
    }

    /// Feeds the measurement of the current step; returns the one of step k − d.
    pub fn push(&mut self, measurement: [f64; 2]) -> [f64; 2] {
        if self.queue.is_empty() {
            // Pre-filling with the first measurement makes "before d samples" the same code path.
            self.queue.extend(std::iter::repeat_n(measurement, self.delay));
        }
        self.queue.push_back(measurement);
        self.queue.pop_front().expect("the queue holds d + 1 entries here")
    }

    /// Empties the line (new episode).
    pub fn reset(&mut self) {
        self.queue.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn returns_the_measurement_of_step_k_minus_d() {
        for d in [0u32, 1, 3, 17] {
            let mut line = DelayLine::new(d);
            for k in 0..60usize {
                let out = line.push([k as f64 + 10.0, -(k as f64)]);
                let source = k.saturating_sub(d as usize) as f64; // first sample while k < d
                assert_eq!(out, [source + 10.0, -source], "d={d} k={k}");
            }
        }
    }

    #[test]
    fn reset_starts_over_with_the_next_first_sample() {
        let mut line = DelayLine::new(2);
        for k in 0..5 {
            line.push([k as f64, 0.0]);
        }
        line.reset();
        assert_eq!(line.push([100.0, 1.0]), [100.0, 1.0]);
        assert_eq!(line.push([101.0, 1.0]), [100.0, 1.0]);
        assert_eq!(line.push([102.0, 1.0]), [100.0, 1.0]);
        assert_eq!(line.push([103.0, 1.0]), [101.0, 1.0]);
    }
}
