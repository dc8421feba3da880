//! Replays: an episode's link poses drawn as an animated GIF of the side view, the camera
//! following the torso, with time, distance and torso height written in the corner.

use crate::raster::Raster;
use neatwalk_eval::episode::Trajectory;
use neatwalk_eval::robot::RobotModel;
use neatwalk_eval::sim::corners;
use std::io::Write;

/// Image width (px).
pub const WIDTH: u16 = 480;
/// Image height (px).
pub const HEIGHT: u16 = 300;
/// Pixels per metre.
const SCALE: f32 = 140.0;
/// Ground line, px from the top.
const GROUND_Y: f32 = 250.0;

const PALETTE: [u8; 24] = [
    255, 255, 255, // 0 background
    120, 120, 120, // 1 ground
    40, 40, 40, // 2 torso
    30, 90, 200, // 3 right leg
    230, 140, 20, // 4 left leg
    0, 0, 0, // 5 text
    225, 225, 225, // 6 distance marks
    200, 40, 40, // 7 start line
];

/// Colour of each link: torso dark, right chain blue, left chain orange.
fn link_colours(robot: &RobotModel) -> Vec<u8> {
    let mut colour = vec![2u8; robot.links.len()];
    for (i, j) in robot.joints.iter().enumerate() {
        colour[j.child] = if i < 3 { 3 } else { 4 };
    }
    colour
}

/// A frame's caption. The torso's height is there because a robot sitting in a split
/// above the fall height "stands" in every table; the number tells it from a stance.
fn caption(time: f64, distance: f64, torso_z: f64) -> String {
    format!("t={time:.1}s x={distance:.2}m torso z={torso_z:.2}m")
}

/// Draws a trajectory's frames as an animated GIF. Returns the number of frames.
pub fn write_gif(t: &Trajectory, robot: &RobotModel, out: impl Write) -> std::io::Result<usize> {
    let mut encoder = gif::Encoder::new(out, WIDTH, HEIGHT, &PALETTE).map_err(std::io::Error::other)?;
    encoder.set_repeat(gif::Repeat::Infinite).map_err(std::io::Error::other)?;
    let delay = ((f64::from(t.frame_every.max(1)) * t.dt * 100.0).round() as u16).max(2);
    let colours = link_colours(robot);
    // The left leg is drawn first so the right one, nearer the camera, covers it.
    let mut order: Vec<usize> = (0..robot.links.len()).collect();
    order.sort_by_key(|&i| match colours[i] {
        4 => 0,
        3 => 1,
        _ => 2,
    });
    // Centimetre bumps are a pixel or two high: say how uneven the ground is.
    let relief = {
        let v = t.ground.vertices();
        let (lo, hi) = v.iter().fold((0.0f64, 0.0f64), |(lo, hi), &(_, z)| (lo.min(z), hi.max(z)));
        (!v.is_empty()).then(|| format!("ground {:.1} to {:.1}cm", lo * 100.0, hi * 100.0))
    };
    for (k, frame) in t.frames.iter().enumerate() {
        let mut canvas = Raster::new(u32::from(WIDTH), u32::from(HEIGHT));
        let cam = frame[0].x;
        let to_px = |(x, z): (f32, f32)| (f32::from(WIDTH) / 2.0 + (x - cam) * SCALE, GROUND_Y - z * SCALE);
        // Distance marks every 0.5 m, the start line in red.
        let first = ((cam - 2.0) / 0.5).floor() as i32;
        for m in first..first + 10 {
            let x = m as f32 * 0.5;
            let (px, _) = to_px((x, 0.0));
            let colour = if m == 0 { 7 } else { 6 };
            canvas.rect(px as i32, 20, px as i32 + 1, GROUND_Y as i32, colour);
        }
        // The ground: a filled strip under its profile, one column at a time (flat: z = 0).
        for px in 0..i32::from(WIDTH) {
            let x = cam + (px as f32 - f32::from(WIDTH) / 2.0) / SCALE;
            let z = t.ground.height_at(f64::from(x)) as f32;
            let top = (GROUND_Y - z * SCALE).round() as i32;
            canvas.rect(px, top, px + 1, i32::from(HEIGHT), 1);
        }
        for &i in &order {
            let corners = corners(&frame[i], robot.links[i].half_extents, robot.links[i].box_center).map(to_px);
            canvas.polygon(&corners, colours[i]);
        }
        let time = k as f64 * f64::from(t.frame_every) * t.dt;
        let distance = f64::from(frame[0].x) - t.start_x;
        canvas.text(8, 8, &caption(time, distance, f64::from(frame[0].z)), 2, 5);
        if let Some(relief) = &relief {
            canvas.text(8, 24, relief, 2, 5);
        }
        let mut f = gif::Frame::from_indexed_pixels(WIDTH, HEIGHT, canvas.pixels, None);
        f.delay = delay;
        encoder.write_frame(&f).map_err(std::io::Error::other)?;
    }
    Ok(t.frames.len())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_caption_gives_time_distance_and_torso_height_and_fits_the_frame() {
        let c = caption(4.5, -0.104, 0.618);
        assert_eq!(c, "t=4.5s x=-0.10m torso z=0.62m");
        let mut canvas = Raster::new(u32::from(WIDTH), u32::from(HEIGHT));
        let width = canvas.text(8, 8, &caption(20.0, -12.345, 1.07), 2, 5);
        assert!(8 + width < i32::from(WIDTH), "a long caption is {width} px wide");
    }
}
