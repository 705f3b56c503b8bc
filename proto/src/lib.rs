//! gRPC schemas of ClickBAIT (package `clickbait.v1`, service `Edge`) and the
//! tonic/prost code generated from them at build time (`build.rs`, with
//! protox: no system protoc). The schema and its documentation are in
//! `proto/clickbait/v1/edge.proto`.

/// Package `clickbait.v1`: the edge server's messages, `edge_server` (the
/// service trait and its tonic server) and `edge_client`.
pub mod v1 {
    tonic::include_proto!("clickbait.v1");

    /// The encoded descriptor set of every schema, for gRPC reflection.
    pub const FILE_DESCRIPTOR_SET: &[u8] = tonic::include_file_descriptor_set!("clickbait_descriptor");
}
