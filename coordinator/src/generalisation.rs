//! The generalisation test: a controller run on held-out episodes, and their summary.
//!
//! A controller is judged off the episodes it was scored on: `coordinator evaluate` (and
//! every biped results folder) runs it on the held-out test seeds
//! ([`neatwalk_shared::seed::test_seed`]), under the experiment's own conditions or
//! changed ones (`--set task.KEY=VALUE`), and reports how often it fell, how long it
//! survived, how far it went.
//!
//! The distributed path is an ordinary experiment: the genome as a seed population of
//! one, one generation, `episodes` episodes on the held-out seed set
//! ([`evaluation_experiment`]). It runs on any coordinator and any workers, with every
//! guarantee of a run; the per-episode evaluations come back with the best genome.

use crate::experiment::{Experiment, MAX_EPISODES};
use neatwalk_neat::ConfigError;
use neatwalk_shared::{Evaluation, Genome};
use serde::Serialize;
use std::fmt::Write as _;

/// What a set of episodes showed.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    pub episodes: usize,
    /// Episodes in which the robot fell.
    pub fell: usize,
    /// When the falls came: the median seconds survived of the episodes that fell (`None`
    /// without a fall). Set beside the training episode's length it tells falls the
    /// training saw from falls after its horizon, which no training score paid for.
    pub fall_seconds_median: Option<f64>,
    pub seconds_survived_min: f64,
    pub seconds_survived_median: f64,
    pub distance_min: f64,
    pub distance_median: f64,
    pub distance_max: f64,
    pub fitness_median: f64,
    /// Episodes that walked in every 8 s window (the walking criterion; biped tasks).
    pub walked: usize,
}

/// One held-out episode, a row of `coordinator evaluate --episodes-csv`: which episodes a
/// controller fails, to set beside another controller's on the same held-out seeds.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct EpisodeRow {
    /// Index into the held-out seed set (`neatwalk_shared::seed::test_seed`).
    pub episode: usize,
    pub fell: bool,
    pub seconds_survived: f64,
    pub distance: f64,
    pub walked: bool,
    pub fitness: f64,
}

impl EpisodeRow {
    /// The rows of episodes given in episode order. Metrics an episode lacks count as 0.
    pub fn rows(episodes: &[Evaluation]) -> Vec<EpisodeRow> {
        let metric = |e: &Evaluation, name: &str| e.metrics.get(name).copied().unwrap_or(0.0);
        episodes
            .iter()
            .enumerate()
            .map(|(episode, e)| EpisodeRow {
                episode,
                fell: metric(e, "fell") > 0.5,
                seconds_survived: metric(e, "seconds_survived"),
                distance: metric(e, "distance"),
                walked: metric(e, "walked") > 0.5,
                fitness: e.fitness,
            })
            .collect()
    }

    /// Writes `rows` as CSV with a header.
    pub fn write_all(path: &std::path::Path, rows: &[EpisodeRow]) -> Result<(), csv::Error> {
        crate::records::write_csv(path, rows)
    }
}

/// Summarises episodes (in any order). Metrics an episode lacks count as 0.
pub fn summarise(episodes: &[Evaluation]) -> Summary {
    let metric =
        |name: &str| -> Vec<f64> { episodes.iter().map(|e| e.metrics.get(name).copied().unwrap_or(0.0)).collect() };
    let q = |v: &[f64], p: f64| if v.is_empty() { f64::NAN } else { crate::episodes::quantile(v, p) };
    let (seconds, distance) = (metric("seconds_survived"), metric("distance"));
    let fits: Vec<f64> = episodes.iter().map(|e| e.fitness).collect();
    let fell = metric("fell");
    let fall_seconds: Vec<f64> = seconds.iter().zip(&fell).filter(|&(_, &f)| f > 0.5).map(|(&s, _)| s).collect();
    Summary {
        episodes: episodes.len(),
        fell: fall_seconds.len(),
        fall_seconds_median: (!fall_seconds.is_empty()).then(|| q(&fall_seconds, 0.5)),
        seconds_survived_min: q(&seconds, 0.0),
        seconds_survived_median: q(&seconds, 0.5),
        distance_min: q(&distance, 0.0),
        distance_median: q(&distance, 0.5),
        distance_max: q(&distance, 1.0),
        fitness_median: q(&fits, 0.5),
        walked: metric("walked").iter().filter(|&&w| w > 0.5).count(),
    }
}

impl Summary {
    /// The summary as an aligned text table (one header row, one row of figures).
    pub fn table(&self) -> String {
        let mut t = String::new();
        let _ = writeln!(
            t,
            "{:>8} {:>5} {:>7} {:>8} {:>11} {:>8} {:>8} {:>8} {:>7} {:>10}",
            "episodes", "fell", "fell at", "alive s", "alive s", "dist m", "dist m", "dist m", "walked", "fitness"
        );
        let _ = writeln!(
            t,
            "{:>8} {:>5} {:>7} {:>8} {:>11} {:>8} {:>8} {:>8} {:>7} {:>10}",
            "", "", "s, med.", "min", "median", "min", "median", "max", "", "median"
        );
        let _ = writeln!(
            t,
            "{:>8} {:>5} {:>7} {:>8.2} {:>11.2} {:>8.2} {:>8.2} {:>8.2} {:>7} {:>10.4}",
            self.episodes,
            self.fell,
            self.fall_seconds_text(),
            self.seconds_survived_min,
            self.seconds_survived_median,
            self.distance_min,
            self.distance_median,
            self.distance_max,
            self.walked,
            self.fitness_median
        );
        t
    }

    /// [`Summary::fall_seconds_median`] for a table: "-" without a fall.
    fn fall_seconds_text(&self) -> String {
        self.fall_seconds_median.map_or_else(|| "-".to_string(), |s| format!("{s:.2}"))
    }

    /// The summary as an HTML table.
    pub fn html(&self) -> String {
        let cells = [
            ("episodes", self.episodes.to_string()),
            ("fell", self.fell.to_string()),
            ("seconds survived by the falls, median", self.fall_seconds_text()),
            ("seconds survived, min", format!("{:.2}", self.seconds_survived_min)),
            ("seconds survived, median", format!("{:.2}", self.seconds_survived_median)),
            ("distance (m), min", format!("{:.2}", self.distance_min)),
            ("distance (m), median", format!("{:.2}", self.distance_median)),
            ("distance (m), max", format!("{:.2}", self.distance_max)),
            ("walked every 8 s window", self.walked.to_string()),
            ("fitness, median", format!("{:.4}", self.fitness_median)),
        ];
        let mut h = String::from("<table><tr>");
        for (k, _) in &cells {
            let _ = write!(h, "<th>{k}</th>");
        }
        h.push_str("</tr><tr>");
        for (_, v) in &cells {
            let _ = write!(h, "<td>{v}</td>");
        }
        h.push_str("</tr></table>");
        h
    }
}

/// The experiment that evaluates `genome` on `episodes` held-out episodes under the
/// conditions of `source` changed by `sets` (`task.KEY=VALUE`, TOML values): its seed
/// population is the genome alone, it runs one generation, and each episode is a job.
pub fn evaluation_experiment(
    source: &str,
    genome: &Genome,
    episodes: u32,
    sets: &[String],
) -> Result<String, ConfigError> {
    if !(1..=MAX_EPISODES).contains(&episodes) {
        return Err(ConfigError::new("--episodes", format!("must be in [1, {MAX_EPISODES}], got {episodes}")));
    }
    let mut table = crate::experiment::parse_table(source)?;
    crate::experiment::apply_settings(&mut table, sets, "--set")?;
    table.remove("budget");
    table.remove("initial_population");
    let fixed = [
        ("budget.generations", toml::Value::Integer(1)),
        ("neat.population_size", toml::Value::Integer(2)),
        ("evaluation.episodes", toml::Value::Integer(i64::from(episodes))),
        ("evaluation.seeds", toml::Value::String("held_out".into())),
        ("evaluation.aggregate", toml::Value::String("quantile".into())),
        ("evaluation.quantile", toml::Value::Float(0.5)),
        // Judged on the run's full conditions, never a curriculum's first weak ones.
        ("evaluation.curriculum_generations", toml::Value::Integer(0)),
    ];
    for (key, value) in fixed {
        crate::sweep::set_path(&mut table, key, value)?;
    }
    if table.get("neat").and_then(|n| n.get("preset")).and_then(|p| p.as_str()) == Some("reference") {
        crate::sweep::set_path(&mut table, "neat.max_population", toml::Value::Integer(2))?;
    }
    let text = toml::to_string(&table).expect("a TOML table serialises");
    let population = serde_json::to_string(&[genome]).expect("a genome serialises");
    let text = crate::experiment::with_initial_population(&text, &population)?;
    Experiment::parse(&text)?;
    Ok(text)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn episode(fitness: f64, seconds: f64, distance: f64, fell: bool, walked: bool) -> Evaluation {
        Evaluation::new(fitness, false)
            .with("seconds_survived", seconds)
            .with("distance", distance)
            .with("fell", f64::from(u8::from(fell)))
            .with("walked", f64::from(u8::from(walked)))
    }

    #[test]
    fn the_summary_counts_and_takes_order_statistics() {
        let eps = [
            episode(1.0, 8.0, 3.0, false, true),
            episode(0.2, 1.5, 0.1, true, false),
            episode(0.9, 8.0, 2.5, false, true),
            episode(0.7, 6.0, 1.0, true, false),
        ];
        let s = summarise(&eps);
        assert_eq!((s.episodes, s.fell, s.walked), (4, 2, 2));
        assert_eq!(s.fall_seconds_median, Some(3.75), "the falls at 1.5 s and 6.0 s");
        assert_eq!((s.seconds_survived_min, s.seconds_survived_median), (1.5, 7.0));
        assert_eq!((s.distance_min, s.distance_median, s.distance_max), (0.1, 1.75, 3.0));
        assert_eq!(s.fitness_median, 0.8);
        let t = s.table();
        assert_eq!(t.lines().count(), 3);
        assert!(t.lines().nth(2).unwrap().split_whitespace().collect::<Vec<_>>()[..3] == ["4", "2", "3.75"]);
        assert!(s.html().contains("<td>1.75</td>"));
        let standing = summarise(&[episode(1.0, 8.0, 3.0, false, true)]);
        assert_eq!(standing.fall_seconds_median, None);
        assert_eq!(standing.table().lines().nth(2).unwrap().split_whitespace().nth(2), Some("-"));
        assert!(serde_json::to_string(&standing).unwrap().contains("\"fall_seconds_median\":null"));
    }

    #[test]
    fn episode_rows_keep_the_episode_order_and_read_back() {
        let eps = [episode(1.0, 8.0, 3.0, false, true), episode(0.2, 1.5, -0.1, true, false)];
        let rows = EpisodeRow::rows(&eps);
        assert_eq!(
            rows[1],
            EpisodeRow { episode: 1, fell: true, seconds_survived: 1.5, distance: -0.1, walked: false, fitness: 0.2 }
        );
        let path = std::env::temp_dir().join(format!("neatwalk-episodes-{}.csv", std::process::id()));
        EpisodeRow::write_all(&path, &rows).unwrap();
        let back: Vec<EpisodeRow> =
            csv::Reader::from_path(&path).unwrap().deserialize().collect::<Result<_, _>>().unwrap();
        std::fs::remove_file(&path).unwrap();
        assert_eq!(back, rows);
    }

    #[test]
    fn the_evaluation_experiment_is_one_genome_on_held_out_seeds() {
        let source = "[experiment]\ntask = \"biped-stand\"\nseed = 3\n[budget]\ngenerations = 40\n\
                      [neat]\npreset = \"reference\"\n[evaluation]\ncurriculum_generations = 20\n\
                      [task]\nepisode_seconds = 8.0\n";
        let genome = Genome::empty(15, 6, neatwalk_shared::Activation::TwoTanh);
        let sets = ["task.episode_seconds=20.0".to_string(), "task.perturbation.push_rate_hz=0.5".to_string()];
        let text = evaluation_experiment(source, &genome, 100, &sets).unwrap();
        let e = Experiment::parse(&text).unwrap();
        assert_eq!(e.budget.generations, Some(1));
        assert_eq!(e.evaluation.episodes, 100);
        assert_eq!(e.evaluation.seeds, crate::experiment::SeedSet::HeldOut);
        assert_eq!(e.evaluation.curriculum_generations, 0, "judged on the full conditions");
        assert_eq!(e.initial_population.as_ref().unwrap(), &vec![genome.clone()]);
        let task = e.task.biped.unwrap();
        assert_eq!((task.episode_seconds, task.perturbation.push_rate_hz), (20.0, 0.5));
        // Bad input names its flag or key.
        assert_eq!(evaluation_experiment(source, &genome, 0, &[]).unwrap_err().key, "--episodes");
        assert_eq!(evaluation_experiment(source, &genome, 5, &["task.kp".into()]).unwrap_err().key, "--set");
        let e = evaluation_experiment(source, &genome, 5, &["task.kp=-1.0".into()]).unwrap_err();
        assert_eq!(e.key, "task.kp");
    }
}
