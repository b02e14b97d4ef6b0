//! Causal moving mean over a fixed window, allocation-free after construction (used for the
//! TDE-error trigger and the lockstep summary alike).

/// Mean of the last `n` values pushed (fewer at the start).
#[derive(Clone, Debug)]
pub struct WindowedMean {
    buf: Vec<f64>,
    next: usize,
    filled: usize,
    sum: f64,
}

impl WindowedMean {
    pub fn new(n: usize) -> Self {
        WindowedMean {
            buf: vec![0.0; n.max(1)],
            next: 0,
            filled: 0,
            sum: 0.0,
        }
    }

    /// Adds a value and returns the mean of the window.
    pub fn push(&mut self, v: f64) -> f64 {
        self.sum += v - self.buf[self.next];
        self.buf[self.next] = v;
        self.next = (self.next + 1) % self.buf.len();
        self.filled = (self.filled + 1).min(self.buf.len());
        if self.next == 0 {
            // Re-sum once per window so rounding never accumulates.
            self.sum = self.buf.iter().sum();
        }
        self.sum / self.filled as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn windowed_mean_is_causal_and_exact() {
        let mut m = WindowedMean::new(3);
        assert_eq!(m.push(3.0), 3.0);
        assert_eq!(m.push(6.0), 4.5);
        assert_eq!(m.push(9.0), 6.0);
        assert_eq!(m.push(0.0), 5.0);
    }
}
