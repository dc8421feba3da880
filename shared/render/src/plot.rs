//! Plots as self-contained SVG (written by hand: a few lines of markup beat a plotting
//! crate's compile time for two line charts), and the line chart also as a PNG drawn
//! with the worker's `Raster` (for viewers and documents that do not show SVG).
//!
//! Every curve carries its data in a `data-values` attribute, so tests (and anyone) can
//! check that what is drawn is what the stats say.

use std::fmt::Write as _;

/// One curve.
pub struct Series<'a> {
    pub name: &'a str,
    pub colour: &'a str,
    pub values: Vec<f64>,
}

const W: f64 = 720.0;
const H: f64 = 420.0;
const LEFT: f64 = 70.0;
const RIGHT: f64 = 150.0;
const TOP: f64 = 40.0;
const BOTTOM: f64 = 50.0;

fn escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

/// A line chart of `series` against generation, with axes, ticks and a legend (in the
/// same order and colours as the curves).
pub fn line_chart(title: &str, y_label: &str, series: &[Series]) -> String {
    let scale = ChartScale::of(series);
    let n = scale.n;
    let (x, y) = (|i| scale.x(i), |v| scale.y(v));
    let mut svg = String::new();
    let _ = write!(
        svg,
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{W}\" height=\"{H}\" viewBox=\"0 0 {W} {H}\" font-family=\"sans-serif\" font-size=\"12\">\n\
         <rect width=\"{W}\" height=\"{H}\" fill=\"white\"/>\n\
         <text x=\"{}\" y=\"22\" font-size=\"15\" text-anchor=\"middle\">{}</text>\n",
        (LEFT + W - RIGHT) / 2.0,
        escape(title)
    );
    svg_ticks(&mut svg, &scale.ticks, scale.step, n, x, y);
    let _ = writeln!(
        svg,
        "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">generation</text>\n<text x=\"16\" y=\"{}\" transform=\"rotate(-90 16 {})\" text-anchor=\"middle\">{}</text>",
        (LEFT + W - RIGHT) / 2.0,
        H - 12.0,
        H / 2.0,
        H / 2.0,
        escape(y_label)
    );
    let _ = writeln!(
        svg,
        "<rect x=\"{LEFT}\" y=\"{TOP}\" width=\"{}\" height=\"{}\" fill=\"none\" stroke=\"#444\"/>",
        W - LEFT - RIGHT,
        H - TOP - BOTTOM
    );
    for (k, s) in series.iter().enumerate() {
        let points: Vec<String> = s
            .values
            .iter()
            .enumerate()
            .filter(|(_, v)| v.is_finite())
            .map(|(i, v)| format!("{:.2},{:.2}", x(i), y(*v)))
            .collect();
        let values: Vec<String> = s.values.iter().map(|v| format!("{v:?}")).collect();
        let _ = writeln!(
            svg,
            "<polyline class=\"series\" data-name=\"{}\" data-values=\"{}\" points=\"{}\" fill=\"none\" stroke=\"{}\" stroke-width=\"2\"/>",
            escape(s.name),
            values.join(" "),
            points.join(" "),
            s.colour
        );
        let ly = TOP + 10.0 + 20.0 * k as f64;
        let _ = writeln!(
            svg,
            "<line x1=\"{}\" x2=\"{}\" y1=\"{ly}\" y2=\"{ly}\" stroke=\"{}\" stroke-width=\"3\"/><text x=\"{}\" y=\"{}\">{}</text>",
            W - RIGHT + 12.0,
            W - RIGHT + 36.0,
            s.colour,
            W - RIGHT + 42.0,
            ly + 4.0,
            escape(s.name)
        );
    }
    svg.push_str("</svg>\n");
    svg
}

/// The generations and value range a line chart spans, and where they land on the
/// canvas: one scale for the SVG and the PNG, so both draw the same chart.
struct ChartScale {
    n: usize,
    lo: f64,
    hi: f64,
    /// Round values from `lo` to `hi` (the axis spans exactly the ticks), and their step.
    ticks: Vec<f64>,
    step: f64,
}

impl ChartScale {
    /// The span of `series` (a flat or empty chart gets a unit range).
    fn of(series: &[Series]) -> ChartScale {
        let n = series.iter().map(|s| s.values.len()).max().unwrap_or(0).max(1);
        let finite = series.iter().flat_map(|s| s.values.iter().copied()).filter(|v| v.is_finite());
        let (mut lo, mut hi) = finite.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
        if !lo.is_finite() {
            (lo, hi) = (0.0, 1.0);
        }
        if hi - lo < 1e-12 {
            hi = lo + 1.0;
        }
        let (ticks, step) = nice_ticks(lo, hi, 5);
        let (lo, hi) = (ticks[0], ticks[ticks.len() - 1]);
        ChartScale { n, lo, hi, ticks, step }
    }

    /// Canvas x of generation `i`.
    fn x(&self, i: usize) -> f64 {
        LEFT + (W - LEFT - RIGHT) * if self.n > 1 { i as f64 / (self.n - 1) as f64 } else { 0.5 }
    }

    /// Canvas y of value `v`.
    fn y(&self, v: f64) -> f64 {
        TOP + (H - TOP - BOTTOM) * (1.0 - (v - self.lo) / (self.hi - self.lo))
    }
}

/// `#rrggbb` of a hue (degrees), saturation and lightness (0..1): written out, since SVG
/// 1.1 viewers need not read `hsl()`.
fn hsl_hex(hue: f64, saturation: f64, lightness: f64) -> String {
    let c = (1.0 - (2.0 * lightness - 1.0).abs()) * saturation;
    let h = hue / 60.0;
    let x = c * (1.0 - (h % 2.0 - 1.0).abs());
    let (r, g, b) = match h as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = lightness - c / 2.0;
    let byte = |v: f64| ((v + m) * 255.0).round().clamp(0.0, 255.0) as u8;
    format!("#{:02x}{:02x}{:02x}", byte(r), byte(g), byte(b))
}

/// `#rgb` or `#rrggbb` as bytes (black for anything else).
fn rgb(colour: &str) -> [u8; 3] {
    let hex = colour.trim_start_matches('#');
    let digit = |i: usize, len: usize| u8::from_str_radix(hex.get(i..i + len).unwrap_or("0"), 16).unwrap_or(0);
    match hex.len() {
        3 => [digit(0, 1) * 17, digit(1, 1) * 17, digit(2, 1) * 17],
        6 => [digit(0, 2), digit(2, 2), digit(4, 2)],
        _ => [0, 0, 0],
    }
}

/// The same chart as [`line_chart`], same layout and colours, as PNG bytes.
pub fn line_chart_png(title: &str, y_label: &str, series: &[Series]) -> Vec<u8> {
    use crate::raster::{CHAR_WIDTH, Raster};
    const GRID: u8 = 1;
    const FRAME: u8 = 2;
    const TEXT: u8 = 3;
    let scale = ChartScale::of(series);
    let n = scale.n;
    let (x, y) = (|i| scale.x(i) as f32, |v| scale.y(v) as f32);
    let mut r = Raster::new(W as u32, H as u32); // colour 0: the white background
    let text_width = |s: &str, scale: i32| s.chars().count() as i32 * CHAR_WIDTH * scale;
    // A long experiment name gets the small font rather than running off the image.
    let title_scale = if text_width(title, 2) <= W as i32 - 20 { 2 } else { 1 };
    let title_x = (((LEFT + W - RIGHT) / 2.0) as i32 - text_width(title, title_scale) / 2).max(4);
    r.text(title_x, 12, title, title_scale, TEXT);
    r.text(8, 12, y_label, 2, TEXT);
    for &v in &scale.ticks {
        r.line((LEFT as f32, y(v)), ((W - RIGHT) as f32, y(v)), 1.0, GRID);
        let label = format_tick(v, scale.step);
        r.text(LEFT as i32 - 6 - text_width(&label, 2), y(v) as i32 - 5, &label, 2, TEXT);
    }
    for g in generation_ticks(n) {
        let label = g.to_string();
        r.text(x(g) as i32 - text_width(&label, 2) / 2, (H - BOTTOM) as i32 + 8, &label, 2, TEXT);
    }
    r.text(((LEFT + W - RIGHT) / 2.0) as i32 - text_width("generation", 2) / 2, H as i32 - 20, "generation", 2, TEXT);
    let (x0, y0, x1, y1) = (LEFT as f32, TOP as f32, (W - RIGHT) as f32, (H - BOTTOM) as f32);
    for (a, b) in [((x0, y0), (x1, y0)), ((x1, y0), (x1, y1)), ((x1, y1), (x0, y1)), ((x0, y1), (x0, y0))] {
        r.line(a, b, 1.0, FRAME);
    }
    let mut palette = vec![255, 255, 255, 221, 221, 221, 68, 68, 68, 0, 0, 0];
    for (k, s) in series.iter().enumerate() {
        let c = 4 + k.min(251) as u8;
        palette.extend(rgb(s.colour));
        let points: Vec<(f32, f32)> =
            s.values.iter().enumerate().filter(|(_, v)| v.is_finite()).map(|(i, v)| (x(i), y(*v))).collect();
        for w in points.windows(2) {
            r.line(w[0], w[1], 2.0, c);
        }
        if let [only] = points[..] {
            r.line(only, only, 3.0, c);
        }
        let ly = (TOP + 10.0 + 20.0 * k as f64) as f32;
        r.line(((W - RIGHT + 12.0) as f32, ly), ((W - RIGHT + 36.0) as f32, ly), 3.0, c);
        r.text((W - RIGHT + 42.0) as i32, ly as i32 - 5, s.name, 2, TEXT);
    }
    let mut bytes = Vec::new();
    let mut encoder = png::Encoder::new(&mut bytes, r.width, r.height);
    encoder.set_color(png::ColorType::Indexed);
    encoder.set_depth(png::BitDepth::Eight);
    encoder.set_palette(palette);
    let mut writer = encoder.write_header().expect("PNG header into memory");
    writer.write_image_data(&r.pixels).expect("PNG data into memory");
    writer.finish().expect("PNG end into memory");
    bytes
}

/// Round tick values covering `[lo, hi]`: about `target` steps of 1, 2 or 5 times a power
/// of ten (Heckbert's "nice numbers"), from the last multiple of the step at or below `lo`
/// to the first at or above `hi`. Each value is `k * step` for an integer `k`, so 0.3
/// is not printed as 0.30000000000000004.
pub fn nice_ticks(lo: f64, hi: f64, target: usize) -> (Vec<f64>, f64) {
    let raw = (hi - lo).max(1e-12) / target.max(1) as f64;
    let magnitude = 10f64.powf(raw.log10().floor());
    let step = magnitude
        * match raw / magnitude {
            n if n < 1.5 => 1.0,
            n if n < 3.0 => 2.0,
            n if n < 7.0 => 5.0,
            _ => 10.0,
        };
    let (first, last) = ((lo / step).floor() as i64, (hi / step).ceil() as i64);
    ((first..=last).map(|k| k as f64 * step).collect(), step)
}

/// Value grid lines with their labels, and generation labels, of a chart whose canvas
/// positions are `x` (generation) and `y` (value).
fn svg_ticks(svg: &mut String, ticks: &[f64], step: f64, n: usize, x: impl Fn(usize) -> f64, y: impl Fn(f64) -> f64) {
    for &v in ticks {
        let _ = writeln!(
            svg,
            "<line x1=\"{LEFT}\" x2=\"{}\" y1=\"{y0:.1}\" y2=\"{y0:.1}\" stroke=\"#ddd\"/><text x=\"{}\" y=\"{:.1}\" text-anchor=\"end\">{}</text>",
            W - RIGHT,
            LEFT - 6.0,
            y(v) + 4.0,
            format_tick(v, step),
            y0 = y(v)
        );
    }
    for g in generation_ticks(n) {
        let _ = writeln!(svg, "<text x=\"{:.1}\" y=\"{}\" text-anchor=\"middle\">{g}</text>", x(g), H - BOTTOM + 18.0);
    }
}

/// A tick label with as many decimals as the step needs (none for 5, one for 0.5).
fn format_tick(v: f64, step: f64) -> String {
    if v == 0.0 {
        return "0".to_string(); // not "0.0", nor "-0"
    }
    let decimals = (-step.log10().floor()).max(0.0) as usize;
    format!("{v:.decimals$}")
}

/// Generation ticks: round steps (at least 1) within `0..n`.
fn generation_ticks(n: usize) -> Vec<usize> {
    let (ticks, _) = nice_ticks(0.0, (n.max(2) - 1) as f64, 8);
    let step = ticks.get(1).copied().unwrap_or(1.0).max(1.0) as usize;
    (0..n).step_by(step).collect()
}

/// The genome drawn in layers (Figure 2.4b of the report): inputs on the left with their
/// names, outputs on the right, hidden nodes in columns by depth; enabled genes solid,
/// disabled dashed; red for positive weights, blue for negative, width by |weight|.
pub fn network(genome: &neatwalk_shared::Genome, input_names: &[String], output_names: &[String]) -> String {
    use neatwalk_shared::NodeKind;
    let ids: Vec<u32> = genome.nodes.iter().map(|n| n.id.0).collect();
    let index = |id: u32| ids.binary_search(&id).ok();
    // Recurrent genes (closing a cycle, self loops included) are the back edges of a
    // depth-first walk in id order; the others form an acyclic graph that sets the columns.
    let recurrent = recurrent_genes(genome);
    // Depth: longest path of forward genes from an input.
    let mut depth = vec![0usize; ids.len()];
    for _ in 0..ids.len() {
        let mut changed = false;
        for (c, _) in genome.connections.iter().zip(&recurrent).filter(|(c, back)| c.enabled && !**back) {
            if let (Some(a), Some(b)) = (index(c.input.0), index(c.output.0))
                && depth[b] < depth[a] + 1
            {
                depth[b] = depth[a] + 1;
                changed = true;
            }
        }
        if !changed {
            break;
        }
    }
    // A hidden node reached by no forward gene (fed only by disabled or recurrent genes)
    // has depth 0: it still gets a hidden column, between the inputs and the outputs.
    let hidden_depth =
        genome.nodes.iter().zip(&depth).filter(|(n, _)| n.kind == NodeKind::Hidden).map(|(_, d)| (*d).max(1)).max();
    let columns = hidden_depth.unwrap_or(0) + 1;
    let column = |i: usize| match genome.nodes[i].kind {
        NodeKind::Input => 0,
        NodeKind::Output => columns,
        NodeKind::Hidden => depth[i].clamp(1, columns - 1),
    };
    let mut per_column = vec![0usize; columns + 1];
    let mut slot = vec![0usize; ids.len()];
    for i in 0..ids.len() {
        slot[i] = per_column[column(i)];
        per_column[column(i)] += 1;
    }
    let rows = per_column.iter().copied().max().unwrap_or(1).max(1);
    // Room above and below the nodes for the arcs of long genes, and for the legend.
    // At least 110 px between columns, and 360 px from inputs to outputs, so that a network
    // without hidden nodes (often 90 genes) is not drawn in a sliver.
    let spacing = (360.0 / columns as f64).max(110.0);
    let (w, h) = (300.0 + spacing * columns as f64, 110.0 + 28.0 * rows as f64);
    let pos = |i: usize| {
        let c = column(i);
        let n = per_column[c].max(1) as f64;
        // A column of one hidden node sits a little off the middle, alternately up and
        // down, so that a chain does not lie on the line of the input and output it joins.
        let stagger = if genome.nodes[i].kind == NodeKind::Hidden && per_column[c] == 1 {
            if c % 2 == 0 { -12.0 } else { 12.0 }
        } else {
            0.0
        };
        (150.0 + spacing * c as f64, 40.0 + (h - 110.0) * (slot[i] as f64 + 0.5) / n + stagger)
    };
    let max_w = genome.connections.iter().map(|c| c.weight.abs()).fold(1e-9, f64::max);
    let mut svg = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\" font-family=\"sans-serif\" font-size=\"11\">\n<rect width=\"{w}\" height=\"{h}\" fill=\"white\"/>\n"
    );
    if recurrent.contains(&true) {
        svg.push_str("<defs><marker id=\"back\" viewBox=\"0 0 10 10\" refX=\"9\" refY=\"5\" markerUnits=\"userSpaceOnUse\" markerWidth=\"9\" markerHeight=\"9\" orient=\"auto-start-reverse\"><path d=\"M0,0 L10,5 L0,10 z\" fill=\"#7d3c98\"/></marker></defs>\n");
    }
    for (k, c) in genome.connections.iter().enumerate() {
        let (Some(a), Some(b)) = (index(c.input.0), index(c.output.0)) else { continue };
        let ((x1, y1), (x2, y2)) = (pos(a), pos(b));
        let colour = if c.weight >= 0.0 { "#c0392b" } else { "#2471a3" };
        let dash = if c.enabled { "" } else { " stroke-dasharray=\"4 3\" opacity=\"0.5\"" };
        if recurrent[k] {
            // A gene back to an earlier column (or a self loop) is an arrowed arc that
            // leaves its node upwards and returns from above, so it cannot be read as a
            // forward gene.
            let width = 0.5 + 3.0 * c.weight.abs() / max_w;
            let d = if a == b {
                // Up and to the left, clear of the id printed above the node.
                format!(
                    "M{:.1},{y1:.1} C{:.1},{:.1} {:.1},{:.1} {:.1},{:.1}",
                    x1 - 7.0,
                    x1 - 36.0,
                    y1 - 6.0,
                    x1 - 26.0,
                    y1 - 32.0,
                    x1 - 4.0,
                    y1 - 6.0
                )
            } else {
                let lift = 30.0 + 16.0 * column(a).abs_diff(column(b)) as f64;
                let top = (y1.min(y2) - lift).max(2.0);
                // It lands to the right of the target's id.
                format!(
                    "M{x1:.1},{:.1} C{x1:.1},{top:.1} {:.1},{top:.1} {:.1},{:.1}",
                    y1 - 7.0,
                    x2 + 8.0,
                    x2 + 5.0,
                    y2 - 5.0
                )
            };
            let _ = writeln!(
                svg,
                "<path class=\"gene recurrent\" data-innovation=\"{}\" data-enabled=\"{}\" d=\"{d}\" fill=\"none\" stroke=\"{colour}\" stroke-width=\"{width:.2}\" marker-end=\"url(#back)\"{dash}/>",
                c.innovation, c.enabled
            );
            continue;
        }
        // A gene that skips columns is an arc, bent by its span (up for even innovations,
        // down for odd), so it never lies on top of the chain it skips; a gene between
        // neighbouring columns is straight.
        let span = column(b).abs_diff(column(a));
        let bend = if span > 1 { 14.0 * span as f64 * if c.innovation % 2 == 0 { -1.0 } else { 1.0 } } else { 0.0 };
        let (cx, cy) = ((x1 + x2) / 2.0, (y1 + y2) / 2.0 + bend);
        let _ = writeln!(
            svg,
            "<path class=\"gene\" data-innovation=\"{}\" data-enabled=\"{}\" d=\"M{x1:.1},{y1:.1} Q{cx:.1},{cy:.1} {x2:.1},{y2:.1}\" fill=\"none\" stroke=\"{colour}\" stroke-width=\"{:.2}\"{dash}/>",
            c.innovation,
            c.enabled,
            0.5 + 3.0 * c.weight.abs() / max_w
        );
    }
    for (i, n) in genome.nodes.iter().enumerate() {
        let (x, y) = pos(i);
        let fill = match n.kind {
            NodeKind::Input => "#eeeeee",
            NodeKind::Output => "#fdebd0",
            NodeKind::Hidden => "#d5f5e3",
        };
        let _ = writeln!(
            svg,
            "<circle class=\"node\" data-id=\"{}\" cx=\"{x:.1}\" cy=\"{y:.1}\" r=\"7\" fill=\"{fill}\" stroke=\"#333\"/>",
            n.id.0
        );
        let label = match n.kind {
            NodeKind::Input => input_names.get(i).cloned(),
            NodeKind::Output => output_names.get(n.id.0 as usize - genome.num_inputs as usize).cloned(),
            NodeKind::Hidden => Some(n.id.0.to_string()),
        };
        if let Some(label) = label {
            // Inputs are named on the left, outputs on the right, hidden nodes by id above.
            let (anchor, dx, dy) = match n.kind {
                NodeKind::Input => ("end", -11.0, 4.0),
                NodeKind::Output => ("start", 11.0, 4.0),
                NodeKind::Hidden => ("middle", 0.0, -10.0),
            };
            let _ = writeln!(
                svg,
                "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"{anchor}\">{}</text>",
                x + dx,
                y + dy,
                escape(&label)
            );
        }
    }
    let ly = h - 14.0;
    let _ = writeln!(
        svg,
        "<g class=\"legend\" font-size=\"10\"><line x1=\"10\" x2=\"30\" y1=\"{ly}\" y2=\"{ly}\" stroke=\"#c0392b\" stroke-width=\"2\"/><text x=\"34\" y=\"{}\">positive weight</text>\
         <line x1=\"120\" x2=\"140\" y1=\"{ly}\" y2=\"{ly}\" stroke=\"#2471a3\" stroke-width=\"2\"/><text x=\"144\" y=\"{}\">negative</text>\
         <line x1=\"200\" x2=\"220\" y1=\"{ly}\" y2=\"{ly}\" stroke=\"#555\" stroke-width=\"2\" stroke-dasharray=\"4 3\" opacity=\"0.5\"/><text x=\"224\" y=\"{}\">disabled; width: |weight| (max {max_w:.2}); hidden nodes by id</text></g>",
        ly + 3.0,
        ly + 3.0,
        ly + 3.0
    );
    if recurrent.contains(&true) {
        let ly2 = ly - 16.0;
        let _ = writeln!(
            svg,
            "<g class=\"legend\" font-size=\"10\"><path d=\"M10,{ly2} C10,{} 30,{} 30,{ly2}\" fill=\"none\" stroke=\"#555\" stroke-width=\"1.5\" marker-end=\"url(#back)\"/><text x=\"36\" y=\"{}\">recurrent gene (read one step later): an arrowed arc over the nodes</text></g>",
            ly2 - 12.0,
            ly2 - 12.0,
            ly2 + 1.0,
        );
    }
    svg.push_str("</svg>\n");
    svg
}

/// Which genes are recurrent: those closing a cycle of enabled genes (self loops
/// included), found as the back edges of a depth-first walk that starts from the nodes in
/// id order and follows genes in innovation order, and every gene leaving an output
/// (feedback, which only a recurrent genome holds). A feed-forward genome has none.
fn recurrent_genes(genome: &neatwalk_shared::Genome) -> Vec<bool> {
    let n = genome.nodes.len();
    let index = |id: neatwalk_shared::NodeId| genome.node_index(id);
    // A gene leaving an output is feedback whatever the walk would meet (marked below):
    // kept out of the walk, it cannot turn a forward gene into a back edge.
    let outputs = genome.num_inputs..genome.num_inputs + genome.num_outputs;
    let mut outgoing: Vec<Vec<(usize, usize)>> = vec![Vec::new(); n];
    for (k, c) in genome.connections.iter().enumerate().filter(|(_, c)| c.enabled && !outputs.contains(&c.input.0)) {
        if let (Some(a), Some(b)) = (index(c.input), index(c.output)) {
            outgoing[a].push((k, b));
        }
    }
    let mut back = vec![false; genome.connections.len()];
    // 0: unvisited, 1: on the stack, 2: done.
    let mut state = vec![0u8; n];
    for root in 0..n {
        if state[root] != 0 {
            continue;
        }
        state[root] = 1;
        let mut stack = vec![(root, 0usize)];
        while let Some(&mut (node, ref mut next)) = stack.last_mut() {
            if let Some(&(k, to)) = outgoing[node].get(*next) {
                *next += 1;
                match state[to] {
                    0 => {
                        state[to] = 1;
                        stack.push((to, 0));
                    }
                    1 => back[k] = true,
                    _ => {}
                }
            } else {
                state[node] = 2;
                stack.pop();
            }
        }
    }
    for (k, c) in genome.connections.iter().enumerate() {
        back[k] |= outputs.contains(&c.input.0);
    }
    back
}

/// Species sizes stacked over generations (one band per species id, in order of
/// appearance); each band carries `data-species` and its per-generation `data-sizes`.
pub fn species_stack(title: &str, generations: &[Vec<(u64, u32)>]) -> String {
    let n = generations.len().max(1);
    let mut ids: Vec<u64> = Vec::new();
    for g in generations {
        for (id, _) in g {
            if !ids.contains(id) {
                ids.push(*id);
            }
        }
    }
    let peak = generations.iter().map(|g| g.iter().map(|(_, s)| *s as f64).sum::<f64>()).fold(1.0, f64::max);
    let (y_ticks, y_step) = nice_ticks(0.0, peak, 5);
    let total = y_ticks[y_ticks.len() - 1];
    let x = |i: usize| LEFT + (W - LEFT - RIGHT) * if n > 1 { i as f64 / (n - 1) as f64 } else { 0.5 };
    let y = |v: f64| TOP + (H - TOP - BOTTOM) * (1.0 - v / total);
    let mut svg = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{W}\" height=\"{H}\" viewBox=\"0 0 {W} {H}\" font-family=\"sans-serif\" font-size=\"12\">\n<rect width=\"{W}\" height=\"{H}\" fill=\"white\"/>\n<text x=\"{}\" y=\"22\" font-size=\"15\" text-anchor=\"middle\">{}</text>\n",
        (LEFT + W - RIGHT) / 2.0,
        escape(title)
    );
    // Hues a golden angle apart: species next to each other (in creation order, so in the
    // stack) never share a colour, however many there are.
    let colour = |k: usize| hsl_hex((k as f64 * 137.508) % 360.0, 0.62, [0.52, 0.66, 0.42][k % 3]);
    svg_ticks(&mut svg, &y_ticks, y_step, n, x, y);
    let mut below = vec![0.0f64; generations.len()];
    for (k, id) in ids.iter().enumerate() {
        let sizes: Vec<f64> =
            generations.iter().map(|g| g.iter().find(|(i, _)| i == id).map_or(0.0, |(_, s)| *s as f64)).collect();
        let above: Vec<f64> = below.iter().zip(&sizes).map(|(b, s)| b + s).collect();
        let mut points: Vec<String> =
            (0..generations.len()).map(|i| format!("{:.1},{:.1}", x(i), y(above[i]))).collect();
        points.extend((0..generations.len()).rev().map(|i| format!("{:.1},{:.1}", x(i), y(below[i]))));
        let data: Vec<String> = sizes.iter().map(|s| format!("{s}")).collect();
        let _ = writeln!(
            svg,
            "<polygon class=\"species\" data-species=\"{id}\" data-sizes=\"{}\" points=\"{}\" fill=\"{}\" stroke=\"white\" stroke-width=\"0.5\"/>",
            data.join(" "),
            points.join(" "),
            colour(k)
        );
        below = above;
    }
    let _ = writeln!(
        svg,
        "<rect x=\"{LEFT}\" y=\"{TOP}\" width=\"{}\" height=\"{}\" fill=\"none\" stroke=\"#444\"/>\n<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">generation</text>\n<text x=\"16\" y=\"{}\" transform=\"rotate(-90 16 {})\" text-anchor=\"middle\">genomes, stacked by species</text>",
        W - LEFT - RIGHT,
        H - TOP - BOTTOM,
        (LEFT + W - RIGHT) / 2.0,
        H - 12.0,
        H / 2.0,
        H / 2.0
    );
    svg.push_str("</svg>\n");
    svg
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_network_drawing_has_every_node_and_gene() {
        let g = neatwalk_eval::bench::evolved_sized_genome(5, 1);
        let names = neatwalk_shared::biped::InputLayout::default().names();
        let svg = network(&g, &names, &neatwalk_shared::biped::output_names(false));
        assert_eq!(svg.matches("class=\"node\"").count(), g.nodes.len());
        assert_eq!(svg.matches("class=\"gene\"").count(), g.connections.len());
        assert!(svg.contains(">hip_r angle</text>") && svg.contains(">ankle_l target</text>"));
    }

    #[test]
    fn recurrent_genes_are_drawn_as_arrowed_arcs_and_do_not_move_the_columns() {
        use neatwalk_shared::{ConnectionGene, NetworkKind, NodeId};
        let ff = neatwalk_eval::bench::evolved_sized_genome(5, 1);
        let names = neatwalk_shared::biped::InputLayout::default().names();
        let outputs = neatwalk_shared::biped::output_names(false);
        let mut g = ff.clone();
        g.network = NetworkKind::Recurrent;
        let next = g.connections.last().unwrap().innovation + 1;
        // A self loop on hidden 21 and a gene from hidden 22 back to hidden 21.
        for (k, (a, b)) in [(21, 21), (22, 21)].into_iter().enumerate() {
            g.insert_connection(ConnectionGene {
                innovation: next + k as u64,
                input: NodeId(a),
                output: NodeId(b),
                weight: 0.5,
                enabled: true,
            });
        }
        // 22 -> 21 closes no cycle here (21 does not reach 22): only the self loop is recurrent.
        let back = recurrent_genes(&g);
        assert_eq!(back.iter().filter(|b| **b).count(), 1);
        assert!(back[g.connection_index(next).unwrap()]);
        // 21 -> 22 makes 22 -> 21 a cycle; the walk from 21 meets it as the back edge.
        g.insert_connection(ConnectionGene {
            innovation: next + 2,
            input: NodeId(21),
            output: NodeId(22),
            weight: -0.5,
            enabled: true,
        });
        let back = recurrent_genes(&g);
        assert_eq!(back.iter().filter(|b| **b).count(), 2, "the self loop and one gene of the 2-cycle");
        let svg = network(&g, &names, &outputs);
        assert_eq!(svg.matches("class=\"gene recurrent\"").count(), 2);
        // Genes leaving an output (15 to hidden 21, a loop on 16) are feedback too, even
        // where they close no cycle, and leave the columns as they were.
        let mut fed_back = g.clone();
        for (k, (a, b)) in [(15, 21), (16, 16)].into_iter().enumerate() {
            fed_back.insert_connection(ConnectionGene {
                innovation: next + 3 + k as u64,
                input: NodeId(a),
                output: NodeId(b),
                weight: 0.5,
                enabled: true,
            });
        }
        assert_eq!(recurrent_genes(&fed_back).iter().filter(|b| **b).count(), 4);
        let fed_svg = network(&fed_back, &names, &outputs);
        assert_eq!(fed_svg.matches("class=\"gene recurrent\"").count(), 4);
        let circles = |svg: &str| svg.lines().filter(|l| l.contains("<circle")).map(str::to_string).collect::<Vec<_>>();
        assert_eq!(circles(&fed_svg), circles(&svg), "the nodes stay where they were");
        assert_eq!(svg.matches("class=\"gene").count(), g.connections.len());
        assert!(svg.contains("marker-end=\"url(#back)\"") && svg.contains("recurrent gene"), "legend and arrows");
        assert!(recurrent_genes(&ff).iter().all(|b| !b), "a feed-forward genome has none");
        assert!(!network(&ff, &names, &outputs).contains("recurrent"));
    }

    #[test]
    fn a_hidden_node_fed_only_by_feedback_is_drawn_between_inputs_and_outputs() {
        // A recurrent genome whose only hidden node hangs off the output (output -> hidden
        // -> output): no forward gene reaches it, so its depth is 0. Drawing such a best
        // genome once panicked and took a sweep's results folders down with it.
        use neatwalk_shared::{Activation, ConnectionGene, Genome, NetworkKind, NodeGene, NodeId, NodeKind};
        let mut g = Genome::empty(2, 1, Activation::SteepSigmoid);
        g.network = NetworkKind::Recurrent;
        g.insert_node(NodeGene { id: NodeId(3), kind: NodeKind::Hidden, bias: 0.0, activation: Activation::Tanh });
        for (innovation, (a, b)) in [(0, 2), (1, 2), (2, 3), (3, 2)].into_iter().enumerate() {
            g.insert_connection(ConnectionGene {
                innovation: innovation as u64,
                input: NodeId(a),
                output: NodeId(b),
                weight: 0.5,
                enabled: true,
            });
        }
        g.validate().unwrap();
        let names = ["a".to_string(), "b".to_string()];
        let svg = network(&g, &names, &["out".to_string()]);
        let cx = |id: u32| -> f64 {
            let line = svg.lines().find(|l| l.contains(&format!("class=\"node\" data-id=\"{id}\""))).unwrap();
            line.split("cx=\"").nth(1).unwrap().split('"').next().unwrap().parse().unwrap()
        };
        assert_eq!(svg.matches("class=\"node\"").count(), 4);
        assert!(cx(0) < cx(3) && cx(3) < cx(2), "hidden at {} between input {} and output {}", cx(3), cx(0), cx(2));
    }

    #[test]
    fn a_chain_gets_a_column_per_node_and_no_gene_hides_another() {
        // The XOR drawing that had its chain of hidden nodes on the line of input `b` and
        // the output, with the gene b -> output drawn over all of it.
        use neatwalk_shared::{Activation, ConnectionGene, Genome, NodeGene, NodeId, NodeKind};
        let mut g = Genome::empty(3, 1, Activation::SteepSigmoid);
        let chain = [1, 4, 5, 6, 7, 3];
        for &id in &chain[1..5] {
            g.insert_node(NodeGene { id: NodeId(id), kind: NodeKind::Hidden, bias: 0.0, activation: Activation::Tanh });
        }
        let mut genes: Vec<(u32, u32)> = chain.windows(2).map(|w| (w[0], w[1])).collect();
        genes.push((1, 3));
        for (innovation, &(a, b)) in genes.iter().enumerate() {
            let gene = ConnectionGene {
                innovation: innovation as u64,
                input: NodeId(a),
                output: NodeId(b),
                weight: 1.0,
                enabled: true,
            };
            g.insert_connection(gene);
        }
        let names = ["a".to_string(), "b".to_string(), "bias".to_string()];
        let svg = network(&g, &names, &["a xor b".to_string()]);
        let number = |text: &str, key: &str| -> f64 {
            let at = text.find(key).unwrap() + key.len();
            text[at..].split('"').next().unwrap().parse().unwrap()
        };
        let nodes: Vec<(f64, f64)> = svg
            .lines()
            .filter(|l| l.contains("class=\"node\""))
            .map(|l| (number(l, "cx=\""), number(l, "cy=\"")))
            .collect();
        assert_eq!(nodes.len(), 8);
        for (i, p) in nodes.iter().enumerate() {
            assert!(nodes[i + 1..].iter().all(|q| (p.0 - q.0).abs() + (p.1 - q.1).abs() > 10.0), "two nodes at {p:?}");
        }
        // One column per node of the chain: six distinct x positions along it.
        let mut xs: Vec<i64> = nodes.iter().map(|p| p.0 as i64).collect();
        xs.sort();
        xs.dedup();
        assert_eq!(xs.len(), 6, "{xs:?}");
        // The gene that skips the chain is bent away from it; every gene is drawn.
        assert_eq!(svg.matches("class=\"gene\"").count(), 6);
        let skip = svg.lines().find(|l| l.contains("data-innovation=\"5\"")).unwrap();
        let d: Vec<f64> = skip
            .split(" d=\"")
            .nth(1)
            .unwrap()
            .split('"')
            .next()
            .unwrap()
            .split(['M', 'Q', ' ', ','])
            .filter(|t| !t.is_empty())
            .map(|t| t.parse().unwrap())
            .collect();
        let (y1, cy, y2) = (d[1], d[3], d[5]);
        assert!((cy - (y1 + y2) / 2.0).abs() > 30.0, "the long gene is straight: {d:?}");
        assert!(svg.contains(">4</text>") && svg.contains(">7</text>"), "hidden nodes are labelled");
        assert!(svg.contains("class=\"legend\""));
    }

    #[test]
    fn species_bands_carry_their_sizes() {
        let svg = species_stack("s", &[vec![(0, 10), (1, 5)], vec![(1, 12), (2, 3)]]);
        assert!(svg.contains("data-species=\"0\" data-sizes=\"10 0\""));
        assert!(svg.contains("data-species=\"1\" data-sizes=\"5 12\""));
        assert!(svg.contains("data-species=\"2\" data-sizes=\"0 3\""));
        // Neighbouring bands never share a colour.
        let fills: Vec<&str> = svg.match_indices("fill=\"#").map(|(i, _)| &svg[i + 6..i + 13]).collect();
        assert_eq!(fills.len(), 3, "{fills:?}");
        assert!(fills.windows(2).all(|w| w[0] != w[1]), "{fills:?}");
        assert_eq!(hsl_hex(0.0, 1.0, 0.5), "#ff0000");
        assert_eq!(hsl_hex(240.0, 1.0, 0.5), "#0000ff");
    }

    #[test]
    fn ticks_are_round_and_cover_the_data() {
        // The fitness axis of an XOR run used to read 0.055 / 4.035 / 8.014.
        let (ticks, step) = nice_ticks(0.055, 8.014, 5);
        assert_eq!((ticks.clone(), step), (vec![0.0, 2.0, 4.0, 6.0, 8.0, 10.0], 2.0));
        let labels: Vec<String> = ticks.iter().map(|&v| format_tick(v, step)).collect();
        assert_eq!(labels, ["0", "2", "4", "6", "8", "10"]);
        let (ticks, step) = nice_ticks(43.1, 46.8, 5);
        assert_eq!(step, 1.0);
        assert!(ticks[0] <= 43.1 && *ticks.last().unwrap() >= 46.8);
        let (ticks, step) = nice_ticks(-0.27, 0.12, 5);
        let labels: Vec<String> = ticks.iter().map(|&v| format_tick(v, step)).collect();
        assert_eq!(labels, ["-0.3", "-0.2", "-0.1", "0", "0.1", "0.2"]);
        // Generations: whole steps within the run (0 / 9 / 19 / 28 before).
        assert_eq!(generation_ticks(29), vec![0, 5, 10, 15, 20, 25]);
        assert_eq!(generation_ticks(1), vec![0]);
        assert_eq!(generation_ticks(4), vec![0, 1, 2, 3]);
    }

    #[test]
    fn the_chart_carries_its_data_and_legend() {
        let svg = line_chart(
            "t",
            "fitness",
            &[
                Series { name: "max", colour: "#c00", values: vec![1.0, 2.5, 3.0] },
                Series { name: "min", colour: "#00c", values: vec![0.0, 0.5, f64::NAN] },
            ],
        );
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
        assert!(svg.contains("data-name=\"max\" data-values=\"1.0 2.5 3.0\""));
        // The legend lists the curves in order, in their colours.
        let max_legend = svg.find(">max</text>").unwrap();
        let min_legend = svg.find(">min</text>").unwrap();
        assert!(max_legend < min_legend);
        // A NaN is left out of the drawn points, not drawn as garbage.
        assert!(!svg.contains("NaN,"));
    }
}
