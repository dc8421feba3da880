//! Several episodes per genome: how K episode evaluations become the one fitness NEAT
//! selects on, and how a set of episodes is summarised (stats, `coordinator evaluate`).
//!
//! Episode `k` of a genome has its own seed ([`neatwalk_shared::seed::episode_seed`]); the
//! K evaluations are aggregated in episode order, so the result does not depend on which
//! worker ran which episode or in what order they arrived.

use neatwalk_shared::Evaluation;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// How the fitnesses of a genome's episodes become its fitness (`[evaluation] aggregate`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Aggregate {
    /// The mean over the episodes.
    #[default]
    Mean,
    /// The worst episode (by the fitness direction: the lowest when maximising).
    Min,
    /// The `quantile`-quantile of the episodes' fitnesses (linear between order
    /// statistics: 0 is the lowest, 0.5 the median, 1 the highest).
    Quantile,
}

/// Metrics whose spread over the episodes is kept (`<name>_min`, `_median`, `_max`).
const SPREAD_METRICS: [&str; 2] = ["distance", "seconds_survived"];

/// The `q`-quantile of values (linear interpolation between order statistics, the
/// "type 7" definition of R and NumPy). `values` must not be empty.
pub fn quantile(values: &[f64], q: f64) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let h = q.clamp(0.0, 1.0) * (v.len() - 1) as f64;
    let (i, t) = (h.floor() as usize, h - h.floor());
    if i + 1 < v.len() { v[i] + t * (v[i + 1] - v[i]) } else { v[i] }
}

/// The median of values (`quantile(values, 0.5)`); NaN when empty.
pub fn median(values: &[f64]) -> f64 {
    if values.is_empty() { f64::NAN } else { quantile(values, 0.5) }
}

/// One genome's evaluation from its episodes' (in episode order).
///
/// One episode passes through unchanged. With more, the fitness is `aggregate` of the
/// episodes' fitnesses (`minimise`: "worst" is the highest, and quantiles are taken from
/// the other end), `solved` means every episode was solved, each metric is the mean over
/// the episodes (`fell` becomes the share of episodes that fell), and `episodes`,
/// `<m>_min`, `<m>_median`, `<m>_max` of distance and seconds survived are added.
pub fn aggregate(episodes: &[Evaluation], aggregate: Aggregate, q: f64, minimise: bool) -> Evaluation {
    if let [one] = episodes {
        return one.clone();
    }
    let fits: Vec<f64> = episodes.iter().map(|e| e.fitness).collect();
    let n = fits.len() as f64;
    let q = if minimise { 1.0 - q } else { q };
    let fitness = match aggregate {
        Aggregate::Mean => fits.iter().sum::<f64>() / n,
        Aggregate::Min if minimise => fits.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        Aggregate::Min => fits.iter().copied().fold(f64::INFINITY, f64::min),
        Aggregate::Quantile => quantile(&fits, q),
    };
    let mut metrics: BTreeMap<String, f64> = BTreeMap::new();
    for e in episodes {
        for (k, v) in &e.metrics {
            *metrics.entry(k.clone()).or_insert(0.0) += v;
        }
    }
    for v in metrics.values_mut() {
        *v /= n;
    }
    for name in SPREAD_METRICS {
        let values: Vec<f64> = episodes.iter().filter_map(|e| e.metrics.get(name).copied()).collect();
        if values.len() == episodes.len() {
            metrics.insert(format!("{name}_min"), quantile(&values, 0.0));
            metrics.insert(format!("{name}_median"), quantile(&values, 0.5));
            metrics.insert(format!("{name}_max"), quantile(&values, 1.0));
        }
    }
    metrics.insert("episodes".into(), n);
    Evaluation { fitness, solved: episodes.iter().all(|e| e.solved), metrics }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn episode(fitness: f64, distance: f64, fell: bool) -> Evaluation {
        Evaluation::new(fitness, !fell).with("distance", distance).with("fell", f64::from(u8::from(fell)))
    }

    #[test]
    fn one_episode_passes_through_bit_for_bit() {
        let e = episode(0.1 + 0.2, 3.0, false);
        assert_eq!(aggregate(std::slice::from_ref(&e), Aggregate::Min, 0.3, false), e);
    }

    #[test]
    fn mean_min_and_quantiles() {
        let eps = [episode(4.0, 2.0, false), episode(1.0, 0.5, true), episode(10.0, 4.0, false)];
        assert_eq!(aggregate(&eps, Aggregate::Mean, 0.0, false).fitness, 5.0);
        assert_eq!(aggregate(&eps, Aggregate::Min, 0.0, false).fitness, 1.0);
        assert_eq!(aggregate(&eps, Aggregate::Min, 0.0, true).fitness, 10.0, "worst when minimising");
        assert_eq!(aggregate(&eps, Aggregate::Quantile, 0.5, false).fitness, 4.0);
        assert_eq!(aggregate(&eps, Aggregate::Quantile, 0.25, false).fitness, 2.5);
        assert_eq!(aggregate(&eps, Aggregate::Quantile, 0.25, true).fitness, 7.0, "from the other end");
        let a = aggregate(&eps, Aggregate::Mean, 0.0, false);
        assert!(!a.solved, "one episode fell");
        assert!((a.metrics["fell"] - 1.0 / 3.0).abs() < 1e-12);
        assert_eq!(a.metrics["episodes"], 3.0);
        assert_eq!(
            (a.metrics["distance_min"], a.metrics["distance_median"], a.metrics["distance_max"]),
            (0.5, 2.0, 4.0)
        );
        assert!(!a.metrics.contains_key("seconds_survived_min"), "only metrics every episode has");
    }

    #[test]
    fn the_order_of_the_episodes_does_not_matter_for_order_statistics() {
        let a = [episode(3.0, 1.0, false), episode(1.0, 2.0, false), episode(2.0, 3.0, false)];
        let b = [a[2].clone(), a[0].clone(), a[1].clone()];
        for agg in [Aggregate::Min, Aggregate::Quantile] {
            assert_eq!(aggregate(&a, agg, 0.3, false).fitness, aggregate(&b, agg, 0.3, false).fitness);
        }
        assert_eq!(median(&[5.0, 1.0]), 3.0);
        assert!(median(&[]).is_nan());
    }
}
