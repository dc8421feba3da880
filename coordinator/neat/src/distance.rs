//! Compatibility distance `c1*E/N + c2*D/N + c3*W`.
//!
//! One merge walk over the two innovation-sorted gene lists: O(genes). `E` counts genes
//! past the other genome's last innovation, `D` the other unmatched genes, `W` is the mean
//! absolute weight difference of matching genes (0 when nothing matches: the reference
//! divided by zero there), and `N` is the larger genome's gene count (at least 1) for both
//! `E` and `D` (the reference used two different `N`s); the paper's `N = 1` for small
//! genomes is `normalize_min_genes`.
//!
//! Speciation asks "within the threshold?" up to a million times a generation, so it asks
//! [`within`] about genomes packed in a [`GenePack`]: innovations and weights in flat
//! arrays (the representatives of a whole species scan stay in cache, where the genomes
//! themselves would not), and an answer that is always exactly `distance(a, b) <=
//! threshold`, computed faster.

use super::config::NeatConfig;
use neatwalk_shared::Genome;

/// The compatibility distance between two genomes: one running sum of the weight
/// differences in innovation order (the definition [`within`] answers for).
pub fn distance(a: &Genome, b: &Genome, config: &NeatConfig) -> f64 {
    let pack = GenePack::new([a, b], 0);
    exact_distance(pack.get(0), pack.get(1), config)
}

/// One packed genome.
#[derive(Debug, Clone, Copy)]
pub struct Packed<'a> {
    innovations: &'a [u64],
    weights: &'a [f64],
    identity: usize,
}

/// Whether `distance(a, b, config) <= threshold`, always with the same answer as the
/// definition, several times faster:
/// - the weight differences of the genes both hold in the same positions (most genes, in
///   one run) are summed in eight interleaved lanes (`lane_sums`), not one chain of
///   dependent additions; that rounds differently, by at most `n * EPSILON * sum` for `n`
///   terms (the classic bound, doubled here), and the distance is monotonic in the sum: if
///   the distance of the widened sum is within the threshold, or that of the narrowed sum
///   beyond it, the definition answers the same; only a pair that close to the threshold
///   (rare) is summed again by the definition;
/// - the partial sum is a lower bound of the distance (`c3 * sum / min(genes)`, every term
///   non-negative), so a pair already beyond the threshold (with a margin far above the
///   rounding) stops early.
pub fn within(a: Packed<'_>, b: Packed<'_>, config: &NeatConfig, threshold: f64) -> bool {
    let Some(genes) = counts(a, b, config, Some(threshold)) else { return false };
    let sum = genes.weight_sum;
    let slack = sum * (genes.matching as f64 + 4.0) * 2.0 * f64::EPSILON;
    if genes.distance(sum + slack, config) <= threshold {
        true
    } else if genes.distance((sum - slack).max(0.0), config) > threshold {
        false
    } else {
        exact_distance(a, b, config) <= threshold
    }
}

/// The definition's distance between packed genomes.
fn exact_distance(a: Packed<'_>, b: Packed<'_>, config: &NeatConfig) -> f64 {
    let genes = counts(a, b, config, None).expect("the definition never stops early");
    genes.distance(genes.weight_sum, config)
}

/// The genes of many genomes in flat arrays, for compatibility tests.
#[derive(Debug, Default)]
pub struct GenePack {
    /// Genome `g`'s genes are `starts[g]..starts[g + 1]` of `innovations` and `weights`.
    starts: Vec<usize>,
    innovations: Vec<u64>,
    weights: Vec<f64>,
    /// Per genome: how many leading genes have innovation equal to their position (the
    /// initial full connection, in every genome of a run); two genomes agree gene by gene
    /// on the shorter of their two stretches without comparing innovations.
    identity: Vec<usize>,
}

impl GenePack {
    /// Packs genomes in order; genome `k` of the iterator is index `k`.
    /// `extra`: room for that many more genomes of the same size, pushed later.
    pub fn new<'a>(genomes: impl IntoIterator<Item = &'a Genome> + Clone, extra: usize) -> GenePack {
        let (count, genes) = genomes.clone().into_iter().fold((0, 0), |(n, g), x| (n + 1, g + x.connections.len()));
        let genes = genes + genes / count.max(1) * extra;
        let mut pack = GenePack {
            starts: Vec::with_capacity(count + extra + 1),
            innovations: Vec::with_capacity(genes),
            weights: Vec::with_capacity(genes),
            identity: Vec::with_capacity(count + extra),
        };
        pack.starts.push(0);
        for g in genomes {
            pack.push(g);
        }
        pack
    }

    /// Adds a genome, as the next index.
    pub fn push(&mut self, genome: &Genome) {
        let mut identity = 0;
        for (k, c) in genome.connections.iter().enumerate() {
            if identity == k && c.innovation == k as u64 {
                identity += 1;
            }
            self.innovations.push(c.innovation);
            self.weights.push(c.weight);
        }
        self.starts.push(self.innovations.len());
        self.identity.push(identity);
    }

    /// Packed genome `g`.
    pub fn get(&self, g: usize) -> Packed<'_> {
        let range = self.starts[g]..self.starts[g + 1];
        Packed {
            innovations: &self.innovations[range.clone()],
            weights: &self.weights[range],
            identity: self.identity[g],
        }
    }

    /// Forgets every genome, keeping the memory.
    pub fn clear(&mut self) {
        self.starts.truncate(1);
        self.innovations.clear();
        self.weights.clear();
        self.identity.clear();
    }
}

/// One merge walk. `None` for `stop_beyond`: the definition's running sum in innovation
/// order. `Some(threshold)`: the lane sums, and `None` returned as soon as the partial sum
/// proves the distance beyond the threshold.
fn counts(a: Packed<'_>, b: Packed<'_>, config: &NeatConfig, stop_beyond: Option<f64>) -> Option<GeneCounts> {
    let ((ia, wa), (ib, wb)) = ((a.innovations, a.weights), (b.innovations, b.weights));
    let common = a.identity.min(b.identity);
    let mut sum = 0.0;
    let mut k = 0;
    if let Some(threshold) = stop_beyond {
        // matching <= the smaller gene count, so W >= sum / smaller. The margin (1e-9
        // relative) dwarfs the rounding of these sums (~1e-14).
        let smaller = ia.len().min(ib.len()) as f64;
        let give_up = threshold * (1.0 + 1e-9) / config.weight_coefficient * smaller;
        let (lanes, done) = lane_sums(&wa[..common], &wb[..common], give_up)?;
        sum = lanes;
        k = done;
    }
    for (x, y) in wa[k..common].iter().zip(&wb[k..common]) {
        sum += (x - y).abs();
    }
    let (mut i, mut j) = (common, common);
    let (mut disjoint, mut matching) = (0usize, common);
    while i < ia.len() && j < ib.len() {
        match ia[i].cmp(&ib[j]) {
            std::cmp::Ordering::Equal => {
                matching += 1;
                sum += (wa[i] - wb[j]).abs();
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
    Some(GeneCounts {
        excess: (ia.len() - i) + (ib.len() - j),
        disjoint,
        matching,
        larger: ia.len().max(ib.len()),
        weight_sum: sum,
    })
}

/// The sum of `|a[k] - b[k]|` over the longest multiple of 16 of the two slices, in eight
/// interleaved lanes (lane `l` takes `k = l mod 8`, the lanes added pairwise at the end):
/// no chain of dependent additions, and plain element-wise arithmetic, so every machine
/// and every vector width gives the same bits. `None` as soon as a partial sum passes
/// `give_up`; otherwise the sum and how many terms it holds.
fn lane_sums(a: &[f64], b: &[f64], give_up: f64) -> Option<(f64, usize)> {
    let n = a.len().min(b.len()) / 16 * 16;
    let (a, b) = (&a[..n], &b[..n]);
    let mut lane = [0.0f64; 8];
    let total =
        |lane: &[f64; 8]| ((lane[0] + lane[1]) + (lane[2] + lane[3])) + ((lane[4] + lane[5]) + (lane[6] + lane[7]));
    for (x, y) in a.chunks_exact(16).zip(b.chunks_exact(16)) {
        for l in 0..8 {
            lane[l] += (x[l] - y[l]).abs();
        }
        for l in 0..8 {
            lane[l] += (x[8 + l] - y[8 + l]).abs();
        }
        if total(&lane) > give_up {
            return None;
        }
    }
    Some((total(&lane), n))
}

/// The counts of one merge walk over two innovation-sorted gene lists, and the sum of the
/// absolute weight differences of matching genes.
struct GeneCounts {
    excess: usize,
    disjoint: usize,
    matching: usize,
    larger: usize,
    weight_sum: f64,
}

impl GeneCounts {
    /// `c1*E/N + c2*D/N + c3*W` with `W = weight_sum / matching`: non-decreasing in
    /// `weight_sum` (every operation rounds monotonically and `c3 >= 0`).
    fn distance(&self, weight_sum: f64, config: &NeatConfig) -> f64 {
        let n = if self.larger < config.normalize_min_genes { 1.0 } else { self.larger.max(1) as f64 };
        let w = if self.matching > 0 { weight_sum / self.matching as f64 } else { 0.0 };
        config.excess_coefficient * self.excess as f64 / n
            + config.disjoint_coefficient * self.disjoint as f64 / n
            + config.weight_coefficient * w
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Preset;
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
    fn within_answers_exactly_as_distance_even_at_the_threshold() {
        let packed_within = |a: &Genome, b: &Genome, config: &NeatConfig, t: f64| {
            let p = GenePack::new([a, b], 0);
            within(p.get(0), p.get(1), config, t)
        };
        let mut config = NeatConfig::preset(Preset::Canonical);
        config.normalize_min_genes = 0;
        let mut x = 7u64;
        let mut next = move || {
            x = neatwalk_shared::seed::splitmix64(x);
            (x >> 11) as f64 / (1u64 << 53) as f64
        };
        for case in 0..2000 {
            let mut genes = |n: u64| -> Vec<(u64, f64)> {
                // 90 genes every genome has (as in a run), then scattered ones.
                let mut genes = Vec::new();
                for i in 0..n {
                    if i < 90 || next() < 0.3 {
                        genes.push((i, 16.0 * next() - 8.0));
                    }
                }
                genes
            };
            let (a, b) = (genome(&genes(120)), genome(&genes(100 + case % 40)));
            let d = distance(&a, &b, &config);
            // Thresholds right at, one ulp either side of, and away from the distance.
            for t in [d, d.next_down(), d.next_up(), d * 0.5, d * 2.0, 0.0] {
                assert_eq!(packed_within(&a, &b, &config, t), d <= t, "case {case}: d {d}, threshold {t}");
            }
        }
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
