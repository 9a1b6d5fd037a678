//! Truncation: the time limit (paper: "a timeout after 400 exploration steps") or a
//! simulation failure (the episode cannot continue; info `sim_error`).

/// Why an episode was cut off.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Truncation {
    pub max_steps: usize,
}

impl Truncation {
    /// Truncated after `steps` control steps, with or without a simulation error.
    pub fn check(&self, steps: usize, sim_error: bool) -> bool {
        sim_error || steps >= self.max_steps
    }
}
