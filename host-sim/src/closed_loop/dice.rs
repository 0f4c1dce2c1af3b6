//! The link faults' chances ([`rcm_host::faults::Dice`]), from a seeded, portable
//! generator (ChaCha8): a run with faults is the same on every machine.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rcm_host::faults::Dice;

/// The chances of a scenario's link faults, from its seed.
#[derive(Debug, Clone)]
pub struct SeededDice(ChaCha8Rng);

impl SeededDice {
    /// From `seed`: another stream than the tracker's, from the same seed.
    #[must_use]
    pub fn new(seed: u64) -> Self {
        Self(ChaCha8Rng::seed_from_u64(seed ^ 0x6c69_6e6b))
    }
}

impl Dice for SeededDice {
    fn chance(&mut self, p: f64) -> bool {
        self.0.random_bool(p)
    }

    fn inner_index(&mut self, len: usize) -> usize {
        self.0.random_range(1..len - 1)
    }

    fn bit(&mut self) -> u8 {
        // Drawn as an `i32`, as the faults always were: the same stream as before.
        let bit: i32 = self.0.random_range(0..8);
        bit as u8
    }
}
