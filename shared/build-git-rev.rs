//! The build script of the `coordinator` and `worker` crates: stamps the git revision
//! into `--version` (`NEATWALK_GIT_REV` when building outside a checkout, e.g. in an image).
fn main() {
    let rev = std::process::Command::new("git")
        .args(["rev-parse", "--short=12", "HEAD"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_else(|| std::env::var("NEATWALK_GIT_REV").unwrap_or_else(|_| "unknown".into()));
    println!("cargo:rustc-env=NEATWALK_GIT_REV={rev}");
    println!("cargo:rerun-if-changed=../.git/HEAD");
    println!("cargo:rerun-if-env-changed=NEATWALK_GIT_REV");
}
