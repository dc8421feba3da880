//! Every task a worker serves, built from a task spec (name + TOML config).
//!
//! The spec's TOML is `output_activation = "..."` plus, for biped tasks, a `[biped]`
//! table (`BipedConfig`). The coordinator builds each submitted task once with the same
//! function, so an unknown task or a bad config is refused at submit, not at evaluation.

use crate::double_pole::DoublePole;
use crate::task::{BipedTask, Objective};
use crate::xor::Xor;
use neatwalk_shared::biped::BipedConfig;
use neatwalk_shared::{Activation, Task, TaskKind};
use serde::{Deserialize, Serialize};

/// What a worker needs to build a task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskConfig {
    /// The output nodes' activation (tasks that read an output on [0, 1] rescale from it).
    pub output_activation: Activation,
    /// Biped tasks only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub biped: Option<BipedConfig>,
}

/// Builds a task by name.
pub fn build_task(name: &str, config: &TaskConfig) -> Result<Box<dyn Task>, String> {
    let a = config.output_activation;
    let kind = TaskKind::parse(name)
        .ok_or_else(|| format!("experiment.task: unknown task {name:?}; known: {}", TaskKind::known()))?;
    if let Some(objective) = Objective::of(kind) {
        let biped = config.biped.clone().unwrap_or_default();
        return BipedTask::new(objective, biped).map(|t| Box::new(t) as Box<dyn Task>).map_err(|e| e.to_string());
    }
    if config.biped.is_some() {
        return Err(format!("task: task {name:?} takes no [task] settings"));
    }
    Ok(match kind {
        TaskKind::Dpv => Box::new(DoublePole { velocities: true, output_activation: a }),
        TaskKind::Dpnv => Box::new(DoublePole { velocities: false, output_activation: a }),
        _ => Box::new(Xor { output_activation: a }),
    })
}

/// Input and output counts of a task under its config, without building it.
pub fn task_shape(name: &str, config: &TaskConfig) -> Option<(u32, u32)> {
    Some(match TaskKind::parse(name)? {
        TaskKind::Xor => (3, 1),
        TaskKind::Dpv => (7, 1),
        TaskKind::Dpnv => (4, 1),
        TaskKind::BipedStand | TaskKind::BipedWalk | TaskKind::BipedWalkDistance => {
            let biped = config.biped.clone().unwrap_or_default();
            (biped.inputs() as u32, biped.outputs() as u32)
        }
    })
}

/// The determinism domain of this build: results of one experiment must all come from
/// workers of the same domain (same code, same rapier, same float semantics).
pub fn determinism_domain() -> String {
    format!(
        "neatwalk-{}/rapier3d-0.36/enhanced-determinism/{}-{}",
        env!("CARGO_PKG_VERSION"),
        std::env::consts::ARCH,
        std::env::consts::OS
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_task_builds_and_has_its_shape() {
        let c = TaskConfig { output_activation: Activation::TwoTanh, biped: None };
        for name in TaskKind::ALL.map(TaskKind::name) {
            let t = build_task(name, &c).unwrap();
            let (i, o) = task_shape(name, &c).unwrap();
            assert_eq!((t.input_names().len() as u32, t.output_names().len() as u32), (i, o), "{name}");
        }
        let clocked = BipedConfig { gait_clock_hz: 1.0, ..BipedConfig::default() };
        let with_clock = TaskConfig { output_activation: Activation::TwoTanh, biped: Some(clocked) };
        let t = build_task("biped-walk", &with_clock).unwrap();
        assert_eq!(task_shape("biped-walk", &with_clock), Some((17, 6)));
        assert_eq!(t.input_names().len(), 17);
        let paced = BipedConfig { gait_clock_span: 1.5, ..with_clock.biped.clone().unwrap() };
        let paced = TaskConfig { output_activation: Activation::TwoTanh, biped: Some(paced) };
        assert_eq!(task_shape("biped-walk-distance", &paced), Some((17, 7)));
        assert_eq!(build_task("biped-walk-distance", &paced).unwrap().output_names()[6], "clock rate");
        let e = build_task("juggle", &c).err().unwrap();
        assert!(e.contains("experiment.task") && e.contains("juggle"), "{e}");
    }
}
