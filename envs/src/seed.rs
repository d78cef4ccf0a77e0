//! Seed derivation: every random process takes a seed, and independent
//! processes get independent streams derived from one master seed by name.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The generator used everywhere: ChaCha8 has a documented, version-stable
/// stream, so the same seed gives the same data on every machine.
pub type Rng = ChaCha8Rng;

/// SplitMix64 finaliser: a bijective mix with good avalanche.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A sub-seed for the process called `tag` under `seed`.
pub fn derive(seed: u64, tag: &str) -> u64 {
    // FNV-1a over the tag, then mixed with the seed.
    let h = tag.bytes().fold(0xcbf2_9ce4_8422_2325_u64, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01B3)
    });
    mix(seed ^ mix(h))
}

/// The `index`-th sub-seed of `seed` (episode `i`, trajectory `i`, ...).
pub fn nth(seed: u64, index: u64) -> u64 {
    mix(seed.wrapping_add(mix(index)))
}

/// Whether step `step` of the episode seeded `seed` repeats the previous
/// action (sticky actions with probability `p`; never the first step). A
/// pure function of its arguments, so replays and planners see the same draws.
pub fn sticky(seed: u64, step: u32, p: f64) -> bool {
    if step == 0 || p <= 0.0 {
        return false;
    }
    let draw = nth(seed, u64::from(step)) >> 11;
    (draw as f64) < p * (1u64 << 53) as f64
}

pub fn rng(seed: u64) -> Rng {
    Rng::seed_from_u64(seed)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derived_seeds_differ_by_tag_and_index() {
        assert_ne!(derive(1, "explore"), derive(1, "train"));
        assert_ne!(derive(1, "explore"), derive(2, "explore"));
        assert_ne!(nth(5, 0), nth(5, 1));
        assert_eq!(derive(7, "x"), derive(7, "x"));
    }
}
