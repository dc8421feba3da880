//! Parameter sweeps: an experiment file with a `[sweep]` table stands for a grid of
//! experiments, every combination of the listed values times a number of seeds.
//!
//! ```toml
//! [sweep]
//! seeds = 5                                  # experiment.seed, seed + 1, ... (default 1)
//! [sweep.values]
//! "neat.max_offspring" = [5, 10, 15]         # a dotted key path into the file
//! "task.walk_distance.step_bonus" = [0.1, 0.3]
//! ```
//!
//! Each variant is the file without `[sweep]`, with its values set and its seed, named
//! `key=value,...` (the last segment of each key, keys in alphabetical order; see
//! `name_of` and `folder_safe` for how it is written); it is validated like any experiment, so a bad
//! key or value is refused before anything runs.

use crate::experiment::{Experiment, MAX_NAME_BYTES, parse_table};
use neatwalk_neat::ConfigError;

/// One experiment of a sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct Variant {
    /// `max_offspring=5` (or `base` for a sweep without values).
    pub setting: String,
    pub seed: u64,
    /// The experiment file of this variant.
    pub source: String,
}

impl Variant {
    /// Where its results go under a sweep's output folder: `setting/seed-N`.
    pub fn dir(&self) -> std::path::PathBuf {
        std::path::Path::new(&self.setting).join(format!("seed-{}", self.seed))
    }
}

/// Sets `sweep.seeds` of a file (adding `[sweep]` if it has none).
pub fn with_seeds(source: &str, seeds: u32) -> Result<String, ConfigError> {
    let mut table = parse_table(source)?;
    set_path(&mut table, "sweep.seeds", toml::Value::Integer(i64::from(seeds)))?;
    Ok(toml::to_string(&table).expect("a TOML table serialises"))
}

/// Adds `key = [v1, v2, ...]` to `sweep.values`, from `key=v1,v2,...` (TOML values).
pub fn with_values(source: &str, spec: &str) -> Result<String, ConfigError> {
    let (key, list) = spec
        .split_once('=')
        .ok_or_else(|| ConfigError::new("--values", format!("expected key=v1,v2,..., got {spec:?}")))?;
    let parsed: toml::Table = format!("v = [{list}]").parse().map_err(|e: toml::de::Error| {
        ConfigError::new("--values", format!("{list:?} is not a list of TOML values: {}", e.message()))
    })?;
    let mut table = parse_table(source)?;
    // The key itself stays dotted: it is a path for `expand`, not a nesting here.
    table_at(&mut table, &["sweep", "values"], "sweep.values")?.insert(key.trim().to_string(), parsed["v"].clone());
    Ok(toml::to_string(&table).expect("a TOML table serialises"))
}

/// The table at `path` under `table`, created where missing; `key` names the error.
fn table_at<'t>(table: &'t mut toml::Table, path: &[&str], key: &str) -> Result<&'t mut toml::Table, ConfigError> {
    let mut t = table;
    for p in path {
        let entry = t.entry(p.to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
        t = entry.as_table_mut().ok_or_else(|| ConfigError::new(key, format!("{p} is not a table")))?;
    }
    Ok(t)
}

/// Sets the dotted key `path` of a file's table to `value`, creating tables on the way.
pub fn set_path(table: &mut toml::Table, path: &str, value: toml::Value) -> Result<(), ConfigError> {
    let parts: Vec<&str> = path.split('.').collect();
    let (last, parents) = parts.split_last().expect("split gives one part");
    table_at(table, parents, path)?.insert(last.to_string(), value);
    Ok(())
}

/// The variants of a sweep file, in order: settings over the keys in alphabetical order
/// (the first varies slowest), seeds innermost.
pub fn expand(source: &str) -> Result<Vec<Variant>, ConfigError> {
    let mut table = parse_table(source)?;
    let sweep = match table.remove("sweep") {
        Some(toml::Value::Table(t)) => t,
        Some(_) => return Err(ConfigError::new("sweep", "must be a table")),
        None => return Err(ConfigError::new("sweep", "missing: a sweep file has a [sweep] table")),
    };
    let mut seeds = 1;
    let mut grid: Vec<(String, Vec<toml::Value>)> = Vec::new();
    for (k, v) in &sweep {
        match (k.as_str(), v) {
            ("seeds", toml::Value::Integer(n)) if (1..=1000).contains(n) => seeds = *n as u64,
            ("seeds", other) => {
                return Err(ConfigError::new("sweep.seeds", format!("must be in [1, 1000], got {other}")));
            }
            ("values", toml::Value::Table(values)) => {
                for (path, list) in values {
                    let key = format!("sweep.values.\"{path}\"");
                    match list {
                        toml::Value::Array(a) if !a.is_empty() => grid.push((path.clone(), a.clone())),
                        _ => return Err(ConfigError::new(key, "must be a non-empty list of values")),
                    }
                    if path.starts_with("sweep") || path == "experiment.seed" {
                        return Err(ConfigError::new(key, "cannot be swept (use sweep.seeds for seeds)"));
                    }
                }
            }
            ("values", _) => return Err(ConfigError::new("sweep.values", "must be a table of key = [values]")),
            (other, _) => {
                return Err(ConfigError::new(format!("sweep.{other}"), "unknown key; expected seeds, values"));
            }
        }
    }
    let base_seed = table
        .get("experiment")
        .and_then(|e| e.get("seed"))
        .and_then(toml::Value::as_integer)
        .ok_or_else(|| ConfigError::new("experiment.seed", "missing required key"))? as u64;
    let combinations: usize = grid.iter().map(|(_, v)| v.len()).product();
    if combinations * seeds as usize > 10_000 {
        return Err(ConfigError::new(
            "sweep",
            format!("{} experiments is too many (at most 10,000)", combinations * seeds as usize),
        ));
    }
    let mut variants = Vec::new();
    let mut folders = std::collections::HashSet::new();
    for c in 0..combinations {
        let mut t = table.clone();
        let mut names = Vec::new();
        let mut rest = c;
        let mut picks = vec![0; grid.len()];
        for (i, (_, values)) in grid.iter().enumerate().rev() {
            picks[i] = rest % values.len();
            rest /= values.len();
        }
        for ((path, values), &pick) in grid.iter().zip(&picks) {
            set_path(&mut t, path, values[pick].clone())?;
            let short = path.rsplit('.').next().unwrap_or(path);
            names.push(format!("{short}={}", name_of(&values[pick])));
        }
        let setting = if names.is_empty() { "base".to_string() } else { folder_safe(&names.join(",")) };
        if !folders.insert(setting.clone()) {
            return Err(ConfigError::new(
                "sweep.values",
                format!("two settings have the folder name {setting:?}: give values that differ in A-Za-z0-9._=+,-"),
            ));
        }
        for k in 0..seeds {
            let mut v = t.clone();
            set_path(&mut v, "experiment.seed", toml::Value::Integer((base_seed + k) as i64))?;
            if let Some(toml::Value::Table(e)) = v.get_mut("experiment") {
                let name = e.get("name").and_then(toml::Value::as_str).unwrap_or("sweep");
                e.insert("name".into(), toml::Value::String(variant_name(name, &setting, base_seed + k)));
            }
            let source = toml::to_string(&v).expect("a TOML table serialises");
            Experiment::parse(&source)
                .map_err(|e| ConfigError::new(e.key.clone(), format!("{} (in variant {setting})", e.problem)))?;
            variants.push(Variant { setting: setting.clone(), seed: base_seed + k, source });
        }
    }
    Ok(variants)
}

/// `name setting seed N`, the setting cut short (at a character) where the whole would be
/// longer than an experiment name may be: a grid of long values must not make every
/// variant refused for a name the user never wrote. A name too long by itself is left
/// whole, for the user's file to be refused with its own key.
fn variant_name(name: &str, setting: &str, seed: u64) -> String {
    let suffix = format!(" seed {seed}");
    let room = MAX_NAME_BYTES.saturating_sub(name.len() + 1 + suffix.len());
    let mut cut = setting.len().min(room);
    while !setting.is_char_boundary(cut) {
        cut -= 1;
    }
    format!("{name} {}{suffix}", &setting[..cut])
}

/// A value as it stands in a setting's name: a string without its quotes, a list as its
/// items joined by `+`.
fn name_of(value: &toml::Value) -> String {
    match value {
        toml::Value::String(s) => s.clone(),
        toml::Value::Array(items) => items.iter().map(name_of).collect::<Vec<_>>().join("+"),
        other => other.to_string(),
    }
}

/// A setting's name made a folder's name: every character outside `[A-Za-z0-9._=+,-]` as
/// `_`, keys and values alike, so nothing in a sweep makes a path of its own (`/`) or a
/// name that a shell must quote.
fn folder_safe(setting: &str) -> String {
    setting.chars().map(|c| if c.is_ascii_alphanumeric() || "._=+,-".contains(c) { c } else { '_' }).collect()
}

/// The table `coordinator sweep` (and `extend` of a sweep's folder) prints: per run (its
/// setting and seed) its best fitness, then per setting the median and range over seeds.
/// `summaries` are the runs' `summary.json`s.
pub fn summary_table(runs: &[(&str, u64)], summaries: &[serde_json::Value]) -> String {
    use std::fmt::Write as _;
    let best = |s: &serde_json::Value| s["best_fitness"].as_f64().unwrap_or(f64::NAN);
    let mut table = format!("{:<40} {:>6} {:>12} {:>10}\n", "setting", "seed", "best", "best gen");
    for ((setting, seed), s) in runs.iter().zip(summaries) {
        let _ = writeln!(table, "{setting:<40} {seed:>6} {:>12.4} {:>10}", best(s), s["best_generation"]);
    }
    let _ = writeln!(table, "\n{:<40} {:>6} {:>12} {:>12} {:>12}", "setting", "runs", "median best", "min", "max");
    let mut settings: Vec<&str> = runs.iter().map(|r| r.0).collect();
    settings.dedup();
    for setting in settings {
        let values: Vec<f64> =
            runs.iter().zip(summaries).filter(|(r, _)| r.0 == setting).map(|(_, s)| best(s)).collect();
        let (lo, hi) = values.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
        let median = crate::bench::median(&values);
        let _ = writeln!(table, "{setting:<40} {:>6} {median:>12.4} {lo:>12.4} {hi:>12.4}", values.len());
    }
    table
}

#[cfg(test)]
mod tests {
    use super::*;

    const BASE: &str = "[experiment]\nname = \"s\"\ntask = \"xor\"\nseed = 10\n[budget]\ngenerations = 3\n[neat]\npreset = \"reference\"\n";

    #[test]
    fn a_grid_times_seeds_in_order() {
        let file = format!(
            "{BASE}[sweep]\nseeds = 2\n[sweep.values]\n\"neat.max_offspring\" = [5, 10]\n\"neat.max_mutations\" = [1, 2, 3]\n"
        );
        let v = expand(&file).unwrap();
        assert_eq!(v.len(), 2 * 3 * 2);
        // Keys in alphabetical order, the first varying slowest.
        assert_eq!(v[0].setting, "max_mutations=1,max_offspring=5");
        assert_eq!((v[0].seed, v[1].seed), (10, 11));
        assert_eq!(v[2].setting, "max_mutations=1,max_offspring=10");
        assert_eq!(v[11].setting, "max_mutations=3,max_offspring=10");
        let e = Experiment::parse(&v[11].source).unwrap();
        assert_eq!((e.neat.max_offspring, e.neat.max_mutations, e.experiment.seed), (10, 3, 11));
        assert_eq!(v[11].dir(), std::path::Path::new("max_mutations=3,max_offspring=10/seed-11"));
        // Variants are plain experiment files: no [sweep] left.
        assert!(!v[0].source.contains("sweep"));
    }

    #[test]
    fn the_summary_table_has_every_run_and_each_setting_s_median() {
        let v = expand(&with_values(&with_seeds(BASE, 2).unwrap(), "neat.max_offspring=5,15").unwrap()).unwrap();
        let summaries: Vec<serde_json::Value> = [1.0, 3.0, 10.0, 20.0]
            .iter()
            .map(|b| serde_json::json!({"best_fitness": b, "best_generation": 2}))
            .collect();
        let runs: Vec<(&str, u64)> = v.iter().map(|v| (v.setting.as_str(), v.seed)).collect();
        let table = summary_table(&runs, &summaries);
        let rows: Vec<Vec<&str>> = table.lines().map(|l| l.split_whitespace().collect()).collect();
        assert_eq!(rows[1], ["max_offspring=5", "10", "1.0000", "2"]);
        assert_eq!(rows[4], ["max_offspring=15", "11", "20.0000", "2"]);
        assert_eq!(rows[7], ["max_offspring=5", "2", "2.0000", "1.0000", "3.0000"]);
        assert_eq!(rows[8], ["max_offspring=15", "2", "15.0000", "10.0000", "20.0000"]);
    }

    #[test]
    fn bad_sweeps_name_their_key() {
        let bad = |extra: &str| expand(&format!("{BASE}{extra}")).unwrap_err().key;
        assert_eq!(bad("[sweep]\nseeds = 0\n"), "sweep.seeds");
        assert_eq!(bad("[sweep]\ncolour = 1\n"), "sweep.colour");
        assert_eq!(bad("[sweep.values]\n\"neat.max_offspring\" = []\n"), "sweep.values.\"neat.max_offspring\"");
        assert_eq!(bad("[sweep.values]\n\"experiment.seed\" = [1, 2]\n"), "sweep.values.\"experiment.seed\"");
        // A value the config refuses is refused with the config's own key.
        assert_eq!(bad("[sweep.values]\n\"neat.max_offspring\" = [5, -1]\n"), "neat.max_offspring");
        assert_eq!(expand(BASE).unwrap_err().key, "sweep");
        // --values adds a key to the grid from the command line.
        let v = expand(&with_values(&with_seeds(BASE, 2).unwrap(), "neat.max_offspring=5, 15").unwrap()).unwrap();
        assert_eq!(
            v.iter().map(|v| v.setting.as_str()).collect::<Vec<_>>(),
            ["max_offspring=5", "max_offspring=5", "max_offspring=15", "max_offspring=15"]
        );
        assert_eq!(with_values(BASE, "neat.max_offspring").unwrap_err().key, "--values");
        assert_eq!(with_values(BASE, "neat.max_offspring=[").unwrap_err().key, "--values");
        // --seeds turns any experiment file into a sweep over seeds.
        let seeds = expand(&with_seeds(BASE, 3).unwrap()).unwrap();
        assert_eq!(
            seeds.iter().map(|v| (v.setting.as_str(), v.seed)).collect::<Vec<_>>(),
            [("base", 10), ("base", 11), ("base", 12)]
        );
        // A list is named by its items, and nothing in a value makes a path of its own.
        assert_eq!(
            name_of(&toml::Value::Array(vec!["task.kp=1.5".into(), "task.kd=0.1".into()])),
            "task.kp=1.5+task.kd=0.1"
        );
        assert_eq!(name_of(&toml::Value::Float(-0.5)), "-0.5");
        let hostile = expand(&with_values(BASE, r#"experiment.name="../../x [y]""#).unwrap()).unwrap();
        assert_eq!(hostile[0].setting, "name=.._.._x__y_");
        assert!(hostile[0].dir().components().all(|c| matches!(c, std::path::Component::Normal(_))));
        assert_eq!(folder_safe("k/x=1,y=[2]"), "k_x=1,y=_2_");
        // Two values that would share a folder are refused, not run over each other.
        let same = with_values(BASE, r#"experiment.name="a b", "a/b""#).unwrap();
        assert_eq!(expand(&same).unwrap_err().key, "sweep.values");
        // Long values are cut from the name (at a character), not refused for it.
        let cut = variant_name("s", &"x".repeat(300), 10);
        assert!(cut.len() == MAX_NAME_BYTES && cut.starts_with("s xxx") && cut.ends_with("x seed 10"));
        assert_eq!(variant_name("n", &"é".repeat(150), 1).len(), MAX_NAME_BYTES - 1);
        assert_eq!(variant_name("s", "max_offspring=5", 10), "s max_offspring=5 seed 10");
        // And a sweep file is not an experiment.
        assert_eq!(Experiment::parse(&format!("{BASE}[sweep]\nseeds = 2\n")).unwrap_err().key, "sweep");
    }
}
