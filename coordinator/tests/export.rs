//! The exported C and Rust controllers compute what the phenotype computes.

use neatwalk_coordinator::export::{to_c, to_rust};
use neatwalk_eval::bench::evolved_sized_genome;
use neatwalk_shared::{Activation, ConnectionGene, Genome, Network, NetworkKind, NodeId, NodeKind};
use std::io::Write;
use std::process::{Command, Stdio};

/// An evolved-sized walker genome whose hidden nodes use every activation.
fn genome() -> Genome {
    let mut g = evolved_sized_genome(20, 11);
    for (i, n) in g.nodes.iter_mut().filter(|n| n.kind == NodeKind::Hidden).enumerate() {
        n.activation = Activation::ALL[i % Activation::ALL.len()];
        n.bias = 0.1 * i as f64 - 0.5;
    }
    g
}

/// The same genome made recurrent: back edges between hidden nodes, self loops, and
/// genes leaving outputs.
fn recurrent_genome() -> Genome {
    let mut g = genome();
    g.network = NetworkKind::Recurrent;
    let hidden: Vec<u32> = g.nodes.iter().filter(|n| n.kind == NodeKind::Hidden).map(|n| n.id.0).collect();
    let mut innovation = g.connections.last().unwrap().innovation;
    for (i, &h) in hidden.iter().enumerate() {
        let targets = [Some(h).filter(|_| i % 3 == 0), (i > 0).then(|| hidden[i - 1])];
        for to in targets.into_iter().flatten() {
            innovation += 1;
            let weight = 0.3 - 0.05 * i as f64;
            g.insert_connection(ConnectionGene {
                innovation,
                input: NodeId(h),
                output: NodeId(to),
                weight,
                enabled: true,
            });
        }
    }
    // Outputs fed back: output 15 to the first hidden node, a loop on output 16.
    for (from, to) in [(15, hidden[0]), (16, 16)] {
        innovation += 1;
        g.insert_connection(ConnectionGene {
            innovation,
            input: NodeId(from),
            output: NodeId(to),
            weight: -0.4,
            enabled: true,
        });
    }
    g.validate().unwrap();
    assert!(Genome { network: NetworkKind::FeedForward, ..g.clone() }.validate().is_err(), "it has cycles");
    g
}

/// Input lines for a harness: `reset` starts a new episode.
fn episodes(n: usize, steps: usize) -> Vec<Option<[f64; 15]>> {
    let cases = inputs(n * steps);
    let mut lines = Vec::new();
    for episode in cases.chunks(steps) {
        lines.push(None);
        lines.extend(episode.iter().copied().map(Some));
    }
    lines
}

fn inputs(n: usize) -> Vec<[f64; 15]> {
    let mut x = 0x1234_5678_u64;
    (0..n)
        .map(|_| {
            std::array::from_fn(|_| {
                x = neatwalk_shared::seed::splitmix64(x);
                (x >> 11) as f64 / (1u64 << 53) as f64 * 4.0 - 2.0
            })
        })
        .collect()
}

/// Feeds the input lines to a harness binary (a line of 15 numbers in, 6 out; `reset`
/// resets a recurrent network, no output) and returns the largest difference from the
/// phenotype.
fn max_difference(binary: &std::path::Path, genome: &Genome, cases: &[Option<[f64; 15]>]) -> f64 {
    let mut child = Command::new(binary).stdin(Stdio::piped()).stdout(Stdio::piped()).spawn().unwrap();
    let mut text = String::new();
    for c in cases {
        match c {
            Some(c) => text.push_str(&c.iter().map(|v| format!("{v:?}")).collect::<Vec<_>>().join(" ")),
            None => text.push_str("reset"),
        }
        text.push('\n');
    }
    // Written from another thread: the child's output would fill its pipe otherwise.
    let mut stdin = child.stdin.take().unwrap();
    let writer = std::thread::spawn(move || stdin.write_all(text.as_bytes()).unwrap());
    let out = child.wait_with_output().unwrap();
    writer.join().unwrap();
    assert!(out.status.success());
    let lines: Vec<String> = String::from_utf8(out.stdout).unwrap().lines().map(str::to_string).collect();
    let steps: Vec<&[f64; 15]> = cases.iter().flatten().collect();
    assert_eq!(lines.len(), steps.len());
    let mut net = Network::compile(genome).unwrap();
    let mut worst = 0.0f64;
    let mut line = lines.iter();
    for c in cases {
        let Some(c) = c else {
            net.reset();
            continue;
        };
        let mut expected = [0.0; 6];
        net.activate(c, &mut expected);
        let got: Vec<f64> = line.next().unwrap().split_whitespace().map(|v| v.parse().unwrap()).collect();
        assert_eq!(got.len(), 6);
        for (e, g) in expected.iter().zip(&got) {
            worst = worst.max((e - g).abs());
        }
    }
    worst
}

/// Compiles a C harness around an export (`call` runs the network on `in`, `reset` starts
/// an episode) and returns the binary.
fn c_binary(name: &str, code: &str, prelude: &str, reset: &str, call: &str) -> std::path::PathBuf {
    let dir = scratch(name);
    let harness = format!(
        "{code}\n#include <stdio.h>\n#include <string.h>\nint main(void) {{ double in[15], out[6]; char word[64];\n  {prelude}\n  for (;;) {{ if (scanf(\"%63s\", word) != 1) return 0;\n    if (strcmp(word, \"reset\") == 0) {{ {reset}; continue; }}\n    sscanf(word, \"%lf\", &in[0]);\n    for (int i = 1; i < 15; i++) if (scanf(\"%lf\", &in[i]) != 1) return 1;\n    {call};\n    for (int i = 0; i < 6; i++) printf(\"%.17g%c\", out[i], i == 5 ? '\\n' : ' '); }} }}\n"
    );
    std::fs::write(dir.join("walker.c"), harness).unwrap();
    let status = Command::new("gcc")
        .args(["-std=c99", "-O2", "-Wall", "-Werror", "-o"])
        .arg(dir.join("walker"))
        .arg(dir.join("walker.c"))
        .arg("-lm")
        .status()
        .expect("gcc");
    assert!(status.success(), "the exported C compiles as C99 without warnings");
    dir.join("walker")
}

/// Compiles a Rust harness around an export, like `c_binary` (`reset`: empty or a
/// statement with its `;`).
fn rust_binary(name: &str, code: &str, prelude: &str, reset: &str, call: &str) -> std::path::PathBuf {
    let dir = scratch(name);
    let harness = format!(
        "{code}\nfn main() {{\n    use std::io::BufRead;\n    {prelude}\n    for line in std::io::stdin().lock().lines() {{\n        let line = line.unwrap();\n        if line == \"reset\" {{ {reset}continue; }}\n        let v: Vec<f64> = line.split_whitespace().map(|x| x.parse().unwrap()).collect();\n        let input: [f64; 15] = v.try_into().unwrap();\n        let mut out = [0.0; 6];\n        {call};\n        println!(\"{{}}\", out.iter().map(|x| format!(\"{{x:?}}\")).collect::<Vec<_>>().join(\" \"));\n    }}\n}}\n"
    );
    std::fs::write(dir.join("walker.rs"), harness).unwrap();
    let status = Command::new("rustc")
        .args(["-O", "--edition", "2021", "-D", "warnings", "-o"])
        .arg(dir.join("walker"))
        .arg(dir.join("walker.rs"))
        .status()
        .expect("rustc");
    assert!(status.success());
    dir.join("walker")
}

fn names() -> (Vec<String>, Vec<String>) {
    ((0..15).map(|i| format!("in {i}")).collect(), (0..6).map(|i| format!("out {i}")).collect())
}

fn scratch(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("neatwalk-export-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn the_c_export_matches_the_phenotype_on_10000_inputs() {
    let g = genome();
    let (names, outs) = names();
    let code = to_c(&g, "walker", "test genome", &names, &outs).unwrap();
    assert!(code.contains("void walker(const double in[15], double out[6])"));
    let binary = c_binary("c", &code, "", "", "walker(in, out)");
    let cases: Vec<_> = inputs(10_000).into_iter().map(Some).collect();
    let worst = max_difference(&binary, &g, &cases);
    assert!(worst <= 1e-6, "largest difference {worst}");
}

#[test]
fn the_rust_export_matches_the_phenotype() {
    let g = genome();
    let (names, outs) = names();
    let code = to_rust(&g, "walker", "test genome", &names, &outs).unwrap();
    let binary = rust_binary("rust", &code, "", "", "walker(&input, &mut out)");
    let cases: Vec<_> = inputs(2_000).into_iter().map(Some).collect();
    let worst = max_difference(&binary, &g, &cases);
    assert!(worst <= 1e-6, "largest difference {worst}");
}

#[test]
fn the_recurrent_c_and_rust_exports_match_the_phenotype_over_episodes() {
    let g = recurrent_genome();
    let (names, outs) = names();
    // 20 episodes of 200 steps: the state carries from step to step and resets between.
    let cases = episodes(20, 200);

    let c = to_c(&g, "walker", "test genome", &names, &outs).unwrap();
    assert!(c.contains("void walker(walker_state *state, const double in[15], double out[6])"), "{c}");
    let binary = c_binary(
        "c-recurrent",
        &c,
        "walker_state state; walker_reset(&state);",
        "walker_reset(&state)",
        "walker(&state, in, out)",
    );
    let worst = max_difference(&binary, &g, &cases);
    assert!(worst <= 1e-6, "C: largest difference {worst}");

    let rust = to_rust(&g, "walker", "test genome", &names, &outs).unwrap();
    let binary = rust_binary(
        "rust-recurrent",
        &rust,
        "let mut state = walker_state::default();",
        "walker_reset(&mut state); ",
        "walker(&mut state, &input, &mut out)",
    );
    let worst = max_difference(&binary, &g, &cases);
    assert!(worst <= 1e-6, "Rust: largest difference {worst}");

    // The state matters: the same input twice gives two different answers.
    let mut net = Network::compile(&g).unwrap();
    let (mut a, mut b) = ([0.0; 6], [0.0; 6]);
    let input = inputs(1)[0];
    net.activate(&input, &mut a);
    net.activate(&input, &mut b);
    assert_ne!(a, b, "a recurrent network's answer moves with its state");
}

#[test]
fn a_biped_genome_is_named_by_its_input_count() {
    use neatwalk_coordinator::export::io_names;
    let named = |inputs: u32| io_names(Some("biped-walk-distance"), &Genome::empty(inputs, 6, Activation::TwoTanh)).0;
    assert_eq!(named(15)[14], "ankle_l velocity");
    assert_eq!(named(17)[15], "clock sin");
    assert_eq!(named(18)[15..], ["torso pitch rate", "right foot contact", "left foot contact"]);
    assert_eq!(named(20)[18..], ["clock sin", "clock cos"]);
    // No biped layout has 16 inputs: generic names, not a wrong guess.
    assert_eq!(named(16)[15], "input 15");
}
