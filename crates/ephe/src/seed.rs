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
    /// The sampling seed of restarted run k of [`crate::restart`]: `[Restart, k]` from the
    /// base config's seed.
    Restart = 7,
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

/// The seed of one episode: candidate `id` of `generation`, attempt `attempt` (0 first; an
/// episode declared invalid is evaluated again with the next attempt's seed), under the
/// root `episode_seed`: `derive(episode_seed, [Episode, generation, id])` for attempt 0, with
/// `attempt` appended to the path after that. The library's loop, the CLI's `ask` and
/// `drive`, and the Python package all hand out these seeds.
pub fn episode(episode_seed: u64, generation: u64, id: usize, attempt: u32) -> u64 {
    let base = [Stream::Episode as u64, generation, id as u64];
    if attempt == 0 {
        derive(episode_seed, &base)
    } else {
        derive(
            episode_seed,
            &[base[0], base[1], base[2], u64::from(attempt)],
        )
    }
}

/// The generation index whose episode seeds evaluate the mean policy during a run
/// (`2^40`: no run reaches it, so evaluation episodes never share a training episode's
/// seed, and every evaluation of a run uses the same episodes).
pub const EVALUATION_GENERATION: u64 = 1 << 40;

/// The seed of evaluation episode `k` of the mean policy under the root `episode_seed`:
/// [`episode`]`(episode_seed, EVALUATION_GENERATION, k, 0)`, the same for every
/// evaluation of the run (the seeds `ephe.ray` used before the loop evaluated).
pub fn evaluation_episode(episode_seed: u64, k: usize) -> u64 {
    episode(episode_seed, EVALUATION_GENERATION, k, 0)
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

    /// SplitMix64's finaliser written out again from its published constants, so that the
    /// formula check below does not rely on `mix` itself.
    fn splitmix_finaliser(z: u64) -> u64 {
        let z = (z ^ (z >> 30)).wrapping_mul(0xbf58476d1ce4e5b9);
        let z = (z ^ (z >> 27)).wrapping_mul(0x94d049bb133111eb);
        z ^ (z >> 31)
    }

    /// The documented formula m(m(m(m(s) + a + G) + b + G) + c + G), as a loop over the path.
    fn derive_by_formula(seed: u64, path: &[u64]) -> u64 {
        let golden = 0x9e3779b97f4a7c15u64;
        let mut acc = splitmix_finaliser(seed);
        for &p in path {
            acc = splitmix_finaliser(acc.wrapping_add(p).wrapping_add(golden));
        }
        acc
    }

    // Golden values, measured once from this code and cross-checked against an independent
    // Python implementation of SplitMix64 and xoshiro256++. A change of any of them breaks
    // the reproducibility of every stored result (checkpoints, experiment outputs): update
    // them only with a deliberate change of the seeding, and say so in the changelog.
    const DERIVE_GOLDEN: [(u64, &[u64], u64); 5] = [
        (0, &[], 0),
        (42, &[1, 2, 3], 0x0f74_77a0_fa1d_9be3),
        (42, &[1, 3, 2], 0x7cc7_7023_ceb8_71e5),
        (7, &[1, 0, 0], 0x5f58_dbad_f3da_1461),
        (u64::MAX, &[2, 5, 9, 1], 0x3e3e_fc08_f7e7_80b6),
    ];

    /// The first three `next_u64` of `rng(seed, path)` (same provenance as above).
    const RNG_GOLDEN: [(u64, &[u64], [u64; 3]); 4] = [
        (
            7,
            &[Stream::Sample as u64, 0, 0],
            [
                0xde00_8614_c0f4_8fa6,
                0x552b_820f_b786_9625,
                0x17d9_9a94_d182_6f38,
            ],
        ),
        (
            7,
            &[Stream::Episode as u64, 0, 0],
            [
                0x73b9_3fe0_12c6_c196,
                0xee1e_6074_6ee1_2129,
                0xfd26_27d7_fea4_266e,
            ],
        ),
        (
            42,
            &[1, 2, 3],
            [
                0x8af7_ad0e_b5df_7c4f,
                0x0816_e50c_82fd_11b6,
                0xa745_3420_9094_3be5,
            ],
        ),
        (
            0,
            &[Stream::Run as u64, 0],
            [
                0xb36e_490f_b798_08df,
                0xd076_9992_bcf4_e837,
                0xe764_d03c_6d5d_f2ad,
            ],
        ),
    ];

    #[test]
    fn derive_matches_its_golden_bits() {
        for (seed, path, expected) in DERIVE_GOLDEN {
            assert_eq!(
                derive(seed, path),
                expected,
                "derive({seed}, {path:?}) = {:#018x}",
                derive(seed, path)
            );
        }
    }

    #[test]
    fn streams_match_their_golden_bits() {
        for (seed, path, expected) in RNG_GOLDEN {
            let mut r = rng(seed, path);
            let got = [r.next_u64(), r.next_u64(), r.next_u64()];
            assert_eq!(got, expected, "rng({seed}, {path:?}): {got:#018x?}");
        }
    }

    #[test]
    fn derive_follows_its_documented_formula() {
        let paths: [&[u64]; 6] = [
            &[],
            &[0],
            &[1, 2, 3],
            &[u64::MAX, 0, u64::MAX],
            &[2, 5, 9, 1],
            &[6, 123_456_789, 42, 7, 0],
        ];
        for seed in [0, 1, 7, 42, 0x0123_4567_89ab_cdef, u64::MAX] {
            for path in paths {
                assert_eq!(
                    derive(seed, path),
                    derive_by_formula(seed, path),
                    "{seed} {path:?}"
                );
            }
        }
        // Spelled out for a path of three, exactly as in the doc comment.
        let (m, g) = (splitmix_finaliser, 0x9e3779b97f4a7c15u64);
        let (s, a, b, c) = (42u64, 1u64, 2u64, 3u64);
        let by_hand = m(m(m(m(s).wrapping_add(a).wrapping_add(g))
            .wrapping_add(b)
            .wrapping_add(g))
        .wrapping_add(c)
        .wrapping_add(g));
        assert_eq!(derive(s, &[a, b, c]), by_hand);
    }

    #[test]
    fn nearby_paths_and_seeds_give_distinct_streams() {
        assert_ne!(derive(42, &[1, 2, 3]), derive(42, &[1, 3, 2]));
        assert_ne!(derive(42, &[1, 2]), derive(43, &[1, 2]));
        assert_ne!(derive(42, &[1, 2]), derive(42, &[1, 2, 0]));
        let mut a = rng(7, &[Stream::Sample as u64, 0, 0]);
        let mut c = rng(7, &[Stream::Episode as u64, 0, 0]);
        assert_ne!(a.next_u64(), c.next_u64());
    }
}
