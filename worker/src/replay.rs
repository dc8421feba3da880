//! Replays: an episode's link poses drawn as an animated GIF of the side view, the camera
//! following the torso, with time and distance written in the corner.

use crate::episode::Trajectory;
use crate::robot::RobotModel;
use crate::sim::LinkPose;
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

/// Draws one frame into an indexed-colour buffer.
struct Canvas {
    pixels: Vec<u8>,
}

impl Canvas {
    fn new() -> Canvas {
        Canvas { pixels: vec![0; WIDTH as usize * HEIGHT as usize] }
    }

    fn set(&mut self, x: i32, y: i32, c: u8) {
        if x >= 0 && y >= 0 && x < i32::from(WIDTH) && y < i32::from(HEIGHT) {
            self.pixels[y as usize * WIDTH as usize + x as usize] = c;
        }
    }

    fn rect(&mut self, x0: i32, y0: i32, x1: i32, y1: i32, c: u8) {
        for y in y0..y1 {
            for x in x0..x1 {
                self.set(x, y, c);
            }
        }
    }

    /// Fills a convex polygon (scanline over its edges).
    fn polygon(&mut self, pts: &[(f32, f32)], c: u8) {
        let ymin = pts.iter().map(|p| p.1).fold(f32::INFINITY, f32::min).floor().max(0.0) as i32;
        let ymax = pts.iter().map(|p| p.1).fold(f32::NEG_INFINITY, f32::max).ceil().min(f32::from(HEIGHT)) as i32;
        for y in ymin..ymax {
            let yc = y as f32 + 0.5;
            let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
            for i in 0..pts.len() {
                let (a, b) = (pts[i], pts[(i + 1) % pts.len()]);
                if (a.1 <= yc && b.1 > yc) || (b.1 <= yc && a.1 > yc) {
                    let x = a.0 + (yc - a.1) / (b.1 - a.1) * (b.0 - a.0);
                    lo = lo.min(x);
                    hi = hi.max(x);
                }
            }
            if lo <= hi {
                for x in lo.round() as i32..hi.round() as i32 {
                    self.set(x, y, c);
                }
            }
        }
    }

    /// Writes text with the built-in 3x5 font, scaled by 2.
    fn text(&mut self, x: i32, y: i32, s: &str, c: u8) {
        let mut cx = x;
        for ch in s.chars() {
            let glyph = glyph(ch);
            for (row, bits) in glyph.iter().enumerate() {
                for col in 0..3 {
                    if bits & (0b100 >> col) != 0 {
                        self.rect(cx + col * 2, y + row as i32 * 2, cx + col * 2 + 2, y + row as i32 * 2 + 2, c);
                    }
                }
            }
            cx += 8;
        }
    }
}

/// A 3x5 glyph, one row per entry, high bit on the left.
fn glyph(c: char) -> [u8; 5] {
    match c {
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [7, 1, 7, 4, 7],
        '3' => [7, 1, 7, 1, 7],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 7, 1, 7],
        '6' => [7, 4, 7, 5, 7],
        '7' => [7, 1, 1, 1, 1],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 7],
        '.' => [0, 0, 0, 0, 2],
        '-' => [0, 0, 7, 0, 0],
        '=' => [0, 7, 0, 7, 0],
        't' => [2, 7, 2, 2, 3],
        's' => [0, 3, 6, 1, 6],
        'x' => [0, 5, 2, 5, 0],
        'm' => [0, 7, 7, 5, 5],
        _ => [0; 5],
    }
}

/// World corners of a link's box, in the side view `(x, z)`.
fn box_corners(pose: &LinkPose, half: [f64; 3], center: [f64; 3]) -> [(f32, f32); 4] {
    let (s, c) = pose.pitch.sin_cos();
    let (hx, hz) = (half[0] as f32, half[2] as f32);
    let (cx, cz) = (center[0] as f32, center[2] as f32);
    [(-hx, -hz), (hx, -hz), (hx, hz), (-hx, hz)].map(|(px, pz)| {
        let (lx, lz) = (cx + px, cz + pz);
        (pose.x + c * lx - s * lz, pose.z + s * lx + c * lz)
    })
}

/// Colour of each link: torso dark, right chain blue, left chain orange.
fn link_colours(robot: &RobotModel) -> Vec<u8> {
    let mut colour = vec![2u8; robot.links.len()];
    for (i, j) in robot.joints.iter().enumerate() {
        colour[j.child] = if i < 3 { 3 } else { 4 };
    }
    colour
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
    for (k, frame) in t.frames.iter().enumerate() {
        let mut canvas = Canvas::new();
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
        canvas.rect(0, GROUND_Y as i32, i32::from(WIDTH), i32::from(HEIGHT), 1);
        for &i in &order {
            let corners = box_corners(&frame[i], robot.links[i].half_extents, robot.links[i].box_center).map(to_px);
            canvas.polygon(&corners, colours[i]);
        }
        let time = k as f64 * f64::from(t.frame_every) * t.dt;
        let distance = f64::from(frame[0].x) - t.start_x;
        canvas.text(8, 8, &format!("t={time:.1}s x={distance:.2}m"), 5);
        let mut f = gif::Frame::from_indexed_pixels(WIDTH, HEIGHT, canvas.pixels, None);
        f.delay = delay;
        encoder.write_frame(&f).map_err(std::io::Error::other)?;
    }
    Ok(t.frames.len())
}
