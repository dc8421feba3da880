//! Compatibility distance `c1*E/N + c2*D/N + c3*W`.
//!
//! One merge walk over the two innovation-sorted gene lists: O(genes). `E` counts genes
//! past the other genome's last innovation, `D` the other unmatched genes, `W` is the mean
//! absolute weight difference of matching genes (0 when nothing matches: the reference
//! divided by zero there), and `N` is the larger genome's gene count (at least 1) for both
//! `E` and `D` (the reference used two different `N`s); the paper's `N = 1` for small
//! genomes is `normalize_min_genes`.

use super::config::NeatConfig;
use neatwalk_shared::Genome;

/// The compatibility distance between two genomes.
pub fn distance(a: &Genome, b: &Genome, config: &NeatConfig) -> f64 {
    let (ga, gb) = (&a.connections, &b.connections);
    let (mut i, mut j) = (0, 0);
    let (mut disjoint, mut matching, mut weight_diff) = (0usize, 0usize, 0.0f64);
    while i < ga.len() && j < gb.len() {
        let (x, y) = (&ga[i], &gb[j]);
        match x.innovation.cmp(&y.innovation) {
            std::cmp::Ordering::Equal => {
                matching += 1;
                weight_diff += (x.weight - y.weight).abs();
                i += 1;
                j += 1;
            }
            std::cmp::Ordering::Less => {
                disjoint += 1;
                i += 1;
            }
            std::cmp::Ordering::Greater => {
                disjoint += 1;
                j += 1;
            }
        }
    }
    let excess = (ga.len() - i) + (gb.len() - j);
    let larger = ga.len().max(gb.len());
    let n = if larger < config.normalize_min_genes { 1.0 } else { larger.max(1) as f64 };
    let w = if matching > 0 { weight_diff / matching as f64 } else { 0.0 };
    config.excess_coefficient * excess as f64 / n
        + config.disjoint_coefficient * disjoint as f64 / n
        + config.weight_coefficient * w
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::neat::config::Preset;
    use neatwalk_shared::{Activation, ConnectionGene, NodeId};

    fn genome(genes: &[(u64, f64)]) -> Genome {
        let mut g = Genome::empty(4, 4, Activation::Sigmoid);
        for &(innovation, weight) in genes {
            let (a, b) = ((innovation % 4) as u32, 4 + (innovation / 4 % 4) as u32);
            g.insert_connection(ConnectionGene {
                innovation,
                input: NodeId(a),
                output: NodeId(b),
                weight,
                enabled: true,
            });
        }
        g
    }

    #[test]
    fn hand_computed() {
        let mut config = NeatConfig::preset(Preset::Canonical);
        config.excess_coefficient = 1.0;
        config.disjoint_coefficient = 2.0;
        config.weight_coefficient = 0.5;
        config.normalize_min_genes = 0;
        let a = genome(&[(0, 1.0), (1, 1.0), (3, 0.0), (7, 0.0), (8, 0.0)]);
        let b = genome(&[(0, 0.0), (1, 1.0), (2, 0.0), (3, 0.0)]);
        // matching 0, 1, 3 (|diff| 1, 0, 0 -> W = 1/3); disjoint: 2 (b); excess: 7, 8 (a).
        let d = distance(&a, &b, &config);
        let expected = 1.0 * 2.0 / 5.0 + 2.0 * 1.0 / 5.0 + 0.5 / 3.0;
        assert!((d - expected).abs() < 1e-12, "{d} vs {expected}");
        assert!((distance(&b, &a, &config) - d).abs() < 1e-15);
        // The paper's small-genome rule: N = 1 below 20 genes.
        config.normalize_min_genes = 20;
        let small = 1.0 * 2.0 + 2.0 * 1.0 + 0.5 / 3.0;
        assert!((distance(&a, &b, &config) - small).abs() < 1e-12);
    }

    #[test]
    fn nothing_matches_does_not_divide_by_zero() {
        let config = NeatConfig::preset(Preset::Reference);
        let a = genome(&[(0, 1.0)]);
        let b = genome(&[(1, 1.0)]);
        let d = distance(&a, &b, &config);
        assert!(d.is_finite());
        assert_eq!(distance(&genome(&[]), &genome(&[]), &config), 0.0);
    }
}
