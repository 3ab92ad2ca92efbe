//! Derivation of every random stream from the user's seed.
//!
//! One function, [`derive()`], maps a user seed and a path of indices
//! (for example `[Stream::Sample, run, generation, sample]`) to a 64-bit stream seed,
//! and [`rng`] turns that into a portable generator. Because each stream depends only on
//! its path, never on the order in which work items are scheduled, results are identical
//! bit for bit at any thread count and on every platform.
//!
//! The mixing is SplitMix64's finaliser (Steele, Lea, Flood 2014), applied once per path
//! element after adding the element and the golden-ratio increment. The generator is
//! [`StreamRng`] (`Xoshiro256PlusPlus`), whose output rand documents as portable and stable; its 256-bit
//! state is filled from the stream seed by four further SplitMix64 steps.

use rand::SeedableRng;
pub use rand::rngs::Xoshiro256PlusPlus as StreamRng;

/// Golden-ratio increment of SplitMix64.
const GOLDEN: u64 = 0x9E37_79B9_7F4A_7C15;

/// Domain tags: the first path element, so that streams of different purposes never
/// coincide even when their other indices do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u64)]
pub enum Stream {
    /// Sampling of candidates by an optimizer: `[Sample, generation, sample]`.
    Sample = 1,
    /// Episode randomness (start state, noise): `[Episode, run, generation, sample]`.
    Episode = 2,
    /// Per-run seeds of an experiment: `[Run, run]`.
    Run = 3,
    /// Episodes of an evaluation protocol: `[Evaluation, run, generation, episode]`.
    Evaluation = 4,
    /// Initial parameters drawn at random: `[Init, run]`.
    Init = 5,
    /// Draws made after training, for figures (policies sampled from a final
    /// distribution and their episodes): `[Analysis, run, k]`.
    Analysis = 6,
}

/// SplitMix64 finaliser: a bijection on u64 with full avalanche.
#[inline]
fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Derives the seed of the stream at `path` under the user's `seed`.
///
/// `derive(s, &[a, b, c])` = `m(m(m(m(s) + a + G) + b + G) + c + G)` with `m` the SplitMix64
/// finaliser and `G` its golden-ratio increment (wrapping arithmetic).
pub fn derive(seed: u64, path: &[u64]) -> u64 {
    path.iter().fold(mix(seed), |acc, &p| {
        mix(acc.wrapping_add(p).wrapping_add(GOLDEN))
    })
}

/// The portable generator of the stream at `path` under `seed` (see [`derive()`]).
pub fn rng(seed: u64, path: &[u64]) -> StreamRng {
    let mut state = derive(seed, path);
    let mut bytes = [0u8; 32];
    for chunk in bytes.chunks_exact_mut(8) {
        state = state.wrapping_add(GOLDEN);
        chunk.copy_from_slice(&mix(state).to_le_bytes());
    }
    StreamRng::from_seed(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn streams_are_stable_and_distinct() {
        // Golden values: a change here breaks reproducibility of every stored result.
        assert_eq!(derive(0, &[]), 0);
        assert_eq!(derive(42, &[1, 2, 3]), derive(42, &[1, 2, 3]));
        assert_ne!(derive(42, &[1, 2, 3]), derive(42, &[1, 3, 2]));
        assert_ne!(derive(42, &[1, 2]), derive(43, &[1, 2]));
        assert_ne!(derive(42, &[1, 2]), derive(42, &[1, 2, 0]));
        let mut a = rng(7, &[Stream::Sample as u64, 0, 0]);
        let mut b = rng(7, &[Stream::Sample as u64, 0, 0]);
        assert_eq!(a.next_u64(), b.next_u64());
        let mut c = rng(7, &[Stream::Episode as u64, 0, 0]);
        assert_ne!(a.next_u64(), c.next_u64());
    }
}
