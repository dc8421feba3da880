//! An indexed-colour pixel buffer with the few shapes our pictures need: rectangles,
//! convex polygons, lines, and text in a built-in 3x5 font (upper case, digits and a
//! little punctuation; lower case is drawn as upper case). GIF replays and PNG charts
//! draw with it, so neither needs a font file or a graphics stack.

/// An indexed-colour image: one palette index per pixel, row by row.
pub struct Raster {
    pub width: u32,
    pub height: u32,
    pub pixels: Vec<u8>,
}

/// Width of one character cell of [`Raster::text`] at scale 1 (px).
pub const CHAR_WIDTH: i32 = 4;

impl Raster {
    /// A raster filled with colour 0.
    pub fn new(width: u32, height: u32) -> Raster {
        Raster { width, height, pixels: vec![0; width as usize * height as usize] }
    }

    pub fn set(&mut self, x: i32, y: i32, c: u8) {
        if x >= 0 && y >= 0 && (x as u32) < self.width && (y as u32) < self.height {
            self.pixels[y as usize * self.width as usize + x as usize] = c;
        }
    }

    /// Fills `[x0, x1) x [y0, y1)`.
    pub fn rect(&mut self, x0: i32, y0: i32, x1: i32, y1: i32, c: u8) {
        for y in y0.max(0)..y1.min(self.height as i32) {
            for x in x0.max(0)..x1.min(self.width as i32) {
                self.set(x, y, c);
            }
        }
    }

    /// Fills a convex polygon (scanline over its edges).
    pub fn polygon(&mut self, pts: &[(f32, f32)], c: u8) {
        let ymin = pts.iter().map(|p| p.1).fold(f32::INFINITY, f32::min).floor().max(0.0) as i32;
        let ymax = pts.iter().map(|p| p.1).fold(f32::NEG_INFINITY, f32::max).ceil().min(self.height as f32) as i32;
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

    /// A line `width` px thick from `(x0, y0)` to `(x1, y1)`.
    pub fn line(&mut self, (x0, y0): (f32, f32), (x1, y1): (f32, f32), width: f32, c: u8) {
        let steps = (x1 - x0).abs().max((y1 - y0).abs()).ceil().max(1.0) as i32;
        let r = (width / 2.0).max(0.5);
        for k in 0..=steps {
            let t = k as f32 / steps as f32;
            let (x, y) = (x0 + (x1 - x0) * t, y0 + (y1 - y0) * t);
            self.rect(
                (x - r).round() as i32,
                (y - r).round() as i32,
                (x + r).round() as i32,
                (y + r).round() as i32,
                c,
            );
        }
    }

    /// Writes text with the 3x5 font, each font pixel `scale` px square; `x, y` is the
    /// top left corner. Returns the width written (px).
    pub fn text(&mut self, x: i32, y: i32, s: &str, scale: i32, c: u8) -> i32 {
        let mut cx = x;
        for ch in s.chars() {
            for (row, bits) in glyph(ch).iter().enumerate() {
                for col in 0..3 {
                    if bits & (0b100 >> col) != 0 {
                        let (px, py) = (cx + col * scale, y + row as i32 * scale);
                        self.rect(px, py, px + scale, py + scale, c);
                    }
                }
            }
            cx += CHAR_WIDTH * scale;
        }
        cx - x
    }
}

/// A 3x5 glyph, one row per entry, high bit on the left.
fn glyph(c: char) -> [u8; 5] {
    match c.to_ascii_uppercase() {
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
        'A' => [2, 5, 7, 5, 5],
        'B' => [6, 5, 6, 5, 6],
        'C' => [3, 4, 4, 4, 3],
        'D' => [6, 5, 5, 5, 6],
        'E' => [7, 4, 6, 4, 7],
        'F' => [7, 4, 6, 4, 4],
        'G' => [3, 4, 5, 5, 3],
        'H' => [5, 5, 7, 5, 5],
        'I' => [7, 2, 2, 2, 7],
        'J' => [1, 1, 1, 5, 2],
        'K' => [5, 5, 6, 5, 5],
        'L' => [4, 4, 4, 4, 7],
        'M' => [5, 7, 7, 5, 5],
        'N' => [6, 5, 5, 5, 5],
        'O' => [2, 5, 5, 5, 2],
        'P' => [6, 5, 6, 4, 4],
        'Q' => [2, 5, 5, 6, 3],
        'R' => [6, 5, 6, 5, 5],
        'S' => [3, 4, 2, 1, 6],
        'T' => [7, 2, 2, 2, 2],
        'U' => [5, 5, 5, 5, 7],
        'V' => [5, 5, 5, 5, 2],
        'W' => [5, 5, 7, 7, 5],
        'X' => [5, 5, 2, 5, 5],
        'Y' => [5, 5, 2, 2, 2],
        'Z' => [7, 1, 2, 4, 7],
        '.' => [0, 0, 0, 0, 2],
        ',' => [0, 0, 0, 2, 4],
        ':' => [0, 2, 0, 2, 0],
        '-' => [0, 0, 7, 0, 0],
        '+' => [0, 2, 7, 2, 0],
        '=' => [0, 7, 0, 7, 0],
        '/' => [1, 1, 2, 4, 4],
        '(' => [1, 2, 2, 2, 1],
        ')' => [4, 2, 2, 2, 4],
        '%' => [5, 1, 2, 4, 5],
        '_' => [0, 0, 0, 0, 7],
        _ => [0; 5],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shapes_stay_inside_the_raster() {
        let mut r = Raster::new(20, 10);
        r.rect(-5, -5, 100, 100, 1);
        assert!(r.pixels.iter().all(|&p| p == 1));
        r.line((-10.0, 5.0), (30.0, 5.0), 1.0, 2);
        assert!((0..20).all(|x| r.pixels[5 * 20 + x] == 2));
        let w = r.text(0, 0, "Ab1", 1, 3);
        assert_eq!(w, 3 * CHAR_WIDTH);
        // 'A' and 'a' are one glyph; its top row is the middle pixel only.
        assert_eq!(&r.pixels[0..3], &[1, 3, 1]);
    }
}
