//! The `worker` binary as a user runs it: `worker replay` draws a genome's episode, and a
//! bad genome file is refused with what is wrong with it.

use std::path::PathBuf;
use std::process::Command;

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("neatwalk-worker-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

const EXPERIMENT: &str = "[experiment]\ntask = \"biped-stand\"\nseed = 1\n\n[task]\nepisode_seconds = 1.0\n";

#[test]
fn replay_draws_a_genomes_episode_as_a_gif() {
    let dir = scratch("replay");
    let genome = neatwalk_eval::bench::evolved_sized_genome(3, 7);
    std::fs::write(dir.join("genome.json"), serde_json::to_string(&genome).unwrap()).unwrap();
    std::fs::write(dir.join("stand.toml"), EXPERIMENT).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_worker"))
        .args(["replay", "--genome", "genome.json", "--experiment", "stand.toml", "--out", "r.gif"])
        .current_dir(&dir)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}{}", String::from_utf8_lossy(&out.stderr));
    let frames: usize = stdout.split(' ').next().unwrap().parse().unwrap();
    assert!((1..=26).contains(&frames), "a 1 s episode at 25 frames a second: {stdout}");
    assert!(stdout.contains("fitness"), "{stdout}");
    let gif = std::fs::read(dir.join("r.gif")).unwrap();
    assert_eq!(&gif[..6], b"GIF89a");
}

#[test]
fn a_corrupt_genome_file_is_refused_with_its_problem() {
    let dir = scratch("corrupt");
    std::fs::write(dir.join("stand.toml"), EXPERIMENT).unwrap();
    for (content, problem) in [("{\"genome\": ", "is not JSON"), ("{\"genome\": {\"nodes\": 3}}", "not a genome file")]
    {
        std::fs::write(dir.join("genome.json"), content).unwrap();
        let out = Command::new(env!("CARGO_BIN_EXE_worker"))
            .args(["replay", "--genome", "genome.json", "--experiment", "stand.toml"])
            .current_dir(&dir)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success());
        assert!(stderr.contains(problem), "{content:?} should say {problem:?}: {stderr}");
        assert!(!dir.join("replay.gif").exists(), "nothing written for a bad genome");
    }
}
