//! The biped tasks behind the shared [`Task`] trait: `biped-stand`, `biped-walk`,
//! `biped-walk-distance`.

use crate::controller::NetworkController;
use crate::episode::{EpisodeOptions, Trajectory, run_episode};
use crate::fitness;
use crate::robot::{RobotError, RobotModel};
use crate::sim::BipedSim;
use neatwalk_shared::biped::{self, BipedConfig};
use neatwalk_shared::{Evaluation, Network, Task, TaskKind};

pub use crate::fitness::WALK_MAX_MEAN_PITCH;

/// Which fitness a biped episode is scored by.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Objective {
    Stand,
    Walk,
    WalkDistance,
}

impl Objective {
    /// The objective of a task, if it is a biped task.
    pub fn of(task: TaskKind) -> Option<Objective> {
        match task {
            TaskKind::BipedStand => Some(Objective::Stand),
            TaskKind::BipedWalk => Some(Objective::Walk),
            TaskKind::BipedWalkDistance => Some(Objective::WalkDistance),
            TaskKind::Xor | TaskKind::Dpv | TaskKind::Dpnv => None,
        }
    }

    /// The task this objective scores.
    pub fn task(self) -> TaskKind {
        match self {
            Objective::Stand => TaskKind::BipedStand,
            Objective::Walk => TaskKind::BipedWalk,
            Objective::WalkDistance => TaskKind::BipedWalkDistance,
        }
    }

    fn name(self) -> &'static str {
        self.task().name()
    }
}

/// Why a biped task cannot be built.
#[derive(Debug, thiserror::Error)]
pub enum BipedTaskError {
    #[error(transparent)]
    Config(#[from] biped::BipedConfigError),
    #[error("task.urdf: cannot read {path}: {problem}")]
    Read { path: String, problem: String },
    #[error("task.urdf: {0}")]
    Robot(#[from] RobotError),
    #[error("task.mirrored_legs: {0}")]
    Asymmetric(String),
}

impl BipedTaskError {
    /// The problem without the key, for callers that attach the key themselves.
    pub fn problem(&self) -> String {
        match self {
            BipedTaskError::Read { path, problem } => format!("cannot read {path}: {problem}"),
            BipedTaskError::Config(e) => e.problem.clone(),
            BipedTaskError::Robot(e) => e.to_string(),
            BipedTaskError::Asymmetric(problem) => problem.clone(),
        }
    }
}

/// Reads a URDF file: a regular file (not a FIFO, a device or a folder) of at most
/// [`biped::MAX_URDF_BYTES`], its size checked before anything is read.
pub fn read_urdf(path: &std::path::Path) -> Result<String, BipedTaskError> {
    let fail = |problem: String| BipedTaskError::Read { path: path.display().to_string(), problem };
    let meta = std::fs::metadata(path).map_err(|e| fail(e.to_string()))?;
    if !meta.is_file() {
        return Err(fail("not a regular file".into()));
    }
    if meta.len() > biped::MAX_URDF_BYTES as u64 {
        return Err(fail(format!("{} bytes, more than the {} accepted", meta.len(), biped::MAX_URDF_BYTES)));
    }
    use std::io::Read;
    let mut text = String::new();
    std::fs::File::open(path)
        .and_then(|f| f.take(biped::MAX_URDF_BYTES as u64 + 1).read_to_string(&mut text))
        .map_err(|e| fail(e.to_string()))?;
    Ok(text)
}

/// A biped task: an objective and a simulator.
#[derive(Clone)]
pub struct BipedTask {
    objective: Objective,
    sim: BipedSim,
}

impl BipedTask {
    /// Builds the task from `config.urdf_text`, else the file `config.urdf` (read with
    /// [`read_urdf`]), else the built-in robot.
    pub fn new(objective: Objective, config: BipedConfig) -> Result<BipedTask, BipedTaskError> {
        config.validate("task")?;
        let robot = if !config.urdf_text.is_empty() {
            RobotModel::from_urdf(&config.urdf_text)?
        } else if !config.urdf.is_empty() {
            RobotModel::from_urdf(&read_urdf(std::path::Path::new(&config.urdf))?)?
        } else {
            RobotModel::builtin()
        };
        if config.mirrored_legs
            && let Some(problem) = robot.leg_asymmetry()
        {
            return Err(BipedTaskError::Asymmetric(format!(
                "the legs trade roles, so they must be alike, but {problem}"
            )));
        }
        Ok(BipedTask { objective, sim: BipedSim::new(robot, config) })
    }

    /// The simulator.
    pub fn sim(&self) -> &BipedSim {
        &self.sim
    }

    /// Runs one episode and returns its trajectory (replays record frames).
    pub fn episode(&self, network: &mut Network, seed: u64, options: EpisodeOptions) -> Trajectory {
        run_episode(&self.sim, &mut NetworkController::new(network, self.sim.config()), seed, options)
    }

    /// Scores a trajectory.
    pub fn score(&self, t: &Trajectory) -> Evaluation {
        let c = self.sim.config();
        let mut metrics = fitness::metrics(t);
        // Issue 7's gait: 2 m forward, 3 alternating steps per leg, no fall, the torso
        // within 20 degrees of upright on average.
        let walked = metrics["distance"] >= 2.0
            && metrics["steps_right"] >= 3.0
            && metrics["steps_left"] >= 3.0
            && !t.fell
            && metrics["mean_abs_pitch"] <= WALK_MAX_MEAN_PITCH;
        let (fitness, solved) = match self.objective {
            Objective::Stand => {
                let f = fitness::stand(t, &c.stand);
                (f, !t.fell && f >= 43.5)
            }
            Objective::Walk => (fitness::walk(t, &c.walk), walked),
            Objective::WalkDistance => {
                metrics.insert("upright_distance".into(), fitness::upright_distance(t, &c.walk_distance));
                (fitness::walk_distance(t, &c.walk_distance), walked)
            }
        };
        // A broken simulation scores 0, never NaN.
        let fitness = if fitness.is_finite() && !t.nan_seen { fitness } else { 0.0 };
        Evaluation { fitness, solved, metrics }
    }
}

impl Task for BipedTask {
    fn name(&self) -> &str {
        self.objective.name()
    }

    fn input_names(&self) -> Vec<String> {
        self.sim.config().input_layout().names()
    }

    fn output_names(&self) -> Vec<String> {
        biped::output_names(self.sim.config().clock_rate_output())
    }

    fn evaluate(&self, network: &mut Network, seed: u64) -> Evaluation {
        let t = self.episode(network, seed, EpisodeOptions::default());
        self.score(&t)
    }
}
