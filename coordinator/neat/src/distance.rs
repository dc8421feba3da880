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
//!
//! Most pairs a speciation tests are far apart, so [`GenePack::first_within`] first asks a
//! cheaper question. A pack may also hold the leading weights of each genome (the stretch
//! every genome of a run shares, [`Coding`]) as one byte each: the weight clamped to the
//! pack's range, in 255 steps. The sum of absolute byte differences, less one step per
//! byte, is a lower bound of those weights' absolute differences: a pair whose bound
//! already passes the threshold is refused after a few vector instructions (the loop
//! compiles to `psadbw` on x86-64), without reading its genes. The bound is integer
//! arithmetic, so every machine refuses the same pairs, and it only refuses pairs the
//! definition refuses: no answer depends on it.
//!
//! Small genomes (XOR's, the pole tasks') have no coded stretch; there most pairs differ
//! in structure, and a pack keeps each genome's innovations as a 64-bit mask (bit `i mod
//! 64`). A bit set in one mask and not the other is an innovation of one genome the other
//! lacks, distinct bits distinct innovations, so the popcount of the masks' XOR is at most
//! `E + D`, and `min(c1, c2) * popcount / N` a lower bound of the distance: a pair it puts
//! past the threshold is refused without the merge walk (on XOR, 9 of 10 refusals).

use super::config::NeatConfig;
use neatwalk_shared::Genome;

/// The compatibility distance between two genomes: one running sum of the weight
/// differences in innovation order (the definition [`within`] answers for).
pub fn distance(a: &Genome, b: &Genome, config: &NeatConfig) -> f64 {
    let pack = GenePack::new([a, b], 0, Coding::NONE);
    exact_distance(pack.get(0), pack.get(1), config)
}

/// One packed genome.
#[derive(Debug, Clone, Copy)]
pub struct Packed<'a> {
    innovations: &'a [u64],
    weights: &'a [f64],
    /// The byte codes of the pack's coded stretch, if this genome has them.
    codes: Option<&'a [u8]>,
    identity: usize,
    /// The genome's [`innovation_mask`] (0 in a coded pack).
    mask: u64,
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
///   rounding) stops early;
/// - a pair whose common stretch is too short for the lanes (XOR's and the pole tasks'
///   genomes) is summed in the definition's order, and answered without a margin.
pub fn within(a: Packed<'_>, b: Packed<'_>, config: &NeatConfig, threshold: f64) -> bool {
    let Some(genes) = counts(a, b, config, Some(threshold)) else { return false };
    let sum = genes.weight_sum;
    if genes.in_order {
        return genes.distance(sum, config) <= threshold;
    }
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

/// Which leading weights a [`GenePack`] also holds as bytes, and their range. Only packs
/// with the same coding are compared; any coding gives the same answers, a tighter one
/// answers sooner.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Coding {
    /// How many leading genes are coded (a multiple of 16; 0: none). A genome whose
    /// identity stretch is shorter is not coded and always takes the exact path.
    prefix: usize,
    /// `2 * range / 255`: one byte step in weight units (weights beyond the range are
    /// clamped, which never widens a difference, so the bound stays a bound).
    step: f64,
}

impl Coding {
    /// No codes: every pair takes the exact path.
    pub const NONE: Coding = Coding { prefix: 0, step: 1.0 };

    /// A coding fitted to these genomes: the median genome's identity stretch (rounded
    /// down to 16) and the largest weight magnitude.
    pub fn fit<'a>(genomes: impl IntoIterator<Item = &'a Genome> + Clone) -> Coding {
        let mut stretches: Vec<usize> = genomes.clone().into_iter().map(identity_stretch).collect();
        if stretches.is_empty() {
            return Coding::NONE;
        }
        let middle = stretches.len() / 2;
        let prefix = *stretches.select_nth_unstable(middle).1 / 16 * 16;
        if prefix == 0 {
            // Nothing is coded, so no range is needed (small genomes: XOR's, the poles').
            return Coding::NONE;
        }
        let range = genomes.into_iter().flat_map(|g| &g.connections).map(|c| c.weight.abs()).fold(0.0f64, f64::max);
        let range = if range > 0.0 && range.is_finite() { range } else { 1.0 };
        Coding { prefix, step: 2.0 * range / 255.0 }
    }
}

/// How many leading genes have innovation equal to their position.
fn identity_stretch(genome: &Genome) -> usize {
    genome.connections.iter().enumerate().take_while(|(k, c)| c.innovation == *k as u64).count()
}

/// The genes of many genomes in flat arrays, for compatibility tests.
#[derive(Debug)]
pub struct GenePack {
    /// Genome `g`'s genes are `starts[g]..starts[g + 1]` of `innovations` and `weights`.
    starts: Vec<usize>,
    innovations: Vec<u64>,
    weights: Vec<f64>,
    /// Per genome: how many leading genes have innovation equal to their position (the
    /// initial full connection, in every genome of a run); two genomes agree gene by gene
    /// on the shorter of their two stretches without comparing innovations.
    identity: Vec<usize>,
    coding: Coding,
    /// `coding.prefix` bytes per genome (zeros for a genome not coded).
    codes: Vec<u8>,
    /// Whether genome `g` is coded.
    coded: Vec<bool>,
    /// Per genome: its [`innovation_mask`] (0 in a coded pack).
    masks: Vec<u64>,
}

impl GenePack {
    /// Packs genomes in order; genome `k` of the iterator is index `k`.
    /// `extra`: room for that many more genomes of the same size, pushed later.
    pub fn new<'a>(genomes: impl IntoIterator<Item = &'a Genome> + Clone, extra: usize, coding: Coding) -> GenePack {
        let (count, genes) = genomes.clone().into_iter().fold((0, 0), |(n, g), x| (n + 1, g + x.connections.len()));
        let genes = genes + genes / count.max(1) * extra;
        let mut pack = GenePack {
            starts: Vec::with_capacity(count + extra + 1),
            innovations: Vec::with_capacity(genes),
            weights: Vec::with_capacity(genes),
            identity: Vec::with_capacity(count + extra),
            coding,
            codes: Vec::with_capacity((count + extra) * coding.prefix),
            coded: Vec::with_capacity(count + extra),
            masks: Vec::with_capacity(count + extra),
        };
        pack.starts.push(0);
        for g in genomes {
            pack.push(g);
        }
        pack
    }

    /// Adds a genome, as the next index.
    pub fn push(&mut self, genome: &Genome) {
        let identity = identity_stretch(genome);
        self.innovations.extend(genome.connections.iter().map(|c| c.innovation));
        self.weights.extend(genome.connections.iter().map(|c| c.weight));
        self.starts.push(self.innovations.len());
        self.identity.push(identity);
        let Coding { prefix, step } = self.coding;
        // A coded pack's genomes are long enough to saturate a mask: 0 refuses nothing,
        // and costs nothing to build.
        self.masks.push(if prefix == 0 { innovation_mask(genome) } else { 0 });
        let coded = identity >= prefix;
        self.coded.push(coded);
        let (range, per_step) = (step * 255.0 / 2.0, 1.0 / step);
        let code = |c: &neatwalk_shared::ConnectionGene| {
            // x >= 0 (NaN: 0 by the saturating cast), so this rounds to nearest; the
            // multiplication's rounding is far below the bound's one spare step.
            ((c.weight.clamp(-range, range) + range) * per_step + 0.5) as u8
        };
        match coded {
            true => self.codes.extend(genome.connections[..prefix].iter().map(code)),
            false => self.codes.extend(std::iter::repeat_n(0, prefix)),
        }
    }

    /// How many genomes the pack holds.
    pub fn len(&self) -> usize {
        self.identity.len()
    }

    /// Whether the pack holds no genome.
    pub fn is_empty(&self) -> bool {
        self.identity.is_empty()
    }

    /// The first genome `k` of this pack, in order, for which `within(me, k)` and
    /// `also(k)` hold. `me` comes from a pack with the same coding.
    pub fn first_within(
        &self,
        me: Packed<'_>,
        config: &NeatConfig,
        threshold: f64,
        mut also: impl FnMut(usize) -> bool,
    ) -> Option<usize> {
        let Coding { prefix, step } = self.coding;
        // A pair is beyond the threshold if the floor of its weight differences' sum
        // passes the budget of `within`'s early stop (the sum that alone puts the
        // distance past the threshold); counted here in steps.
        let budget_per_gene = threshold * (1.0 + 1e-9) / config.weight_coefficient / step;
        let Some(mine) = me.codes.filter(|_| prefix > 0) else {
            // Innovation masks saturate past 64 genes, where the codes take over (a coded
            // pack's masks are 0).
            let floor = StructureFloor::new(me, config, threshold);
            let mut from = 0;
            while let Some(k) = floor.first_unrefused(&self.masks, &self.starts, from) {
                if within(me, self.get(k), config, threshold) && also(k) {
                    return Some(k);
                }
                from = k + 1;
            }
            return None;
        };
        let genes = self.starts.windows(2).map(|w| w[1] - w[0]);
        let candidates = self.codes.chunks_exact(prefix).zip(&self.coded).zip(genes).enumerate();
        for (k, ((theirs, &coded), genes)) in candidates {
            let smaller = me.innovations.len().min(genes) as f64;
            if coded && weight_sum_floor(mine, theirs, 1.0) > budget_per_gene * smaller {
                continue;
            }
            if within(me, self.get(k), config, threshold) && also(k) {
                return Some(k);
            }
        }
        None
    }

    /// Packed genome `g`.
    pub fn get(&self, g: usize) -> Packed<'_> {
        let range = self.starts[g]..self.starts[g + 1];
        Packed {
            innovations: &self.innovations[range.clone()],
            weights: &self.weights[range],
            codes: self.coded[g].then(|| &self.codes[g * self.coding.prefix..(g + 1) * self.coding.prefix]),
            identity: self.identity[g],
            mask: self.masks[g],
        }
    }

    /// Forgets every genome, keeping the memory.
    pub fn clear(&mut self) {
        self.starts.truncate(1);
        self.innovations.clear();
        self.weights.clear();
        self.identity.clear();
        self.codes.clear();
        self.coded.clear();
        self.masks.clear();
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
        in_order: k == 0,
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

/// Refuses pairs whose innovation masks alone put them past a threshold (the module's
/// doc): set up once for one genome and threshold, then one XOR, one popcount and one
/// comparison a pair.
struct StructureFloor {
    mask: u64,
    genes: usize,
    /// `min(c1, c2)`; 0 refuses nothing.
    coefficient: f64,
    /// The threshold with the same relative margin as the other bounds, far above the
    /// rounding of the definition's few operations.
    limit: f64,
    normalize_min_genes: usize,
    /// The fewest differing bits that refuse a pair of genomes shorter than
    /// `normalize_min_genes` (`N = 1`), 65 for none: that comparison, `coefficient * d >
    /// limit`, done once for every `d` (it only grows with `d`), so that the scan of small
    /// genomes (XOR's) compares integers.
    unnormalised_refusal: u32,
}

impl StructureFloor {
    fn new(me: Packed<'_>, config: &NeatConfig, threshold: f64) -> StructureFloor {
        let coefficient = config.excess_coefficient.min(config.disjoint_coefficient);
        let limit = threshold * (1.0 + 1e-9);
        StructureFloor {
            mask: me.mask,
            genes: me.innovations.len(),
            coefficient,
            limit,
            normalize_min_genes: config.normalize_min_genes,
            unnormalised_refusal: fewest_refusing(coefficient, limit),
        }
    }

    /// Whether the genome with this mask and gene count is surely beyond the threshold.
    #[inline(always)]
    fn refuses(&self, mask: u64, genes: usize) -> bool {
        let differ = (self.mask ^ mask).count_ones();
        let larger = self.genes.max(genes);
        if larger < self.normalize_min_genes {
            return differ >= self.unnormalised_refusal;
        }
        self.coefficient * f64::from(differ) > self.limit * larger.max(1) as f64
    }

    /// The first genome `k >= from` of a pack (its `masks` and `starts`) that this floor
    /// does not refuse. Most of a small-genome scan is this loop, so it runs with the
    /// popcount instruction where the processor has it (x86-64's baseline lacks it, and
    /// the portable count takes a dozen instructions); the counts, so the answers, are
    /// the same either way.
    fn first_unrefused(&self, masks: &[u64], starts: &[usize], from: usize) -> Option<usize> {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("popcnt") {
            // SAFETY: the processor has the feature, checked just above.
            return unsafe { self.first_unrefused_popcnt(masks, starts, from) };
        }
        self.scan(masks, starts, from)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "popcnt")]
    fn first_unrefused_popcnt(&self, masks: &[u64], starts: &[usize], from: usize) -> Option<usize> {
        self.scan(masks, starts, from)
    }

    #[inline(always)]
    fn scan(&self, masks: &[u64], starts: &[usize], from: usize) -> Option<usize> {
        let genes = starts[from..].windows(2).map(|w| w[1] - w[0]);
        masks[from..].iter().zip(genes).position(|(&mask, genes)| !self.refuses(mask, genes)).map(|k| k + from)
    }
}

/// The smallest `d` in `0..=64` with `coefficient * d > limit` (65 if none): from the
/// quotient's guess, corrected by the comparison itself, so the rounding is the one the
/// comparison would see.
fn fewest_refusing(coefficient: f64, limit: f64) -> u32 {
    if coefficient.is_nan() || coefficient <= 0.0 {
        return 65;
    }
    let refuses = |d: u32| coefficient * f64::from(d) > limit;
    let mut d = (limit / coefficient).clamp(0.0, 65.0) as u32;
    while d > 0 && refuses(d - 1) {
        d -= 1;
    }
    while d <= 64 && !refuses(d) {
        d += 1;
    }
    d
}

/// The mask of a genome's innovations: bit `i mod 64` for each innovation `i`.
fn innovation_mask(genome: &Genome) -> u64 {
    genome.connections.iter().fold(0, |mask, c| mask | 1 << (c.innovation % 64))
}

/// A lower bound of `sum |wa - wb|` over the coded genes, from their codes (`step`: the
/// coding's). Each code is within half a step (and a rounding far below the spare step)
/// of its clamped weight, and clamping never widens a difference: so the real sum is at
/// least `step * (bytes - genes - 1)`.
#[inline]
fn weight_sum_floor(a: &[u8], b: &[u8], step: f64) -> f64 {
    (f64::from(byte_distance(a, b)) - (a.len() + 1) as f64) * step
}

/// `sum |a[k] - b[k]|` over two byte strings of one length, a multiple of 16: exact (at
/// most 255 per byte), and one `psadbw` per 16 bytes on x86-64.
#[inline]
fn byte_distance(a: &[u8], b: &[u8]) -> u32 {
    let mut total = 0;
    for (x, y) in a.as_chunks::<16>().0.iter().zip(b.as_chunks::<16>().0) {
        let mut block = 0;
        for k in 0..16 {
            block += u32::from(x[k].abs_diff(y[k]));
        }
        total += block;
    }
    total
}

/// The counts of one merge walk over two innovation-sorted gene lists, and the sum of the
/// absolute weight differences of matching genes.
struct GeneCounts {
    excess: usize,
    disjoint: usize,
    matching: usize,
    larger: usize,
    weight_sum: f64,
    /// Whether `weight_sum` is the definition's running sum (no lanes were used: fewer
    /// than 16 genes in the common stretch), so its distance needs no rounding margin.
    in_order: bool,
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
            let p = GenePack::new([a, b], 0, Coding::NONE);
            within(p.get(0), p.get(1), config, t)
        };
        let mut config = NeatConfig::preset(Preset::Canonical);
        config.normalize_min_genes = 0;
        let mut x = 7u64;
        let mut next = move || {
            x = neatwalk_shared::seed::splitmix64(x);
            (x >> 11) as f64 / (1u64 << 53) as f64
        };
        for case in 0..3000 {
            // 90 genes every genome has (as in a biped run), or 3 (as in XOR), then
            // scattered ones.
            let (shared, extra) = if case % 3 == 2 { (3, 0) } else { (90, 100) };
            let mut genes = |n: u64| -> Vec<(u64, f64)> {
                let mut genes = Vec::new();
                for i in 0..n {
                    if i < shared || next() < 0.3 {
                        genes.push((i, 16.0 * next() - 8.0));
                    }
                }
                genes
            };
            let (a, b) = (genome(&genes(extra + 20)), genome(&genes(extra + case % 40)));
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

    /// Genomes as a run makes them: `shared` genes every genome holds (the identity
    /// stretch; one in `broken` misses gene 5, so it is not coded), later ones with
    /// probability `scattered`, weights up to +-`spread`.
    fn population(count: usize, shared: u64, spread: f64, broken: usize, scattered: f64, seed: u64) -> Vec<Genome> {
        let mut x = seed;
        let mut next = move || {
            x = neatwalk_shared::seed::splitmix64(x);
            (x >> 11) as f64 / (1u64 << 53) as f64
        };
        // Lineages: genomes near one of a few centres, so some pairs are close.
        let centres: Vec<Vec<f64>> =
            (0..8).map(|_| (0..shared + 40).map(|_| spread * (2.0 * next() - 1.0)).collect()).collect();
        (0..count)
            .map(|n| {
                let centre = &centres[n % centres.len()];
                let mut genes = Vec::new();
                for i in 0..shared + 40 {
                    let missing = broken > 0 && n % broken == 0 && i == 5;
                    if (i < shared && !missing) || (i >= shared && next() < scattered) {
                        genes.push((i, centre[i as usize] + 0.6 * spread * (2.0 * next() - 1.0)));
                    }
                }
                genome(&genes)
            })
            .collect()
    }

    /// The distances of every probe-representative pair at these quantiles: thresholds
    /// from "almost nothing matches" to "most pairs match".
    fn thresholds_at(probes: &[Genome], reps: &[Genome], config: &NeatConfig, quantiles: &[f64]) -> Vec<f64> {
        let mut distances: Vec<f64> =
            probes.iter().flat_map(|p| reps.iter().map(move |r| distance(p, r, config))).collect();
        distances.sort_by(f64::total_cmp);
        quantiles.iter().map(|q| distances[(q * (distances.len() - 1) as f64) as usize]).collect()
    }

    #[test]
    fn the_byte_bound_never_exceeds_the_weight_differences() {
        let wide = population(200, 96, 12.0, 0, 0.3, 3);
        // Fitted to these genomes, and to narrow ones (so most weights lie beyond its range).
        for (coding, fitted) in [(Coding::fit(&wide), true), (Coding::fit(&population(10, 96, 2.0, 0, 0.3, 4)), false)]
        {
            assert_eq!(coding.prefix, 96);
            let pack = GenePack::new(&wide, 0, coding);
            let mut close = 0usize;
            for a in 0..wide.len() {
                for b in 0..wide.len() {
                    let (pa, pb) = (pack.get(a), pack.get(b));
                    let exact: f64 = pa.weights[..96].iter().zip(&pb.weights[..96]).map(|(x, y)| (x - y).abs()).sum();
                    let bound = weight_sum_floor(pa.codes.unwrap(), pb.codes.unwrap(), coding.step);
                    assert!(bound <= exact, "pair {a} {b}: bound {bound} above the sum {exact}");
                    close += usize::from(bound > 0.9 * exact);
                }
            }
            if fitted {
                assert!(close > wide.len() * (wide.len() - 1) / 2, "the bound is close for few pairs ({close})");
            }
        }
        // The worst case: each pair of weights a hair apart, on either side of a code's
        // rounding edge (gene 96, past the coded 96, fixes the range at 8).
        let step = 16.0 / 255.0;
        let edge = |k: u64, side: f64| if k == 96 { 8.0 } else { -8.0 + (k as f64 + 0.5) * step + side * 1e-9 };
        let a = genome(&(0..97).map(|k| (k, edge(k, 1.0))).collect::<Vec<_>>());
        let b = genome(&(0..97).map(|k| (k, edge(k, -1.0))).collect::<Vec<_>>());
        let coding = Coding::fit([&a, &b]);
        assert_eq!((coding.prefix, coding.step), (96, step));
        let pack = GenePack::new([&a, &b], 0, coding);
        let (ca, cb) = (pack.get(0).codes.unwrap(), pack.get(1).codes.unwrap());
        assert_eq!(byte_distance(ca, cb), 96, "every code one apart");
        assert!(weight_sum_floor(ca, cb, coding.step) <= 96.0 * 2e-9);
    }

    #[test]
    fn first_within_finds_the_first_genome_the_definition_accepts() {
        let mut config = NeatConfig::preset(Preset::Canonical);
        config.normalize_min_genes = 0;
        let config = &config;
        let (mut refused, mut pairs) = (0usize, 0usize);
        // Without scattered genes the weight term alone decides, and the bound is tested
        // right at the threshold.
        for (seed, broken, scattered) in [(1, 0, 0.3), (2, 7, 0.3), (3, 2, 0.3), (4, 0, 0.0), (5, 9, 0.0)] {
            let genomes = population(240, 96, 8.0, broken, scattered, seed);
            let (reps, probes) = genomes.split_at(120);
            let coding = Coding::fit(&genomes);
            let pack = GenePack::new(reps, 0, coding);
            let mut probe = GenePack::new(std::iter::empty(), 1, coding);
            for threshold in thresholds_at(probes, reps, config, &[0.0, 0.002, 0.01, 0.03, 0.1, 0.3, 0.6]) {
                for (n, p) in probes.iter().enumerate() {
                    probe.clear();
                    probe.push(p);
                    let me = probe.get(0);
                    let naive = (0..reps.len()).find(|&k| distance(p, &reps[k], config) <= threshold);
                    assert_eq!(pack.first_within(me, config, threshold, |_| true), naive, "seed {seed} probe {n}");
                    // Also with a condition that refuses every even genome.
                    let odd = (0..reps.len()).find(|&k| k % 2 == 1 && distance(p, &reps[k], config) <= threshold);
                    assert_eq!(pack.first_within(me, config, threshold, |k| k % 2 == 1), odd);
                    for k in 0..naive.unwrap_or(reps.len()) {
                        let (a, b) = (me.codes, pack.get(k).codes);
                        if let (Some(a), Some(b)) = (a, b) {
                            pairs += 1;
                            let budget = threshold / config.weight_coefficient / coding.step * 96.0;
                            refused += usize::from(weight_sum_floor(a, b, 1.0) > budget);
                        }
                    }
                }
            }
        }
        assert!(refused > pairs / 3, "the byte bound refuses only {refused} of {pairs} pairs");
    }

    #[test]
    fn the_fewest_refusing_bits_are_the_comparisons_answer() {
        let brute = |c: f64, l: f64| (0..=64).find(|&d| c * f64::from(d) > l).unwrap_or(65);
        let mut cases = vec![(1.0, 3.0), (1.0, 0.0), (0.0, 1.0), (1.5, 1e9), (0.1, 0.3), (3.0, 0.9), (1.0, 64.0)];
        let mut z = 7u64;
        for _ in 0..10_000 {
            z = neatwalk_shared::seed::splitmix64(z);
            let c = [0.1, 0.3, 1.0, 1.5, 2.0 / 3.0][z as usize % 5];
            // Limits on and next to the multiples of c, where the rounding decides.
            let l = c * ((z >> 8) % 70) as f64 * (1.0 + 1e-9);
            cases.extend([(c, l), (c, l.next_up()), (c, l.next_down().max(0.0))]);
        }
        for (c, l) in cases {
            assert_eq!(fewest_refusing(c, l), brute(c, l), "coefficient {c}, limit {l}");
        }
    }

    #[test]
    fn small_genomes_refused_by_their_masks_are_beyond_the_threshold() {
        // XOR-sized genomes: 3 genes all share, a few of 40 more (innovations past 64 too,
        // so residues collide), no coded stretch; the canonical preset's N = 1 below 20
        // genes and also N = the larger count.
        let (mut refused, mut pairs) = (0usize, 0usize);
        for (seed, scattered, normalize) in [(1, 0.15, 20), (2, 0.05, 20), (3, 0.3, 0), (4, 0.1, 0)] {
            let mut config = NeatConfig::preset(Preset::Canonical);
            config.normalize_min_genes = normalize;
            let config = &config;
            let mut genomes = population(240, 3, 4.0, 0, scattered, seed);
            for (n, g) in genomes.iter_mut().enumerate().filter(|(n, _)| n % 5 == 0) {
                g.insert_connection(neatwalk_shared::ConnectionGene {
                    innovation: 64 + n as u64 % 7,
                    input: NodeId(0),
                    output: NodeId(4),
                    weight: 0.5,
                    enabled: true,
                });
            }
            let (reps, probes) = genomes.split_at(120);
            let coding = Coding::fit(&genomes);
            assert_eq!(coding.prefix, 0, "small genomes are not coded");
            let pack = GenePack::new(reps, 0, coding);
            let mut probe = GenePack::new(std::iter::empty(), 1, coding);
            for threshold in thresholds_at(probes, reps, config, &[0.0, 0.01, 0.05, 0.2, 0.5, 0.8]) {
                for (n, p) in probes.iter().enumerate() {
                    probe.clear();
                    probe.push(p);
                    let me = probe.get(0);
                    let naive = (0..reps.len()).find(|&k| distance(p, &reps[k], config) <= threshold);
                    assert_eq!(pack.first_within(me, config, threshold, |_| true), naive, "seed {seed} probe {n}");
                    // A condition that refuses every even genome makes the scan resume.
                    let odd = (0..reps.len()).find(|&k| k % 2 == 1 && distance(p, &reps[k], config) <= threshold);
                    assert_eq!(pack.first_within(me, config, threshold, |k| k % 2 == 1), odd);
                    let floor = StructureFloor::new(me, config, threshold);
                    for from in [0, 1, 59, reps.len() - 1, reps.len()] {
                        let naive = (from..reps.len()).find(|&k| {
                            let theirs = pack.get(k);
                            !floor.refuses(theirs.mask, theirs.innovations.len())
                        });
                        assert_eq!(floor.first_unrefused(&pack.masks, &pack.starts, from), naive);
                        assert_eq!(floor.scan(&pack.masks, &pack.starts, from), naive, "the portable count");
                    }
                    for (k, r) in reps.iter().enumerate() {
                        let (theirs, far) = (pack.get(k), distance(p, r, config) > threshold);
                        if floor.refuses(theirs.mask, theirs.innovations.len()) {
                            assert!(far, "seed {seed}: {n} and {k} refused");
                            refused += 1;
                        }
                        pairs += usize::from(far);
                    }
                }
            }
        }
        assert!(refused > pairs / 2, "the masks refuse only {refused} of {pairs} far pairs");
    }
}
