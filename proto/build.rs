fn main() -> Result<(), Box<dyn std::error::Error>> {
    // SAFETY: build scripts are single-threaded; prost-build reads PROTOC.
    unsafe { std::env::set_var("PROTOC", protoc_bin_vendored::protoc_bin_path()?) };
    let out = std::path::PathBuf::from(std::env::var("OUT_DIR")?);
    tonic_prost_build::configure()
        .file_descriptor_set_path(out.join("neatwalk_descriptor.bin"))
        .compile_protos(&["neatwalk/v1/neatwalk.proto"], &["."])?;
    println!("cargo:rerun-if-changed=neatwalk/v1/neatwalk.proto");
    Ok(())
}
