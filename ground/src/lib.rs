//! The ClickBAIT ground station: an axum server for the operator's browser UI
//! (`web/`) that talks to one edge or a fleet over gRPC. Filled by the ground
//! station issue; the crate is here so the workspace has its final shape.
