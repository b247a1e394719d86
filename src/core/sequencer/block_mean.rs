//! Block means of a pair of values over a fixed time: the steady-state
//! test and the speed-ratio check judge these, not single samples.

#[derive(Debug, Clone, Copy, Default)]
pub(super) struct BlockMean {
    start_ns: u64,
    n: u64,
    a: f64,
    b: f64,
}

impl BlockMean {
    /// Adds a pair; returns the means when the block of `len_ns` is complete.
    pub(super) fn add(&mut self, t_ns: u64, a: f64, b: f64, len_ns: u64) -> Option<(f64, f64)> {
        if self.n == 0 {
            self.start_ns = t_ns;
        }
        self.n += 1;
        self.a += a;
        self.b += b;
        if t_ns.saturating_sub(self.start_ns) + 1 < len_ns {
            return None;
        }
        let n = self.n as f64;
        let m = (self.a / n, self.b / n);
        *self = BlockMean::default();
        Some(m)
    }
}
