//! Portable seed derivation.
//!
//! Every episode's randomness (perturbations, uneven ground, random starts) comes from a
//! seed derived from `(experiment seed, generation, genome id)` only, so a genome gets the
//! same episode whichever worker runs it, whenever, and however often.

/// One round of SplitMix64: a fast, well-mixed bijection on `u64`.
#[inline]
pub fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The evaluation seed of one genome in one generation of one experiment.
pub fn evaluation_seed(experiment_seed: u64, generation: u64, genome_id: u64) -> u64 {
    splitmix64(splitmix64(splitmix64(experiment_seed) ^ generation) ^ genome_id)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_differ_by_every_component() {
        let base = evaluation_seed(1, 2, 3);
        assert_eq!(base, evaluation_seed(1, 2, 3));
        assert_ne!(base, evaluation_seed(2, 2, 3));
        assert_ne!(base, evaluation_seed(1, 3, 3));
        assert_ne!(base, evaluation_seed(1, 2, 4));
        // Swapping generation and genome id must not collide.
        assert_ne!(evaluation_seed(1, 2, 3), evaluation_seed(1, 3, 2));
    }

    #[test]
    fn splitmix_reference_value() {
        // First output of SplitMix64 seeded with 0 (Vigna's reference implementation).
        assert_eq!(splitmix64(0), 0xE220_A839_7B1D_CDAF);
    }
}
