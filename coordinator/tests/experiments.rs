//! The experiment files the project ships parse, and are the experiments their names say.

use neatwalk_coordinator::experiment::Experiment;
use neatwalk_shared::biped::BipedConfig;
use std::path::PathBuf;

fn shipped() -> Vec<(String, Experiment)> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../assets/experiments");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    files
        .iter()
        .map(|path| {
            let text = std::fs::read_to_string(path).unwrap();
            let stem = path.file_stem().unwrap().to_string_lossy().into_owned();
            let experiment = Experiment::parse(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            (stem, experiment)
        })
        .collect()
}

/// The shipped experiment `stem`.
fn experiment(experiments: &[(String, Experiment)], stem: &str) -> Experiment {
    experiments.iter().find(|(s, _)| s == stem).map(|(_, e)| e.clone()).unwrap_or_else(|| panic!("{stem}.toml"))
}

/// The `[task]` of the shipped biped experiment `stem` and its network's shape.
fn biped(experiments: &[(String, Experiment)], stem: &str) -> (BipedConfig, (u32, u32)) {
    let e = experiment(experiments, stem);
    (e.task.biped.clone().expect("a biped task"), e.shape())
}

#[test]
fn every_shipped_experiment_parses_under_its_own_name() {
    let experiments = shipped();
    let stems: Vec<&str> = experiments.iter().map(|(s, _)| s.as_str()).collect();
    for expected in [
        "stand",
        "stand-robust",
        "walk",
        "walk-distance",
        "walk-mirrored",
        "walk-mirrored-ep8",
        "walk-mirrored-20s",
        "walk-paced",
        "walk-noclock",
        "walk-reflex",
        "walk-robust",
        "xor",
    ] {
        assert!(stems.contains(&expected), "{expected}.toml is shipped (found {stems:?})");
    }
    for (stem, e) in &experiments {
        assert_eq!(&e.experiment.name, stem, "{stem}.toml names itself");
    }
}

#[test]
fn the_clock_free_walker_sees_no_clock() {
    let experiments = shipped();
    let (_, noclock) = experiments.iter().find(|(s, _)| s == "walk-noclock").expect("walk-noclock.toml");
    let (_, clocked) = experiments.iter().find(|(s, _)| s == "walk-distance").expect("walk-distance.toml");
    // 15 body inputs and the 3 balance inputs, no clock; walk-distance has its clock's two.
    assert_eq!(noclock.shape(), (18, 6));
    assert_eq!(clocked.shape(), (17, 6));
}

#[test]
fn the_reflex_walker_is_walk_robust_with_the_law_under_its_network() {
    let experiments = shipped();
    let ((reflex, shape), (robust, robust_shape)) =
        (biped(&experiments, "walk-reflex"), biped(&experiments, "walk-robust"));
    assert_eq!((reflex.placement_lead_gain, reflex.placement_velocity_gain), (0.5, 0.2));
    assert_eq!((robust.placement_lead_gain, robust.placement_velocity_gain), (0.0, 0.0));
    // A reflex, not inputs: the network is walk-robust's.
    assert!(!reflex.placement_inputs);
    assert_eq!(shape, robust_shape);
    assert_eq!((reflex.perturbation, reflex.episode_seconds), (robust.perturbation, robust.episode_seconds));
}

#[test]
fn the_mirrored_walker_is_the_reflex_walker_with_its_legs_trading_roles_at_each_landing() {
    let experiments = shipped();
    let ((mirrored, shape), (reflex, reflex_shape)) =
        (biped(&experiments, "walk-mirrored"), biped(&experiments, "walk-reflex"));
    assert!(mirrored.mirrored_legs && !reflex.mirrored_legs);
    assert!(mirrored.gait_clock_hz > 0.0 && mirrored.gait_clock_reset, "the clock's halves, from each landing");
    // Everything else is walk-reflex.toml's: the same network, reflex and conditions.
    assert_eq!(shape, reflex_shape);
    let unmirrored = BipedConfig { mirrored_legs: false, gait_clock_reset: false, ..mirrored };
    assert_eq!(unmirrored, reflex);
}

#[test]
fn the_20_s_walker_is_the_eight_episode_walker_trained_on_the_targets_episodes_with_one_species() {
    let experiments = shipped();
    let (long, ep8) = (experiment(&experiments, "walk-mirrored-20s"), experiment(&experiments, "walk-mirrored-ep8"));
    let (long_task, ep8_task) = (long.task.biped.clone().unwrap(), ep8.task.biped.clone().unwrap());
    assert_eq!(long_task.episode_seconds, 20.0, "trained on the target's episode length");
    assert_eq!(BipedConfig { episode_seconds: ep8_task.episode_seconds, ..long_task.clone() }, ep8_task);
    assert_eq!((long.neat.target_species, ep8.neat.target_species), (0, 5));
    assert_eq!(long.neat, neatwalk_neat::NeatConfig { target_species: 0, ..ep8.neat.clone() });
    assert_eq!((long.budget.generations, long.evaluation.episodes), (Some(60), ep8.evaluation.episodes));
    // Picked on the target's conditions: 100 episodes of 20 s from the nominal start.
    let judged = long.validation_task.biped.unwrap();
    assert_eq!(long.evaluation.validation_episodes, 100);
    assert_eq!((judged.episode_seconds, judged.perturbation.start_pose), (20.0, 0.0));
    assert_eq!(judged.perturbation.push_rate_hz, long_task.perturbation.push_rate_hz);
}

#[test]
fn the_paced_walker_is_the_20_s_walker_with_a_price_on_falls_and_a_clock_its_network_sets() {
    let experiments = shipped();
    let (paced, long) = (experiment(&experiments, "walk-paced"), experiment(&experiments, "walk-mirrored-20s"));
    let (paced_task, long_task) = (paced.task.biped.clone().unwrap(), long.task.biped.clone().unwrap());
    assert_eq!((paced_task.gait_clock_hz, paced_task.gait_clock_span), (1.1, 1.5));
    assert_eq!(paced.shape(), (long.shape().0, 7), "the seventh output is the clock's rate");
    assert_eq!(paced_task.walk_distance.fall_penalty, 15.0);
    let mut unpaced = BipedConfig { gait_clock_hz: 1.5, gait_clock_span: 1.0, ..paced_task };
    unpaced.walk_distance.fall_penalty = 0.0;
    assert_eq!(unpaced, long_task);
    assert_eq!((paced.evaluation.validation_max_fell, long.evaluation.validation_max_fell), (0.1, 1.0));
    assert_eq!(paced.neat, long.neat);
}
