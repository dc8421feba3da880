//! `coordinator evaluate` on synthetic controllers whose behaviour is known: embedded and
//! on a cluster over gRPC, with the same figures.

use neatwalk_shared::{Activation, Genome};
use neatwalk_tests::{CLIENT_TOKEN, Cluster, bin, scratch};
use std::process::Command;

const STAND: &str = "[experiment]\ntask = \"biped-stand\"\nseed = 1\n[budget]\ngenerations = 40\n\
[neat]\npreset = \"reference\"\n[task]\nepisode_seconds = 4.0\nstart_height = 1.07\n";

/// Runs `coordinator evaluate` and returns its last line as JSON.
fn evaluate(dir: &std::path::Path, args: &[&str], addr: Option<&str>) -> serde_json::Value {
    let mut c = Command::new(bin("coordinator"));
    if let Some(a) = addr {
        c.args(["--addr", a]).env("NEATWALK_CLIENT_TOKEN", CLIENT_TOKEN);
    } else {
        c.env_remove("NEATWALK_ADDR");
    }
    let out = c
        .arg("evaluate")
        .arg(dir.join("hold.json"))
        .arg("--experiment")
        .arg(dir.join("stand.toml"))
        .args(args)
        .env("RUST_LOG", "error")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    let lines: Vec<&str> = stdout.lines().collect();
    assert_eq!(lines.len(), 4, "a 3-line table, then the JSON: {stdout}");
    serde_json::from_str(lines[3]).unwrap()
}

#[test]
fn evaluate_reports_what_a_known_controller_does() {
    let dir = scratch("evaluate");
    // No connection: every output is 0, which holds the standing pose.
    let hold = Genome::empty(15, 6, Activation::TwoTanh);
    std::fs::write(dir.join("hold.json"), serde_json::to_string(&hold).unwrap()).unwrap();
    std::fs::write(dir.join("stand.toml"), STAND).unwrap();

    let calm = evaluate(&dir, &["--episodes", "6"], None);
    assert_eq!(calm["episodes"], 6);
    assert_eq!(calm["fell"], 0, "{calm}");
    assert_eq!(calm["seconds_survived_min"], 4.0);
    assert!(calm["fall_seconds_median"].is_null(), "no fall, no fall time: {calm}");
    assert!(calm["distance_max"].as_f64().unwrap().abs() < 0.05, "{calm}");

    // Servos with no strength: it falls in every episode, long before the end.
    let limp = evaluate(&dir, &["--episodes", "6", "--set", "task.kp=0.001", "--set", "task.kd=0.0"], None);
    assert_eq!(limp["fell"], 6, "{limp}");
    assert!(limp["seconds_survived_median"].as_f64().unwrap() < 2.0, "{limp}");
    assert_eq!(limp["fall_seconds_median"], limp["seconds_survived_median"], "every episode fell: {limp}");

    // Pushes differ per held-out seed, and the cluster agrees with the embedded run.
    let pushed = [
        "--episodes",
        "8",
        "--set",
        "task.perturbation.push_rate_hz=2.0",
        "--set",
        "task.perturbation.push_impulse=40.0",
    ];
    let here = evaluate(&dir, &pushed, None);
    assert_ne!(here["distance_min"], here["distance_max"], "the episodes differ: {here}");
    let mut cluster = Cluster::new("evaluate-cluster");
    cluster.start_coordinator().unwrap();
    cluster.add_worker(1).unwrap();
    cluster.add_worker(1).unwrap();
    let there = evaluate(&dir, &pushed, Some(&cluster.addr()));
    assert_eq!(there, here);

    // A bad setting is refused by its key.
    let out = Command::new(bin("coordinator"))
        .arg("evaluate")
        .arg(dir.join("hold.json"))
        .arg("--experiment")
        .arg(dir.join("stand.toml"))
        .args(["--set", "task.perturbation.kp_scale=[2.0, 1.0]"])
        .env_remove("NEATWALK_ADDR")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("task.perturbation.kp_scale"), "{err}");
}
