//! What makes one episode differ from another: the ground under the robot and the
//! domain randomisation of `[task.perturbation]`, all drawn from the episode seed.
//!
//! Every kind of randomness has its own stream derived from the episode seed, so turning
//! one kind on never changes what another draws: the ground's heights, the body (friction,
//! masses, servos, start pose) and the sensor noise here, the pushes from the episode's
//! main stream (seeded with the episode seed itself, as they always were).
//!
//! The ground has one layout for every episode of up to [`SAME_GROUND_SECONDS`]: the same
//! vertices and so the same mesh, whatever the episode's length. So the first
//! seconds of a longer episode are the shorter episode with the same seed, step for step.

use neatwalk_shared::biped::{BipedConfig, JOINT_NAMES};
use neatwalk_shared::seed::splitmix64;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Salt of the stream that draws friction, masses, servo strengths and the start pose.
const BODY_STREAM: u64 = 0x626f_6479_5f64_6f6d; // "body_dom"
/// Salt of the sensor-noise stream.
const NOISE_STREAM: u64 = 0x7365_6e73_6f72_735f; // "sensors_"
/// Salt of the ground heights' stream.
const GROUND_STREAM: u64 = 0x6772_6f75_6e64_5f7a; // "ground_z"
/// Salt of the stream of the ground's heights behind the start.
const GROUND_BACK_STREAM: u64 = 0x6772_6f75_6e64_5f62; // "ground_b"

/// Episodes up to this long (s) all get a ground of the same layout. The ground must reach
/// past the farthest a robot can go, forward and back (3 m/s is taken as the bound). The
/// height field this ground was once built as placed its vertices from its total length
/// (in f32), so a longer ground moved every vertex, and an evolved gait is sensitive
/// enough to that rounding to fall on a longer episode's ground where it walked on the
/// shorter one's (docs/RESULTS.md); the mesh keeps each vertex where the profile puts it,
/// and one layout keeps the episodes of up to 40 s on the very same ground.
pub const SAME_GROUND_SECONDS: f64 = 40.0;

/// The ground of one episode.
#[derive(Debug, Clone, PartialEq, Default)]
pub enum Ground {
    /// The flat plane `z = 0`.
    #[default]
    Flat,
    /// One continuous, piecewise-linear ground: vertex `i` at `x = start_x + i * spacing`
    /// has height `heights[i]` (m). Built as a single triangle mesh with parry's
    /// internal-edge fix, so nothing catches on the joins between cells.
    Profile { start_x: f64, spacing: f64, heights: Vec<f64> },
}

impl Ground {
    /// The ground's height at `x` (m); beyond the profile's ends, its end heights.
    pub fn height_at(&self, x: f64) -> f64 {
        match self {
            Ground::Flat => 0.0,
            Ground::Profile { start_x, spacing, heights } => {
                let u = ((x - start_x) / spacing).max(0.0);
                let i = (u.floor() as usize).min(heights.len() - 1);
                if i + 1 >= heights.len() {
                    return heights[heights.len() - 1];
                }
                let t = u - i as f64;
                heights[i] + t * (heights[i + 1] - heights[i])
            }
        }
    }

    /// The profile's vertices `(x, z)`, for drawing; empty when flat.
    pub fn vertices(&self) -> Vec<(f64, f64)> {
        match self {
            Ground::Flat => Vec::new(),
            Ground::Profile { start_x, spacing, heights } => {
                heights.iter().enumerate().map(|(i, &h)| (start_x + i as f64 * spacing, h)).collect()
            }
        }
    }
}

/// Everything drawn once at the start of an episode.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeConditions {
    pub ground: Ground,
    /// Factor on the friction of every contact.
    pub friction_scale: f64,
    /// Factor on each link's mass, in `robot.links` order.
    pub mass_scale: Vec<f64>,
    /// Factor on each joint's servo stiffness, in [`JOINT_NAMES`] order.
    pub kp_scale: [f64; 6],
    /// Offsets of the six joint angles and, last, the torso pitch (rad); `None`: the
    /// nominal start pose.
    pub start_pose: Option<[f64; 7]>,
}

impl EpisodeConditions {
    /// The nominal episode: flat ground, every factor 1, the nominal start pose.
    pub fn nominal(links: usize) -> EpisodeConditions {
        EpisodeConditions {
            ground: Ground::Flat,
            friction_scale: 1.0,
            mass_scale: vec![1.0; links],
            kp_scale: [1.0; 6],
            start_pose: None,
        }
    }

    /// Draws the conditions of the episode with this seed.
    pub fn draw(config: &BipedConfig, links: usize, seed: u64) -> EpisodeConditions {
        let p = &config.perturbation;
        let mut c = EpisodeConditions::nominal(links);
        if p.ground_roughness > 0.0 {
            // The ground reaches as far behind the start as ahead: 3 m/s (the bound on
            // how fast a robot goes) over at least SAME_GROUND_SECONDS, each way. A field
            // that ended 1 m behind the start let a robot pushed back fall off its end:
            // a held pose pushed at 30 N s fell 20 times in 100 on a field flat to a
            // nanometre against 4 on the plane, and 5 with the field reaching back
            // (docs/RESULTS.md, "The end of the ground").
            let reach = 3.0 * config.episode_seconds.max(SAME_GROUND_SECONDS);
            let spacing = p.ground_segment;
            // Flat under the feet: from 1 m behind the start to half a metre ahead.
            let (pad_back, pad_ahead) = (-1.0, 0.5 + 1e-9);
            let behind = (reach / spacing).ceil() as usize;
            let ahead = ((reach + 2.0) / spacing).ceil() as usize;
            let rough = |stream: u64| {
                let mut rng = ChaCha8Rng::seed_from_u64(splitmix64(seed ^ stream));
                move |x: f64| {
                    if (pad_back..=pad_ahead).contains(&x) {
                        0.0
                    } else {
                        rng.random_range(-p.ground_roughness..=p.ground_roughness)
                    }
                }
            };
            // Each side drawn outward from the pad on its own stream, so a longer
            // ground starts (from the pad outward) with a shorter one's heights.
            let mut back = rough(GROUND_BACK_STREAM);
            let mut heights: Vec<f64> = (1..=behind).map(|i| back(pad_back - i as f64 * spacing)).collect();
            heights.reverse();
            let mut ahead_height = rough(GROUND_STREAM);
            heights.extend((0..=ahead).map(|i| ahead_height(pad_back + i as f64 * spacing)));
            let start_x = pad_back - behind as f64 * spacing;
            c.ground = Ground::Profile { start_x, spacing, heights };
        }
        let mut body = ChaCha8Rng::seed_from_u64(splitmix64(seed ^ BODY_STREAM));
        let draw = |[lo, hi]: [f64; 2], rng: &mut ChaCha8Rng| if lo < hi { rng.random_range(lo..=hi) } else { lo };
        c.friction_scale = draw(p.friction_scale, &mut body);
        for m in &mut c.mass_scale {
            *m = draw(p.mass_scale, &mut body);
        }
        for k in &mut c.kp_scale {
            *k = draw(p.kp_scale, &mut body);
        }
        if p.start_pose > 0.0 {
            c.start_pose = Some(std::array::from_fn(|_| body.random_range(-p.start_pose..=p.start_pose)));
        }
        debug_assert_eq!(c.kp_scale.len(), JOINT_NAMES.len());
        c
    }
}

/// Gaussian sensor noise: its own stream, one draw per body input per control step.
pub struct SensorNoise {
    rng: ChaCha8Rng,
    sigma: f64,
    /// The second value of the last Box-Muller pair, not yet used.
    spare: Option<f64>,
}

impl SensorNoise {
    /// Noise of standard deviation `sigma` for the episode with this seed (`None` when 0).
    pub fn new(sigma: f64, seed: u64) -> Option<SensorNoise> {
        (sigma > 0.0).then(|| SensorNoise {
            rng: ChaCha8Rng::seed_from_u64(splitmix64(seed ^ NOISE_STREAM)),
            sigma,
            spare: None,
        })
    }

    /// Adds noise to every value.
    pub fn apply(&mut self, inputs: &mut [f64]) {
        for x in inputs {
            *x += self.sigma * self.standard_normal();
        }
    }

    /// A standard normal draw (Box-Muller through libm, so every host draws the same bits).
    fn standard_normal(&mut self) -> f64 {
        if let Some(z) = self.spare.take() {
            return z;
        }
        // u1 in (0, 1]: ln(0) never happens.
        let u1 = 1.0 - self.rng.random::<f64>();
        let u2: f64 = self.rng.random();
        let r = libm::sqrt(-2.0 * libm::log(u1));
        let (s, c) = libm::sincos(2.0 * std::f64::consts::PI * u2);
        self.spare = Some(r * s);
        r * c
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_draw_the_nominal_episode() {
        let c = EpisodeConditions::draw(&BipedConfig::default(), 7, 3);
        assert_eq!(c, EpisodeConditions::nominal(7));
        assert!(SensorNoise::new(0.0, 3).is_none());
    }

    #[test]
    fn every_kind_has_its_own_stream_and_stays_in_its_range() {
        let mut config = BipedConfig::default();
        config.perturbation.mass_scale = [0.8, 1.2];
        let masses = EpisodeConditions::draw(&config, 7, 5);
        assert!(masses.mass_scale.iter().all(|m| (0.8..=1.2).contains(m)));
        assert!(masses.mass_scale.windows(2).any(|w| w[0] != w[1]), "one factor per link");
        config.perturbation.ground_roughness = 0.01;
        config.perturbation.kp_scale = [0.5, 1.5];
        let both = EpisodeConditions::draw(&config, 7, 5);
        // Turning the ground and the servos on does not change the masses drawn.
        assert_eq!(both.mass_scale, masses.mass_scale);
        let Ground::Profile { heights, .. } = &both.ground else { panic!("uneven ground") };
        assert!(heights.iter().all(|h| h.abs() <= 0.01) && heights.iter().any(|&h| h != 0.0));
        assert!(both.kp_scale.iter().all(|k| (0.5..=1.5).contains(k)));
        assert_ne!(both, EpisodeConditions::draw(&config, 7, 6));
    }

    #[test]
    fn episodes_of_any_length_share_the_grounds_layout() {
        let mut config = BipedConfig::default();
        config.perturbation.ground_roughness = 0.01;
        let ground = |seconds: f64| {
            let config = BipedConfig { episode_seconds: seconds, ..config.clone() };
            EpisodeConditions::draw(&config, 7, 9).ground
        };
        // Up to SAME_GROUND_SECONDS: the very same ground, reaching 3 m/s x 40 s ahead
        // and as far behind (a robot pushed back must not walk off its end).
        assert_eq!(ground(8.0), ground(20.0));
        assert_eq!(ground(8.0), ground(SAME_GROUND_SECONDS));
        let Ground::Profile { start_x, spacing, heights } = ground(8.0) else { panic!("uneven ground") };
        assert!(start_x + (heights.len() - 1) as f64 * spacing >= 3.0 * SAME_GROUND_SECONDS);
        assert!(start_x <= -3.0 * SAME_GROUND_SECONDS);
        // Rough behind the start too, flat from 1 m behind it to half a metre ahead.
        let behind = ((-1.0 - start_x) / spacing).round() as usize;
        assert!(heights[..behind].iter().filter(|&&h| h != 0.0).count() > behind / 2);
        assert!(heights[behind..behind + 4].iter().all(|&h| h == 0.0) && heights[behind + 4] != 0.0);
        // Longer: more vertices each way, around the shorter ground's heights.
        let Ground::Profile { start_x: long_start, heights: long, .. } = ground(100.0) else { panic!("uneven ground") };
        let offset = ((start_x - long_start) / spacing).round() as usize;
        assert!(offset > 0 && long.len() > heights.len() + offset);
        assert_eq!(long[offset..offset + heights.len()], heights[..]);
    }

    #[test]
    fn the_profile_is_continuous_and_flat_at_the_start() {
        let g = Ground::Profile { start_x: -1.0, spacing: 0.5, heights: vec![0.0, 0.0, 0.0, 0.0, 0.02, -0.01] };
        assert_eq!(g.height_at(0.0), 0.0);
        assert_eq!(g.height_at(0.5), 0.0);
        assert!((g.height_at(0.75) - 0.01).abs() < 1e-12);
        assert!((g.height_at(1.0) - 0.02).abs() < 1e-12);
        assert!((g.height_at(1.25) - 0.005).abs() < 1e-12);
        assert_eq!(g.height_at(99.0), -0.01);
        assert_eq!(g.vertices()[4], (1.0, 0.02));
    }

    #[test]
    fn sensor_noise_has_the_asked_spread() {
        let mut n = SensorNoise::new(0.1, 1).unwrap();
        let mut v = vec![0.0; 20_000];
        n.apply(&mut v);
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        let sd = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / v.len() as f64).sqrt();
        assert!(mean.abs() < 0.005 && (sd - 0.1).abs() < 0.005, "mean {mean}, sd {sd}");
    }
}
