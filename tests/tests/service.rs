//! The service with real processes over real gRPC: determinism whatever the workers do,
//! crash recovery, tokens, and refusal of bad input.

use neatwalk_proto::v1::{
    self, experiment_service_client::ExperimentServiceClient, worker_service_client::WorkerServiceClient,
};
use neatwalk_tests::{CLIENT_TOKEN, Cluster, WORKER_TOKEN, outcome};
use std::time::Duration;

const XOR: &str = "[experiment]\nname = \"xor-test\"\ntask = \"xor\"\nseed = 7\n[budget]\ngenerations = 15\n[neat]\npreset = \"canonical\"\n";

/// A short standing run: slow enough (a few seconds) to be interrupted.
const STAND: &str = "[experiment]\nname = \"stand-test\"\ntask = \"biped-stand\"\nseed = 3\n[budget]\ngenerations = 6\n\
[neat]\npreset = \"reference\"\npopulation_size = 16\nmax_population = 16\n[task]\nepisode_seconds = 2.0\n";

/// [`STAND`] with three randomised episodes per genome (pushes, uneven ground, masses),
/// the worst of them kept, and the best picked on validation episodes.
const STAND_EPISODES: &str = "[experiment]\nname = \"stand-episodes\"\ntask = \"biped-stand\"\nseed = 3\n\
[budget]\ngenerations = 4\n[neat]\npreset = \"reference\"\npopulation_size = 12\nmax_population = 12\n\
[evaluation]\nepisodes = 3\naggregate = \"min\"\nvalidation_episodes = 4\n\
[task]\nepisode_seconds = 2.0\n[task.perturbation]\npush_rate_hz = 1.0\npush_impulse = 10.0\n\
ground_roughness = 0.01\nmass_scale = [0.9, 1.1]\n";

const LONG: Duration = Duration::from_secs(240);

/// Runs an experiment to its end on `workers` workers and returns its outcome.
fn clean_run(name: &str, text: &str, workers: usize) -> String {
    let mut c = Cluster::new(name);
    c.start_coordinator().unwrap();
    for _ in 0..workers {
        c.add_worker(1).unwrap();
    }
    let id = c.submit(text).unwrap();
    c.wait_finished(&id, LONG).unwrap();
    outcome(&c.report(&id).unwrap()).unwrap()
}

/// Runs an experiment on `workers` workers, SIGKILLs the first in the middle of the
/// second generation, and returns the cluster, the experiment id and its results folder.
fn run_killing_a_worker(name: &str, text: &str, workers: usize) -> (Cluster, String, std::path::PathBuf) {
    let mut c = Cluster::new(name);
    c.start_coordinator().unwrap();
    for _ in 0..workers {
        c.add_worker(1).unwrap();
    }
    let id = c.submit(text).unwrap();
    c.wait_generations(&id, 1, LONG).unwrap();
    drop(c.workers.remove(0));
    c.wait_finished(&id, LONG).unwrap();
    let report = c.report(&id).unwrap();
    (c, id, report)
}

#[test]
fn one_two_and_four_workers_give_the_same_run() {
    let one = clean_run("w1", XOR, 1);
    assert!(one.lines().count() > 15, "{one}");
    assert_eq!(clean_run("w2", XOR, 2), one);
    assert_eq!(clean_run("w4", XOR, 4), one);
}

#[test]
fn a_recurrent_run_is_the_same_on_one_and_three_workers() {
    let recurrent = XOR.replace("preset = \"canonical\"\n", "preset = \"canonical\"\nnetwork = \"recurrent\"\n");
    let one = clean_run("r1", &recurrent, 1);
    // Every best genome crossed the wire as recurrent and came back as one.
    let bests: Vec<&str> = one.lines().filter(|l| l.contains("\"connections\"")).collect();
    assert!(bests.len() >= 15 && bests.iter().all(|l| l.contains("\"network\":\"recurrent\"")), "{one}");
    assert_eq!(clean_run("r3", &recurrent, 3), one);
    assert_ne!(clean_run("f1", XOR, 1), one, "the network kind changes the run");
}

#[test]
fn a_killed_worker_does_not_change_the_run() {
    let reference = clean_run("kill-ref", STAND, 1);
    let (c, id, report) = run_killing_a_worker("kill-worker", STAND, 2);
    assert_eq!(outcome(&report).unwrap(), reference);
    // Biped results come with the generalisation table: the best genome on 100 held-out
    // episodes of the run's own conditions.
    let g: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(report.join("generalisation.json")).unwrap()).unwrap();
    assert_eq!(g["episodes"], 100);
    let html = std::fs::read_to_string(report.join("report.html")).unwrap();
    assert!(html.contains("Off the training episodes"));
    // The report names the experiment and its task, shows the summary as a table and
    // explains the gait pictures; byte-identical GIFs (an elite under a new id) appear once.
    assert!(html.contains("<h1>stand-test (biped-stand, "), "{}", &html[..300.min(html.len())]);
    assert!(html.contains("<table class=\"summary\">") && html.contains("right leg blue, left leg orange"));
    let mut distinct = std::collections::BTreeSet::new();
    for g in [0, 1, 3, 4, 5] {
        distinct.insert(std::fs::read(report.join(format!("gait-gen-{g:04}.gif"))).unwrap());
        assert!(html.contains(&format!("gen-{g:04}")), "generation {g} is named in a caption");
    }
    assert_eq!(html.matches("<img alt=\"gait-gen-").count(), distinct.len());
    // Biped results come with gait GIFs: generations 0, 1, 3, 4 and the last (5).
    for g in [0, 1, 3, 4, 5] {
        let gif = std::fs::read(report.join(format!("gait-gen-{g:04}.gif"))).unwrap();
        assert_eq!(&gif[..6], b"GIF89a");
    }
    // Chosen generations instead; one the run does not have is refused by its flag.
    let (store, chosen) = (c.data.join("store"), c.data.join("chosen"));
    let report_with = |gens: &str| {
        let (store, out) = (store.to_str().unwrap(), chosen.to_str().unwrap());
        c.cli(&["report", &id, "--data", store, "--out", out, "--gif-generations", gens]).unwrap()
    };
    let o = report_with("2,5");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mut gifs: Vec<String> = std::fs::read_dir(&chosen)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".gif"))
        .collect();
    gifs.sort();
    assert_eq!(gifs, ["gait-gen-0002.gif", "gait-gen-0005.gif"]);
    let o = report_with("3,6");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("--gif-generations") && err.contains("generation 6"), "{err}");
}

#[test]
fn episodes_spread_over_workers_and_survive_a_kill_with_the_same_results() {
    let one = clean_run("ep1", STAND_EPISODES, 1);
    let (_c, _id, report) = run_killing_a_worker("ep3-kill", STAND_EPISODES, 3);
    assert_eq!(outcome(&report).unwrap(), one, "3 workers, one killed, against 1 worker");
    // The stats carry the spread of the episodes; the best record, each episode.
    let stats = std::fs::read_to_string(report.join("stats.csv")).unwrap();
    assert_eq!(stats.lines().count(), 5, "{stats}");
    let header: Vec<&str> = stats.lines().next().unwrap().split(',').collect();
    let last: Vec<&str> = stats.lines().last().unwrap().split(',').collect();
    for column in ["best_fell", "best_seconds_survived_min", "best_seconds_survived_median", "best_distance_max"] {
        let i = header.iter().position(|h| *h == column).unwrap_or_else(|| panic!("{column} in {header:?}"));
        assert!(last[i].parse::<f64>().is_ok(), "{column} = {:?}", last[i]);
    }
    let best: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(report.join("best.json")).unwrap()).unwrap();
    assert_eq!(best["episodes"].as_array().map(Vec::len), Some(3), "{best}");
    assert_eq!(best["metrics"]["episodes"], 3.0);
    for m in ["seconds_survived_min", "seconds_survived_median", "seconds_survived_max", "distance_min"] {
        assert!(best["metrics"][m].is_number(), "{m} in {best}");
    }
    // The best of the folder is the generation best chosen on the validation episodes.
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(report.join("validation.json")).unwrap()).unwrap();
    assert_eq!(v["rows"].as_array().unwrap().len(), 4);
    assert_eq!(best["generation"], v["chosen_generation"]);
    let chosen = v["rows"].as_array().unwrap().iter().map(|r| r["validation_fitness"].as_f64().unwrap());
    let top = chosen.fold(f64::NEG_INFINITY, f64::max);
    let row = &v["rows"][v["chosen_generation"].as_u64().unwrap() as usize];
    assert_eq!(row["validation_fitness"].as_f64().unwrap(), top);
}

#[test]
fn validation_judges_the_runners_up_too_and_may_pick_one() {
    let three = STAND_EPISODES
        .replace("validation_episodes = 4\n", "validation_episodes = 4\nvalidation_candidates = 3\n")
        // Seed 1: the run's best is a runner-up (generation 2's second), so its record is tested.
        .replace("seed = 3", "seed = 1");
    let read = |path: std::path::PathBuf| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
    };
    let folder = |name: &str, text: &str| {
        let mut c = Cluster::new(name);
        c.start_coordinator().unwrap();
        c.add_worker(1).unwrap();
        let id = c.submit(text).unwrap();
        c.wait_finished(&id, LONG).unwrap();
        let report = c.report(&id).unwrap();
        (c, report)
    };
    let ((_a, one), (_b, report)) =
        (folder("cand1", &three.replace("validation_candidates = 3\n", "")), folder("cand3", &three));
    assert_eq!(outcome(&report).unwrap(), outcome(&one).unwrap(), "validation changes no training");
    let (v1, v) = (read(one.join("validation.json")), read(report.join("validation.json")));
    let rows = v["rows"].as_array().unwrap();
    assert_eq!((v["candidates"].as_u64(), rows.len()), (Some(3), 12), "three candidates in each of 4 generations");
    for (g, these) in rows.chunks(3).enumerate() {
        let best = read(report.join(format!("best/gen-{g:04}.json")));
        assert_eq!(these.iter().map(|r| r["rank"].as_u64().unwrap()).collect::<Vec<_>>(), [0, 1, 2]);
        assert!(these.iter().all(|r| r["generation"] == g as u64));
        assert_eq!(these[0]["genome_id"], best["genome_id"], "rank 0 is the generation's best");
        let training: Vec<f64> = these.iter().map(|r| r["training_fitness"].as_f64().unwrap()).collect();
        assert!(training.windows(2).all(|w| w[0] >= w[1]), "fittest first: {training:?}");
        // The generation best's row is the one a run validating it alone writes.
        assert_eq!(these[0], v1["rows"][g], "generation {g}");
    }
    // The run's best is the candidate with the highest validation fitness, whatever its rank.
    let top = rows.iter().map(|r| r["validation_fitness"].as_f64().unwrap()).fold(f64::NEG_INFINITY, f64::max);
    let chosen = rows.iter().find(|r| r["validation_fitness"].as_f64().unwrap() == top).unwrap();
    let best = read(report.join("best.json"));
    assert_eq!((&best["generation"], &best["genome_id"]), (&chosen["generation"], &chosen["genome_id"]));
    assert_eq!((&v["chosen_generation"], &v["chosen_genome_id"]), (&chosen["generation"], &chosen["genome_id"]));
    assert_eq!(best["fitness"], chosen["training_fitness"]);
    assert_eq!(chosen["rank"], 1, "{chosen}");
    assert_eq!(best["metrics"], serde_json::json!({}), "a runner-up has no training metrics");
    assert_ne!(best["genome"], read(report.join("best/gen-0002.json"))["genome"]);
    let summary = read(report.join("summary.json"));
    assert_eq!(summary["validation"]["chosen_fitness"].as_f64(), Some(top));
}

#[test]
fn a_curriculums_first_generation_is_the_run_on_the_weakened_perturbations() {
    // Pushes and ground at half strength in generation 0 (curriculum of 2), on 2 workers...
    let curriculum = STAND_EPISODES
        .replace("generations = 4", "generations = 2")
        .replace("validation_episodes = 4\n", "validation_episodes = 4\ncurriculum_generations = 2\n");
    // ...are what a run written at half strength does, on 1 worker.
    let half = STAND_EPISODES
        .replace("generations = 4", "generations = 1")
        .replace("push_impulse = 10.0", "push_impulse = 5.0")
        .replace("ground_roughness = 0.01", "ground_roughness = 0.005")
        .replace("mass_scale = [0.9, 1.1]", "mass_scale = [0.95, 1.05]");
    assert_ne!(half, STAND_EPISODES.replace("generations = 4", "generations = 1"));
    let (a, b) = (clean_run("cur2", &curriculum, 2), clean_run("half1", &half, 1));
    let (a, b): (Vec<&str>, Vec<&str>) = (a.lines().collect(), b.lines().collect());
    assert_eq!((a.len(), b.len()), (4, 2), "two stats rows and two bests against one and one");
    assert_eq!(a[0], b[0], "generation 0's stats");
    assert_eq!(a[2], b[1], "generation 0's best genome and fitness");
    // At full strength generation 0 is another run.
    let full = clean_run("full1", &STAND_EPISODES.replace("generations = 4", "generations = 1"), 1);
    assert_ne!(full.lines().next(), Some(a[0]));
}

/// `GET path` on 127.0.0.1:port over plain HTTP/1.1: (status line, body).
fn http_get(port: u16, path: &str) -> (String, String) {
    use std::io::{Read, Write};
    let mut s = std::net::TcpStream::connect(("127.0.0.1", port)).unwrap();
    write!(s, "GET {path} HTTP/1.1\r\nHost: localhost\r\n\r\n").unwrap();
    let mut reply = String::new();
    s.read_to_string(&mut reply).unwrap();
    let (head, body) = reply.split_once("\r\n\r\n").unwrap();
    (head.lines().next().unwrap().to_string(), body.to_string())
}

#[test]
fn prometheus_scrapes_the_metrics_of_a_running_coordinator() {
    let mut c = Cluster::new("metrics");
    let port = neatwalk_tests::free_port();
    c.metrics_port = Some(port);
    c.start_coordinator().unwrap();
    c.add_worker(1).unwrap();
    let id = c.submit(XOR).unwrap();
    c.wait_finished(&id, LONG).unwrap();
    let (status, page) = http_get(port, "/metrics");
    assert_eq!(status, "HTTP/1.1 200 OK");
    let value = |name: &str| -> f64 {
        let line =
            page.lines().find(|l| l.split(' ').next() == Some(name)).unwrap_or_else(|| panic!("{name}:\n{page}"));
        line.split(' ').nth(1).unwrap().parse().unwrap()
    };
    assert_eq!(value("neatwalk_workers"), 1.0);
    assert!(value("neatwalk_jobs_accepted_total") >= 150.0, "{page}");
    assert!(value("neatwalk_store_writes_total") >= 15.0, "{page}");
    assert_eq!(value("neatwalk_penalties_total"), 0.0);
    assert_eq!(http_get(port, "/").0, "HTTP/1.1 404 Not Found");
    // 40 connections that send nothing (more than the 32 served at once) neither stop the
    // gRPC side nor the next scrape, which is answered once their deadline has passed.
    let idle: Vec<_> = (0..40).map(|_| std::net::TcpStream::connect(("127.0.0.1", port)).unwrap()).collect();
    assert!(c.cli(&["health"]).unwrap().status.success());
    assert_eq!(http_get(port, "/metrics").0, "HTTP/1.1 200 OK");
    drop(idle);
}

#[test]
fn a_stopped_worker_past_its_lease_is_not_counted_twice() {
    let reference = clean_run("stop-ref", STAND, 1);
    let mut c = Cluster::new("stop-worker");
    c.lease_ms = 400;
    c.start_coordinator().unwrap();
    c.add_worker(1).unwrap();
    c.add_worker(1).unwrap();
    let id = c.submit(STAND).unwrap();
    c.wait_generations(&id, 1, LONG).unwrap();
    c.workers[0].signal("-STOP");
    std::thread::sleep(Duration::from_millis(1500));
    c.workers[0].signal("-CONT");
    c.wait_finished(&id, LONG).unwrap();
    assert_eq!(outcome(&c.report(&id).unwrap()).unwrap(), reference);
}

#[test]
fn a_killed_coordinator_resumes_identically() {
    let reference = clean_run("crash-ref", STAND, 1);
    let mut c = Cluster::new("crash");
    c.start_coordinator().unwrap();
    c.add_worker(2).unwrap();
    let id = c.submit(STAND).unwrap();
    c.wait_generations(&id, 2, LONG).unwrap();
    // kill -9, then a new coordinator on the same data dir and port.
    drop(c.coordinator.take());
    c.start_coordinator().unwrap();
    c.wait_finished(&id, LONG).unwrap();
    assert_eq!(outcome(&c.report(&id).unwrap()).unwrap(), reference);
}

#[test]
fn a_finished_run_extended_after_a_restart_is_the_longer_run() {
    let reference = clean_run("extend-ref", STAND, 1);
    let mut c = Cluster::new("extend");
    c.start_coordinator().unwrap();
    c.add_worker(2).unwrap();
    let id = c.submit(&STAND.replace("generations = 6", "generations = 3")).unwrap();
    c.wait_finished(&id, LONG).unwrap();
    // The finished run comes back from the store, its engine past its last generation.
    drop(c.coordinator.take());
    c.start_coordinator().unwrap();
    let refused = |args: &[&str]| {
        let out = c.cli(args).unwrap();
        assert!(!out.status.success(), "{args:?} was accepted");
        String::from_utf8_lossy(&out.stderr).to_string()
    };
    let e = refused(&["extend", &id, "--generations", "3"]);
    assert!(e.contains("InvalidArgument") && e.contains("generations: 3 is not past the 3 generations done"), "{e}");
    let e = refused(&["extend", "exp-9999", "--generations", "9"]);
    assert!(e.contains("NotFound"), "{e}");
    let out = c.cli(&["extend", &id, "--generations", "6"]).unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    c.wait_finished(&id, LONG).unwrap();
    assert_eq!(c.status(&id).unwrap()["generations_done"], 6);
    assert_eq!(outcome(&c.report(&id).unwrap()).unwrap(), reference, "the same six generations, bit for bit");
    // A cancelled run stays cancelled.
    let cancelled = c.submit(STAND).unwrap();
    assert!(c.cli(&["cancel", &cancelled]).unwrap().status.success());
    let e = refused(&["extend", &cancelled, "--generations", "9"]);
    assert!(e.contains("FailedPrecondition") && e.contains("is cancelled"), "{e}");
}

#[test]
fn extend_runs_a_results_folder_on_and_writes_it_again() {
    let dir = neatwalk_tests::scratch("extend-embedded");
    let coordinator = |args: &[&str]| {
        let out = std::process::Command::new(neatwalk_tests::bin("coordinator"))
            .args(args)
            .env("RUST_LOG", "error")
            .output()
            .unwrap();
        assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
    };
    let file = |name: &str, generations: u64| {
        let path = dir.join(name);
        std::fs::write(&path, XOR.replace("generations = 15", &format!("generations = {generations}"))).unwrap();
        path.to_str().unwrap().to_string()
    };
    let (long, short) = (dir.join("long"), dir.join("short"));
    coordinator(&["run", &file("long.toml", 9), "--out", long.to_str().unwrap()]);
    coordinator(&["run", &file("short.toml", 4), "--out", short.to_str().unwrap()]);
    coordinator(&["extend", short.to_str().unwrap(), "--generations", "9", "--workers", "3"]);
    assert_eq!(outcome(&short).unwrap(), outcome(&long).unwrap());
    let read = |d: &std::path::Path, f: &str| std::fs::read_to_string(d.join(f)).unwrap();
    assert_eq!(read(&short, "population-final.json"), read(&long, "population-final.json"));
    let summary: serde_json::Value = serde_json::from_str(&read(&short, "summary.json")).unwrap();
    assert_eq!(summary["generations"], 9, "{summary}");
    assert!(read(&short, "experiment.toml").contains("generations = 9"));
    // With validation: the rows of the generations validated before are kept, the new
    // ones added, and the file is the straight run's.
    let stand = |name: &str, generations: u64| {
        let path = dir.join(name);
        std::fs::write(&path, STAND_EPISODES.replace("generations = 4", &format!("generations = {generations}")))
            .unwrap();
        path.to_str().unwrap().to_string()
    };
    let (long, short) = (dir.join("stand-long"), dir.join("stand-short"));
    coordinator(&["run", &stand("stand-long.toml", 4), "--out", long.to_str().unwrap()]);
    coordinator(&["run", &stand("stand-short.toml", 2), "--out", short.to_str().unwrap()]);
    coordinator(&["extend", short.to_str().unwrap(), "--generations", "4"]);
    assert_eq!(outcome(&short).unwrap(), outcome(&long).unwrap());
    assert_eq!(read(&short, "validation.json"), read(&long, "validation.json"));
    assert_eq!(read(&short, "best.json"), read(&long, "best.json"));
    // A sweep's folder: every run extended, each folder written again, the table printed.
    let (long, short) = (dir.join("sweep-long"), dir.join("sweep-short"));
    let sweep = |generations: u64, out: &std::path::Path| {
        let name = format!("sweep-{generations}.toml");
        coordinator(&["sweep", &file(&name, generations), "--seeds", "2", "--out", out.to_str().unwrap()]);
    };
    sweep(6, &long);
    sweep(3, &short);
    let out = std::process::Command::new(neatwalk_tests::bin("coordinator"))
        .args(["extend", short.to_str().unwrap(), "--generations", "6"])
        .env("RUST_LOG", "error")
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let table = String::from_utf8_lossy(&out.stdout);
    let rows: Vec<Vec<&str>> = table.lines().map(|l| l.split_whitespace().collect()).collect();
    assert_eq!((rows[1][0], rows[1][1], rows[2][1]), ("base", "7", "8"), "{table}");
    for seed in ["seed-7", "seed-8"] {
        let (a, b) = (short.join("base").join(seed), long.join("base").join(seed));
        assert_eq!(outcome(&a).unwrap(), outcome(&b).unwrap(), "{seed}");
    }
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread().enable_all().build().unwrap()
}

fn bearer<T>(t: T, token: Option<&str>) -> tonic::Request<T> {
    let mut r = tonic::Request::new(t);
    if let Some(token) = token {
        r.metadata_mut().insert("authorization", format!("Bearer {token}").parse().unwrap());
    }
    r
}

#[test]
fn tokens_are_checked() {
    let mut c = Cluster::new("auth");
    c.start_coordinator().unwrap();
    runtime().block_on(async {
        let mut client = ExperimentServiceClient::connect(c.addr()).await.unwrap();
        let code = |r: Result<tonic::Response<v1::ListExperimentsResponse>, tonic::Status>| {
            r.map(|_| ()).map_err(|s| s.code())
        };
        assert_eq!(
            code(client.list_experiments(bearer(v1::ListExperimentsRequest {}, None)).await),
            Err(tonic::Code::Unauthenticated)
        );
        assert_eq!(
            code(client.list_experiments(bearer(v1::ListExperimentsRequest {}, Some("nope"))).await),
            Err(tonic::Code::Unauthenticated)
        );
        assert_eq!(
            code(client.list_experiments(bearer(v1::ListExperimentsRequest {}, Some(WORKER_TOKEN))).await),
            Err(tonic::Code::PermissionDenied)
        );
        assert_eq!(
            code(client.list_experiments(bearer(v1::ListExperimentsRequest {}, Some(CLIENT_TOKEN))).await),
            Ok(())
        );
        let mut worker = WorkerServiceClient::connect(c.addr()).await.unwrap();
        let hello = tokio_stream::iter(vec![v1::WorkerMessage {
            message: Some(v1::worker_message::Message::Hello(v1::Hello::default())),
        }]);
        let status = worker.work(bearer(hello, Some(CLIENT_TOKEN))).await.unwrap_err();
        assert_eq!(status.code(), tonic::Code::PermissionDenied);
    });
}

#[test]
fn malformed_experiments_are_refused_with_the_field() {
    let mut c = Cluster::new("malformed");
    c.start_coordinator().unwrap();
    let cases = [
        (XOR.replace("preset = \"canonical\"", "preset = \"canonical\"\npopulation_size = -4"), "neat.population_size"),
        (XOR.replace("seed = 7", "seed = 7\nsed = 8"), "sed"),
        (XOR.replace("task = \"xor\"", "task = \"juggling\""), "experiment.task"),
        (String::new(), "empty"),
        (format!("{}[task]\nphysics_hz = 3.0\n", XOR.replace("\"xor\"", "\"biped-walk\"")), "task.physics_hz"),
    ];
    for (text, field) in cases {
        let e = c.submit(&text).unwrap_err().to_string();
        assert!(e.contains("InvalidArgument") && e.contains(field), "{field}: {e}");
    }
    // The coordinator is still up and accepts a good one.
    assert!(c.submit(XOR).is_ok());
}

#[test]
fn nan_unknown_leases_and_duplicates_from_a_worker_are_handled() {
    let reference = clean_run("bad-worker-ref", XOR, 1);
    let mut c = Cluster::new("bad-worker");
    c.start_coordinator().unwrap();
    // An honest worker is connected but stopped: the bad one is not alone, so its
    // failures are not "on every worker there is" (which would mean the penalty).
    c.add_worker(1).unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    c.workers[0].signal("-STOP");
    let id = c.submit(XOR).unwrap();
    runtime().block_on(async {
        // A hand-written worker: answers its first lease with NaN for every genome, sends
        // a result for a lease that does not exist, and answers its second lease twice.
        let (tx, mut inbound) = connect_xor_worker(c.addr(), "bad").await;
        let send = |m| v1::WorkerMessage { message: Some(m) };
        let task = neatwalk_eval::registry::build_task(
            "xor",
            &neatwalk_eval::registry::TaskConfig {
                output_activation: neatwalk_shared::Activation::SteepSigmoid,
                biped: None,
            },
        )
        .unwrap();
        for round in 0..2 {
            let Some(v1::CoordinatorMessage { message: Some(v1::coordinator_message::Message::Assignment(a)) }) =
                inbound.message().await.unwrap()
            else {
                panic!("expected an assignment");
            };
            let results: Vec<v1::GenomeResult> = if round == 0 {
                a.genomes
                    .iter()
                    .map(|g| v1::GenomeResult {
                        genome_id: g.genome_id,
                        episode: g.episode,
                        outcome: Some(v1::genome_result::Outcome::Evaluation(v1::Evaluation {
                            fitness: f64::NAN,
                            ..Default::default()
                        })),
                    })
                    .collect()
            } else {
                neatwalk_worker::client::evaluate_batch(task.as_ref(), &a.genomes, 1)
            };
            let result = v1::LeaseResult { lease_id: a.lease_id, results: results.clone() };
            tx.send(send(v1::worker_message::Message::Result(result.clone()))).await.unwrap();
            tx.send(send(v1::worker_message::Message::Result(v1::LeaseResult { lease_id: 987_654, results })))
                .await
                .unwrap();
            if round == 1 {
                tx.send(send(v1::worker_message::Message::Result(result))).await.unwrap();
            }
            tx.send(send(v1::worker_message::Message::Credit(v1::Credit { slots: 1 }))).await.unwrap();
        }
        drop(tx);
    });
    // The honest worker finishes the run; it must equal the clean one.
    c.workers[0].signal("-CONT");
    c.wait_finished(&id, LONG).unwrap();
    assert_eq!(outcome(&c.report(&id).unwrap()).unwrap(), reference);
}

/// Opens a worker stream by hand: hello for XOR with one slot, one credit.
async fn connect_xor_worker(
    addr: String,
    name: &str,
) -> (tokio::sync::mpsc::Sender<v1::WorkerMessage>, tonic::Streaming<v1::CoordinatorMessage>) {
    let mut client = WorkerServiceClient::connect(addr).await.unwrap();
    let (tx, rx) = tokio::sync::mpsc::channel(64);
    let send = |m| v1::WorkerMessage { message: Some(m) };
    tx.send(send(v1::worker_message::Message::Hello(v1::Hello {
        worker_id: name.into(),
        tasks: vec!["xor".into()],
        determinism_domain: neatwalk_eval::registry::determinism_domain(),
        slots: 1,
        ..Default::default()
    })))
    .await
    .unwrap();
    tx.send(send(v1::worker_message::Message::Credit(v1::Credit { slots: 1 }))).await.unwrap();
    let inbound = client
        .work(bearer(tokio_stream::wrappers::ReceiverStream::new(rx), Some(WORKER_TOKEN)))
        .await
        .unwrap()
        .into_inner();
    (tx, inbound)
}

/// A hand-written worker on the gRPC API: says hello for XOR, asks for `slots` genomes,
/// and answers each assignment with `answer` (`None`: never answers, never heartbeats).
async fn rogue_worker(
    addr: String,
    name: &str,
    answer: Option<fn(&v1::GenomeJob) -> v1::GenomeResult>,
    stop: tokio::sync::watch::Receiver<bool>,
) {
    let mut stop = stop;
    let (tx, mut inbound) = connect_xor_worker(addr, name).await;
    let send = |m| v1::WorkerMessage { message: Some(m) };
    loop {
        let message = tokio::select! {
            _ = stop.changed() => return,
            m = inbound.message() => m,
        };
        let Ok(Some(v1::CoordinatorMessage { message: Some(m) })) = message else { return };
        let v1::coordinator_message::Message::Assignment(a) = m else { continue };
        let Some(answer) = answer else { continue };
        let results = a.genomes.iter().map(answer).collect();
        let _ =
            tx.send(send(v1::worker_message::Message::Result(v1::LeaseResult { lease_id: a.lease_id, results }))).await;
        let _ = tx.send(send(v1::worker_message::Message::Credit(v1::Credit { slots: 1 }))).await;
    }
}

#[test]
fn a_hoarding_and_a_failing_worker_beside_an_honest_one_change_nothing() {
    let reference = clean_run("rogues-ref", XOR, 1);
    let mut c = Cluster::new("rogues");
    c.lease_ms = 500;
    c.start_coordinator().unwrap();
    let rt = runtime();
    let (stop, stopped) = tokio::sync::watch::channel(false);
    // Both rogues are connected before the experiment exists, so they take the first leases.
    let hoarder = rt.spawn(rogue_worker(c.addr(), "hoarder", None, stopped.clone()));
    let failing = |g: &v1::GenomeJob| v1::GenomeResult {
        genome_id: g.genome_id,
        episode: g.episode,
        outcome: Some(v1::genome_result::Outcome::Failure("this worker fails everything".into())),
    };
    let failer = rt.spawn(rogue_worker(c.addr(), "failer", Some(failing), stopped));
    std::thread::sleep(Duration::from_millis(500));
    let id = c.submit(XOR).unwrap();
    std::thread::sleep(Duration::from_millis(300));
    c.add_worker(1).unwrap();
    c.wait_finished(&id, LONG).unwrap();
    assert_eq!(outcome(&c.report(&id).unwrap()).unwrap(), reference, "no penalty, no stall, the clean run");
    let _ = stop.send(true);
    rt.block_on(async {
        let _ = hoarder.await;
        let _ = failer.await;
    });
}

#[test]
fn the_results_folder_has_its_files_and_the_plot_matches_the_stats() {
    let mut c = Cluster::new("results");
    c.start_coordinator().unwrap();
    c.add_worker(1).unwrap();
    let id = c.submit(XOR).unwrap();
    c.wait_finished(&id, LONG).unwrap();
    let dir = c.report(&id).unwrap();
    let files = [
        "experiment.toml",
        "stats.csv",
        "best.json",
        "population-final.json",
        "summary.json",
        "fitness.svg",
        "fitness.png",
        "species.svg",
        "network.svg",
        "report.html",
        "best/gen-0000.json",
    ];
    for f in files {
        assert!(dir.join(f).exists(), "{f}");
    }
    assert!(!dir.join("generalisation.json").exists(), "XOR has no episodes to generalise over");
    let html = std::fs::read_to_string(dir.join("report.html")).unwrap();
    assert!(html.contains("<svg") && html.contains("max_fitness"));
    // Self-contained: nothing is loaded from a file or the network.
    assert!(
        !html.contains("src=\"http") && !html.contains("href=") && !html.contains("src=\"gait"),
        "external reference"
    );
    let csv = std::fs::read_to_string(dir.join("stats.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = header.iter().position(|h| *h == "max_fitness").unwrap();
    let max: Vec<f64> = csv.lines().skip(1).map(|l| l.split(',').nth(col).unwrap().parse().unwrap()).collect();
    assert_eq!(max.len(), 15);
    let svg = std::fs::read_to_string(dir.join("fitness.svg")).unwrap();
    let start = svg.find("data-name=\"max\" data-values=\"").unwrap() + "data-name=\"max\" data-values=\"".len();
    let drawn: Vec<f64> = svg[start..].split('"').next().unwrap().split(' ').map(|v| v.parse().unwrap()).collect();
    assert_eq!(drawn, max, "the plotted maxima are the stats' maxima");
    // The PNG twin of the chart: a real PNG of the chart's size.
    let png = std::fs::read(dir.join("fitness.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    assert_eq!(&png[12..16], b"IHDR");
    assert_eq!(
        (u32::from_be_bytes(png[16..20].try_into().unwrap()), u32::from_be_bytes(png[20..24].try_into().unwrap())),
        (720, 420)
    );
    let population: Vec<neatwalk_shared::Genome> =
        serde_json::from_str(&std::fs::read_to_string(dir.join("population-final.json")).unwrap()).unwrap();
    assert_eq!(population.len(), 150);
}

#[test]
fn reflection_v1_and_v1alpha_list_the_services() {
    use tonic_reflection::pb::{v1, v1alpha};
    let mut c = Cluster::new("reflection");
    c.start_coordinator().unwrap();
    runtime().block_on(async {
        let channel = tonic::transport::Endpoint::from_shared(c.addr()).unwrap().connect().await.unwrap();
        let mut a = v1::server_reflection_client::ServerReflectionClient::new(channel.clone());
        let req = v1::ServerReflectionRequest {
            message_request: Some(v1::server_reflection_request::MessageRequest::ListServices(String::new())),
            ..Default::default()
        };
        let mut stream = a.server_reflection_info(tokio_stream::iter(vec![req])).await.unwrap().into_inner();
        let Some(v1::server_reflection_response::MessageResponse::ListServicesResponse(list)) =
            stream.message().await.unwrap().unwrap().message_response
        else {
            panic!("v1: not a service list")
        };
        let names: Vec<String> = list.service.into_iter().map(|s| s.name).collect();
        assert!(names.contains(&"neatwalk.v1.ExperimentService".to_string()), "{names:?}");
        let mut b = v1alpha::server_reflection_client::ServerReflectionClient::new(channel);
        let req = v1alpha::ServerReflectionRequest {
            message_request: Some(v1alpha::server_reflection_request::MessageRequest::ListServices(String::new())),
            ..Default::default()
        };
        let mut stream = b.server_reflection_info(tokio_stream::iter(vec![req])).await.unwrap().into_inner();
        let Some(v1alpha::server_reflection_response::MessageResponse::ListServicesResponse(list)) =
            stream.message().await.unwrap().unwrap().message_response
        else {
            panic!("v1alpha: not a service list")
        };
        let names: Vec<String> = list.service.into_iter().map(|s| s.name).collect();
        assert!(names.contains(&"neatwalk.v1.WorkerService".to_string()), "{names:?}");
    });
}

#[test]
fn a_large_experiment_is_shown_and_cancellable_while_its_population_is_built() {
    // A 20,000-genome reference population takes a second or more to speciate; the
    // submit returns once the experiment is stored, and the experiment is visible (and
    // can be cancelled) from then on, whether or not its population exists yet.
    let mut c = Cluster::new("starting");
    c.start_coordinator().unwrap();
    let text = "[experiment]\nname = \"large\"\ntask = \"xor\"\nseed = 2\n[budget]\ngenerations = 3\n\
                [neat]\npreset = \"reference\"\npopulation_size = 20000\nmax_population = 20000\n";
    let id = c.submit(text).unwrap();
    let s = c.status(&id).unwrap();
    assert_eq!(
        (s["state"].as_str(), s["generations_done"].as_u64()),
        (Some("EXPERIMENT_STATE_RUNNING"), Some(0)),
        "{s}"
    );
    let o = c.cli(&["cancel", &id]).unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // Once built, the run starts cancelled: no worker ever gets a job of it.
    c.add_worker(1).unwrap();
    let end = c.wait_generations(&id, u64::MAX, LONG).unwrap();
    assert_eq!(end["state"], "EXPERIMENT_STATE_CANCELLED", "{end}");
    std::thread::sleep(Duration::from_millis(300));
    let later = c.status(&id).unwrap();
    assert_eq!(
        (later["state"].as_str(), later["generations_done"].as_u64()),
        (Some("EXPERIMENT_STATE_CANCELLED"), Some(0))
    );
    // The cancel is stored: a restarted coordinator still has it cancelled.
    c.coordinator = None;
    c.start_coordinator().unwrap();
    assert_eq!(c.status(&id).unwrap()["state"], "EXPERIMENT_STATE_CANCELLED");
}

#[test]
fn a_restarted_coordinator_lists_its_runs_at_once_and_resumes_them_off_the_runtime() {
    // The engines of stored runs are rebuilt on blocking threads after serving starts (a
    // 100,000-genome population takes minutes to speciate): until then each run is shown
    // from the store, with its finished generations and best fitness, as it was.
    let mut c = Cluster::new("resume-large");
    c.start_coordinator().unwrap();
    let large = |seed: u32| {
        format!(
            "[experiment]\nname = \"large\"\ntask = \"xor\"\nseed = {seed}\n[budget]\ngenerations = 3\n\
             [neat]\npreset = \"reference\"\npopulation_size = 4000\nmax_population = 4000\n"
        )
    };
    let finished = c.submit(&large(4)).unwrap();
    c.add_worker(1).unwrap();
    c.wait_finished(&finished, LONG).unwrap();
    let before = c.status(&finished).unwrap();
    c.workers.clear();
    let waiting = c.submit(&large(5)).unwrap();
    c.coordinator = None;
    c.start_coordinator().unwrap();
    assert_eq!(c.status(&finished).unwrap(), before);
    assert_eq!(before["generations_done"], 3);
    assert!(before["best_fitness"].as_f64().is_some(), "{before}");
    let shown = c.status(&waiting).unwrap();
    assert_eq!(
        (shown["state"].as_str(), shown["generations_done"].as_u64()),
        (Some("EXPERIMENT_STATE_RUNNING"), Some(0))
    );
    // Rebuilt, the finished run answers for its best genome, and the waiting one runs.
    let best = c.cli(&["best", &finished, "--out", c.data.join("best.json").to_str().unwrap()]).unwrap();
    assert!(best.status.success(), "{}", String::from_utf8_lossy(&best.stderr));
    let genome: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(c.data.join("best.json")).unwrap()).unwrap();
    assert_eq!(genome["fitness"], before["best_fitness"], "{genome}");
    c.add_worker(1).unwrap();
    let end = c.wait_generations(&waiting, 3, LONG).unwrap();
    assert_eq!((end["state"].as_str(), end["generations_done"].as_u64()), (Some("EXPERIMENT_STATE_FINISHED"), Some(3)));
}
