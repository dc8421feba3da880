//! The exported C and Rust controllers compute what the phenotype computes.

use neatwalk_coordinator::export::{to_c, to_rust};
use neatwalk_shared::{Activation, Genome, Network, NodeKind};
use neatwalk_worker::bench::evolved_sized_genome;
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

/// Feeds the inputs to a harness binary (one line of 15 numbers in, 6 out) and returns
/// the largest difference from the phenotype.
fn max_difference(binary: &std::path::Path, genome: &Genome, cases: &[[f64; 15]]) -> f64 {
    let mut child = Command::new(binary).stdin(Stdio::piped()).stdout(Stdio::piped()).spawn().unwrap();
    let mut text = String::new();
    for c in cases {
        text.push_str(&c.iter().map(|v| format!("{v:?}")).collect::<Vec<_>>().join(" "));
        text.push('\n');
    }
    // Written from another thread: the child's output would fill its pipe otherwise.
    let mut stdin = child.stdin.take().unwrap();
    let writer = std::thread::spawn(move || stdin.write_all(text.as_bytes()).unwrap());
    let out = child.wait_with_output().unwrap();
    writer.join().unwrap();
    assert!(out.status.success());
    let lines: Vec<String> = String::from_utf8(out.stdout).unwrap().lines().map(str::to_string).collect();
    assert_eq!(lines.len(), cases.len());
    let mut net = Network::compile(genome).unwrap();
    let mut worst = 0.0f64;
    for (c, line) in cases.iter().zip(&lines) {
        let mut expected = [0.0; 6];
        net.activate(c, &mut expected);
        let got: Vec<f64> = line.split_whitespace().map(|v| v.parse().unwrap()).collect();
        assert_eq!(got.len(), 6);
        for (e, g) in expected.iter().zip(&got) {
            worst = worst.max((e - g).abs());
        }
    }
    worst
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
    let names: Vec<String> = (0..15).map(|i| format!("in {i}")).collect();
    let outs: Vec<String> = (0..6).map(|i| format!("out {i}")).collect();
    let code = to_c(&g, "walker", "test genome", &names, &outs).unwrap();
    assert!(code.contains("void walker(const double in[15], double out[6])"));
    let dir = scratch("c");
    let harness = format!(
        "{code}\n#include <stdio.h>\nint main(void) {{ double in[15], out[6];\n  for (;;) {{ for (int i = 0; i < 15; i++) if (scanf(\"%lf\", &in[i]) != 1) return 0;\n    walker(in, out);\n    for (int i = 0; i < 6; i++) printf(\"%.17g%c\", out[i], i == 5 ? '\\n' : ' '); }} }}\n"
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
    let worst = max_difference(&dir.join("walker"), &g, &inputs(10_000));
    assert!(worst <= 1e-6, "largest difference {worst}");
}

#[test]
fn the_rust_export_matches_the_phenotype() {
    let g = genome();
    let names: Vec<String> = (0..15).map(|i| format!("in {i}")).collect();
    let outs: Vec<String> = (0..6).map(|i| format!("out {i}")).collect();
    let code = to_rust(&g, "walker", "test genome", &names, &outs).unwrap();
    let dir = scratch("rust");
    let harness = format!(
        "{code}\nfn main() {{\n    use std::io::BufRead;\n    for line in std::io::stdin().lock().lines() {{\n        let v: Vec<f64> = line.unwrap().split_whitespace().map(|x| x.parse().unwrap()).collect();\n        let input: [f64; 15] = v.try_into().unwrap();\n        let mut out = [0.0; 6];\n        walker(&input, &mut out);\n        println!(\"{{}}\", out.iter().map(|x| format!(\"{{x:?}}\")).collect::<Vec<_>>().join(\" \"));\n    }}\n}}\n"
    );
    std::fs::write(dir.join("walker.rs"), harness).unwrap();
    let status = Command::new("rustc")
        .args(["-O", "--edition", "2021", "-o"])
        .arg(dir.join("walker"))
        .arg(dir.join("walker.rs"))
        .status()
        .expect("rustc");
    assert!(status.success());
    let worst = max_difference(&dir.join("walker"), &g, &inputs(2_000));
    assert!(worst <= 1e-6, "largest difference {worst}");
}
