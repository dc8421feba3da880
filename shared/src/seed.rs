//! Portable seed derivation.
//!
//! Every episode's randomness (perturbations, uneven ground, random starts) comes from a
//! seed derived from `(experiment seed, generation, genome id, episode index)` only, so a
//! genome gets the same episodes whichever worker runs them, whenever, and however often.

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

/// The seed of episode `episode` of one genome in one generation. Episode 0 is the
/// evaluation seed itself (a run with one episode per genome is the run it always was);
/// episode `k > 0` is `splitmix64(evaluation_seed ^ k)`.
pub fn episode_seed(experiment_seed: u64, generation: u64, genome_id: u64, episode: u32) -> u64 {
    let base = evaluation_seed(experiment_seed, generation, genome_id);
    if episode == 0 { base } else { splitmix64(base ^ u64::from(episode)) }
}

/// Seeds of held-out test episodes (`coordinator evaluate`, the report's generalisation
/// table): `splitmix64(TEST_SALT ^ i)`. Training seeds are splitmix outputs of other
/// inputs, so the test set is, for all practical purposes, episodes no run trained on; and
/// it is the same for every controller, so two controllers are compared on the same ground.
pub fn test_seed(index: u64) -> u64 {
    /// "heldout!" in ASCII.
    const TEST_SALT: u64 = 0x6865_6c64_6f75_7421;
    splitmix64(TEST_SALT ^ index)
}

/// Seeds of validation episodes, on which a results folder picks a randomised run's best
/// among its generations' bests (`[evaluation] validation_episodes`): per experiment seed,
/// and salted apart from both the training and the held-out test seeds, so the test set
/// stays unseen by selection too.
pub fn validation_seed(experiment_seed: u64, index: u64) -> u64 {
    /// "validate" in ASCII.
    const VALIDATION_SALT: u64 = 0x7661_6c69_6461_7465;
    splitmix64(splitmix64(VALIDATION_SALT ^ experiment_seed) ^ index)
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
    fn episode_zero_is_the_evaluation_seed_and_the_others_differ() {
        assert_eq!(episode_seed(1, 2, 3, 0), evaluation_seed(1, 2, 3));
        let seeds: std::collections::BTreeSet<u64> = (0..100).map(|k| episode_seed(1, 2, 3, k)).collect();
        assert_eq!(seeds.len(), 100);
        assert_ne!(episode_seed(1, 2, 3, 1), episode_seed(1, 2, 4, 1));
        assert_ne!(test_seed(0), test_seed(1));
        let validation: std::collections::BTreeSet<u64> = (0..100).map(|k| validation_seed(1, k)).collect();
        let test: std::collections::BTreeSet<u64> = (0..100).map(test_seed).collect();
        assert_eq!(validation.len(), 100);
        assert!(validation.is_disjoint(&test));
        assert_ne!(validation_seed(1, 0), validation_seed(2, 0));
    }

    #[test]
    fn splitmix_reference_value() {
        // First output of SplitMix64 seeded with 0 (Vigna's reference implementation).
        assert_eq!(splitmix64(0), 0xE220_A839_7B1D_CDAF);
    }
}
