//! A replay drawn from a real episode: a GIF a browser and a decoder can read.

use neatwalk_eval::controller::HoldController;
use neatwalk_eval::episode::{EpisodeOptions, run_episode};
use neatwalk_eval::robot::RobotModel;
use neatwalk_eval::sim::BipedSim;
use neatwalk_render::replay::write_gif;
use neatwalk_shared::biped::BipedConfig;

fn sim(config: BipedConfig) -> BipedSim {
    BipedSim::new(RobotModel::builtin(), config)
}

#[test]
fn the_replay_is_a_valid_gif_with_one_frame_per_recorded_pose() {
    let s = sim(BipedConfig { episode_seconds: 1.0, ..BipedConfig::default() });
    let t = run_episode(
        &s,
        &mut HoldController([0.0; 6]),
        1,
        EpisodeOptions { frame_every: Some(5), ..Default::default() },
    );
    // 120 steps, a frame every 5 steps, plus the final pose.
    assert_eq!(t.frames.len(), 120 / 5 + 1);
    let mut bytes = Vec::new();
    let written = write_gif(&t, s.robot(), &mut bytes).unwrap();
    assert_eq!(written, t.frames.len());
    assert_eq!(&bytes[..6], b"GIF89a");
    let mut options = gif::DecodeOptions::new();
    options.set_color_output(gif::ColorOutput::Indexed);
    let mut decoder = options.read_info(&bytes[..]).unwrap();
    let mut frames = 0;
    let mut torso_pixels = 0;
    while let Some(frame) = decoder.read_next_frame().unwrap() {
        frames += 1;
        torso_pixels = frame.buffer.iter().filter(|&&p| p == 2).count();
    }
    assert_eq!(frames, t.frames.len());
    assert!(torso_pixels > 100, "the torso is drawn: {torso_pixels} px");
}
