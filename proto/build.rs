//! Compiles `proto/clickbait/v1/*.proto` with protox (no system protoc) into
//! the prost messages and tonic service, and writes the encoded descriptor
//! set that the edge serves for gRPC reflection.

use prost::Message;
use std::path::PathBuf;

const PROTOS: &[&str] = &["proto/clickbait/v1/edge.proto"];

fn main() -> Result<(), Box<dyn std::error::Error>> {
    for proto in PROTOS {
        println!("cargo:rerun-if-changed={proto}");
    }
    let fds = protox::compile(PROTOS, ["proto"])?;
    let out = PathBuf::from(std::env::var("OUT_DIR")?);
    std::fs::write(out.join("clickbait_descriptor.bin"), fds.encode_to_vec())?;
    // Counters serialise as they are, for benchmark reports in JSON.
    tonic_prost_build::configure()
        .type_attribute(".clickbait.v1.Counters", "#[derive(serde::Serialize)]")
        .compile_fds(fds)?;
    Ok(())
}
