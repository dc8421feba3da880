//! The deployment files agree with each other and with the binaries: the Kubernetes
//! manifests and the compose file are parsed, and every name, port, probe and flag one of
//! them relies on is checked against the others and against `--help`.
//! (deploy/test-compose.sh runs the compose cluster itself.)

use neatwalk_tests::bin;
use serde_yaml_ng::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

fn deploy_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy")
}

fn yaml(path: &Path) -> Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_yaml_ng::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn s(v: &Value) -> &str {
    v.as_str().unwrap_or_else(|| panic!("not a string: {v:?}"))
}

fn strings(v: &Value) -> Vec<String> {
    v.as_sequence().unwrap_or_else(|| panic!("not a list: {v:?}")).iter().map(|x| s(x).to_string()).collect()
}

/// The value after `flag` in an argument list.
fn flag<'a>(args: &'a [String], name: &str) -> &'a str {
    let i = args.iter().position(|a| a == name).unwrap_or_else(|| panic!("{name} missing from {args:?}"));
    &args[i + 1]
}

/// Every `--flag` of an argument list appears in the binary's help for that command.
fn assert_flags_exist(args: &[String]) {
    let (binary, rest) = args.split_first().unwrap();
    let mut help_args: Vec<&str> = rest.iter().take_while(|a| !a.starts_with('-')).map(String::as_str).collect();
    help_args.push("--help");
    let out = Command::new(bin(binary)).args(&help_args).output().unwrap();
    assert!(out.status.success(), "{binary} {help_args:?}");
    let help = String::from_utf8_lossy(&out.stdout);
    for a in args.iter().filter(|a| a.starts_with("--")) {
        assert!(help.contains(&format!("{a} ")), "{binary} {help_args:?} has no {a}:\n{help}");
    }
}

/// `host:port` of an `http://host:port` URL.
fn host_port(url: &str) -> (String, u16) {
    let rest = url.strip_prefix("http://").unwrap_or_else(|| panic!("{url} is not http://"));
    let (host, port) = rest.rsplit_once(':').unwrap();
    (host.to_string(), port.parse().unwrap())
}

fn listen_port(args: &[String]) -> u16 {
    flag(args, "--listen").rsplit_once(':').unwrap().1.parse().unwrap()
}

/// The manifests of deploy/k8s by kind, as the kustomization lists them.
fn manifests() -> BTreeMap<String, Value> {
    let dir = deploy_dir().join("k8s");
    let k = yaml(&dir.join("kustomization.yaml"));
    assert_eq!(s(&k["kind"]), "Kustomization");
    let listed = strings(&k["resources"]);
    let mut on_disk: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".yaml") && n != "kustomization.yaml")
        .collect();
    on_disk.sort();
    let mut sorted = listed.clone();
    sorted.sort();
    assert_eq!(sorted, on_disk, "the kustomization lists every manifest and nothing else");
    let mut by_kind = BTreeMap::new();
    for file in &listed {
        let m = yaml(&dir.join(file));
        assert!(m["apiVersion"].as_str().is_some(), "{file} has no apiVersion");
        let kind = s(&m["kind"]).to_string();
        assert!(m["metadata"]["name"].as_str().is_some(), "{file} has no name");
        assert!(by_kind.insert(kind.clone(), m).is_none(), "two {kind}s");
    }
    let kinds: Vec<&str> = by_kind.keys().map(String::as_str).collect();
    assert_eq!(kinds, ["Deployment", "HorizontalPodAutoscaler", "Namespace", "Secret", "Service", "StatefulSet"]);
    assert_eq!(s(&k["namespace"]), s(&by_kind["Namespace"]["metadata"]["name"]));
    by_kind
}

fn container(workload: &Value) -> &Value {
    let c = &workload["spec"]["template"]["spec"]["containers"];
    assert_eq!(c.as_sequence().unwrap().len(), 1);
    &c[0]
}

fn dockerfile_uid() -> u64 {
    let text = std::fs::read_to_string(deploy_dir().join("Dockerfile")).unwrap();
    assert!(text.contains("ARG BASE="), "the base image is a build argument");
    assert!(text.contains("VOLUME [\"/data\"]"));
    let user = text.lines().find_map(|l| l.strip_prefix("USER ")).expect("a USER line");
    user.split(':').next().unwrap().parse().unwrap()
}

#[test]
fn kubernetes_manifests_agree_with_each_other_and_the_binaries() {
    let m = manifests();
    let uid = dockerfile_uid();
    let (sts, svc, dep, hpa, secret) =
        (&m["StatefulSet"], &m["Service"], &m["Deployment"], &m["HorizontalPodAutoscaler"], &m["Secret"]);

    // Coordinator: one replica, its store on the claim, probes on its gRPC port.
    assert_eq!(sts["spec"]["replicas"].as_u64(), Some(1));
    assert_eq!(s(&sts["spec"]["serviceName"]), s(&svc["metadata"]["name"]));
    assert_eq!(sts["spec"]["template"]["spec"]["securityContext"]["runAsUser"].as_u64(), Some(uid));
    let c = container(sts);
    let args = strings(&c["args"]);
    assert_eq!(&args[..2], ["coordinator", "serve"]);
    assert_flags_exist(&args);
    let port = c["ports"][0]["containerPort"].as_u64().unwrap() as u16;
    assert_eq!(listen_port(&args), port);
    for probe in ["readinessProbe", "livenessProbe"] {
        assert_eq!(c[probe]["grpc"]["port"].as_u64(), Some(u64::from(port)), "{probe} is a gRPC probe on {port}");
    }
    let claim = s(&sts["spec"]["volumeClaimTemplates"][0]["metadata"]["name"]);
    let mount = &c["volumeMounts"][0];
    assert_eq!(s(&mount["name"]), claim);
    assert!(flag(&args, "--data").starts_with(s(&mount["mountPath"])), "the store lives on the claim");
    assert_eq!(s(&c["envFrom"][0]["secretRef"]["name"]), s(&secret["metadata"]["name"]));
    let tokens = secret["stringData"].as_mapping().unwrap();
    for key in ["NEATWALK_CLIENT_TOKEN", "NEATWALK_WORKER_TOKEN"] {
        assert!(tokens.contains_key(key), "the Secret holds {key}");
    }

    // Service: ClusterIP, selects the coordinator's pods, forwards to its named port.
    assert_eq!(s(&svc["spec"]["type"]), "ClusterIP");
    assert_eq!(svc["spec"]["selector"], sts["spec"]["template"]["metadata"]["labels"]);
    assert_eq!(sts["spec"]["selector"]["matchLabels"], sts["spec"]["template"]["metadata"]["labels"]);
    let sp = &svc["spec"]["ports"][0];
    assert_eq!(s(&sp["targetPort"]), s(&c["ports"][0]["name"]));
    let service_port = sp["port"].as_u64().unwrap() as u16;

    // Workers: connect to the Service, with the worker token only; the HPA scales them.
    let w = container(dep);
    let wargs = strings(&w["args"]);
    assert_eq!(wargs[0], "worker");
    assert_flags_exist(&wargs);
    assert_eq!(host_port(flag(&wargs, "--connect")), (s(&svc["metadata"]["name"]).to_string(), service_port));
    let env = w["env"].as_sequence().unwrap();
    let token = env.iter().find(|e| e["name"] == "NEATWALK_WORKER_TOKEN").expect("worker token in env");
    let r = &token["valueFrom"]["secretKeyRef"];
    assert_eq!(s(&r["name"]), s(&secret["metadata"]["name"]));
    assert!(tokens.contains_key(s(&r["key"])));
    assert!(!env.iter().any(|e| e["name"] == "NEATWALK_CLIENT_TOKEN"), "workers never see the client token");
    assert!(w["resources"]["requests"]["cpu"].as_str().is_some(), "the HPA needs a CPU request");
    assert_eq!(dep["spec"]["template"]["spec"]["securityContext"]["runAsUser"].as_u64(), Some(uid));
    assert_eq!(dep["spec"]["selector"]["matchLabels"], dep["spec"]["template"]["metadata"]["labels"]);
    assert_eq!(s(&hpa["spec"]["scaleTargetRef"]["kind"]), "Deployment");
    assert_eq!(s(&hpa["spec"]["scaleTargetRef"]["name"]), s(&dep["metadata"]["name"]));
    assert!(hpa["spec"]["minReplicas"].as_u64().unwrap() >= 1);
    assert!(hpa["spec"]["maxReplicas"].as_u64() > hpa["spec"]["minReplicas"].as_u64());

    // The same port as the compose file's coordinator.
    let compose = yaml(&deploy_dir().join("docker-compose.yml"));
    assert_eq!(listen_port(&strings(&compose["services"]["coordinator"]["command"])), port);
}

#[test]
fn the_compose_file_has_a_healthy_coordinator_and_scalable_workers() {
    let compose = yaml(&deploy_dir().join("docker-compose.yml"));
    let coordinator = &compose["services"]["coordinator"];
    let worker = &compose["services"]["worker"];
    let args = strings(&coordinator["command"]);
    assert_flags_exist(&args);
    let port = listen_port(&args);
    let published = strings(&coordinator["ports"]);
    assert!(published[0].ends_with(&format!(":{port}")), "{published:?} publishes {port}");
    let test = strings(&coordinator["healthcheck"]["test"]);
    assert_eq!(test[0], "CMD");
    assert_eq!(&test[1..], ["coordinator", "--addr", &format!("http://127.0.0.1:{port}"), "health"]);
    assert_flags_exist(&test[1..]);
    let volume = s(&coordinator["volumes"][0]);
    let (name, mount) = volume.split_once(':').unwrap();
    assert!(compose["volumes"].as_mapping().unwrap().contains_key(name), "{name} is a named volume");
    assert!(flag(&args, "--data").starts_with(mount));
    assert!(coordinator["env_file"].as_str().is_some(), "tokens come from an env file");

    let wargs = strings(&worker["command"]);
    assert_flags_exist(&wargs);
    assert_eq!(host_port(flag(&wargs, "--connect")), ("coordinator".to_string(), port));
    assert_eq!(s(&worker["depends_on"]["coordinator"]["condition"]), "service_healthy");
    let keys = worker.as_mapping().unwrap();
    for forbidden in ["container_name", "ports"] {
        assert!(!keys.contains_key(forbidden), "a scalable worker has no {forbidden}");
    }
    let example = std::fs::read_to_string(deploy_dir().join("tokens.env.example")).unwrap();
    for key in ["NEATWALK_CLIENT_TOKEN=", "NEATWALK_WORKER_TOKEN="] {
        assert!(example.lines().any(|l| l.starts_with(key)), "tokens.env.example sets {key}");
    }
}

#[test]
fn both_binaries_print_their_version_with_the_git_revision() {
    for b in ["coordinator", "worker"] {
        let out = Command::new(bin(b)).arg("--version").output().unwrap();
        let text = String::from_utf8_lossy(&out.stdout);
        // `coordinator 0.1.0 (5cdb2b40d20f)`: a revision, or `unknown` outside git.
        let rev = text.trim().rsplit_once('(').map(|(_, r)| r.trim_end_matches(')')).unwrap_or("");
        assert!(
            rev == "unknown"
                || (rev.len() >= 7 && rev.trim_end_matches("-dirty").chars().all(|c| c.is_ascii_hexdigit())),
            "{b} --version: {text}"
        );
    }
}

/// The certificate paths a TLS command line names all lie under `mount`.
fn certs_under(args: &[String], mount: &str) {
    for f in ["--tls-cert", "--tls-key", "--tls-ca"] {
        if let Some(i) = args.iter().position(|a| a == f) {
            assert!(args[i + 1].starts_with(mount), "{f} {} is not under {mount}", args[i + 1]);
        }
    }
}

#[test]
fn the_tls_overlays_mount_the_certificates_they_name() {
    let compose = yaml(&deploy_dir().join("docker-compose.tls.yml"));
    for service in ["coordinator", "worker"] {
        let svc = &compose["services"][service];
        let args = strings(&svc["command"]);
        assert_flags_exist(&args);
        // `${NEATWALK_CERTS:-./certs}:/certs:ro`: the container path is second from the right.
        let mount = s(&svc["volumes"][0]).rsplit(':').nth(1).unwrap().to_string();
        certs_under(&args, &mount);
        let connect = args.iter().position(|a| a == "--connect").map(|i| &args[i + 1]);
        assert!(connect.is_none_or(|u| u.starts_with("https://")), "{service}: {connect:?}");
    }
    let health = strings(&compose["services"]["coordinator"]["healthcheck"]["test"]);
    assert_flags_exist(&health[1..]);
    for (file, container) in [("coordinator.yaml", "coordinator"), ("worker.yaml", "worker")] {
        let patch = yaml(&deploy_dir().join("k8s-tls").join(file));
        let spec = &patch["spec"]["template"]["spec"];
        let c = &spec["containers"][0];
        assert_eq!(s(&c["name"]), container);
        let args = strings(&c["args"]);
        assert_flags_exist(&args);
        let mount = &c["volumeMounts"][0];
        assert_eq!(s(&mount["name"]), s(&spec["volumes"][0]["name"]));
        certs_under(&args, s(&mount["mountPath"]));
        assert_eq!(s(&spec["volumes"][0]["secret"]["secretName"]), "neatwalk-tls");
    }
}
