//! Compiles `proto/bvip/v1/*.proto` with protox (pure Rust: no system `protoc`) and generates the prost types.
use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let manifest = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR")?);
    let proto_root = manifest.join("../../proto");
    let package_dir = proto_root.join("bvip/v1");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&package_dir)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "proto"))
        .collect();
    files.sort();
    println!("cargo:rerun-if-changed={}", package_dir.display());
    for f in &files {
        println!("cargo:rerun-if-changed={}", f.display());
    }

    let fds = protox::compile(&files, [&proto_root])?;
    let out = PathBuf::from(std::env::var("OUT_DIR")?);
    std::fs::write(
        out.join("bvip_descriptor.bin"),
        prost::Message::encode_to_vec(&fds),
    )?;
    // Without the comments: the schema recordings and the live view carry once per channel.
    let mut schema = fds.clone();
    for file in &mut schema.file {
        file.source_code_info = None;
    }
    std::fs::write(
        out.join("bvip_schema.bin"),
        prost::Message::encode_to_vec(&schema),
    )?;

    prost_build::Config::new()
        .enable_type_names()
        .type_name_domain(["."], "type.bvip.dev")
        .compile_fds(fds)?;
    Ok(())
}
