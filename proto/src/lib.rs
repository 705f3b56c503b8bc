//! gRPC schemas of ClickBAIT (package `clickbait.v1`, service `Edge`) and the
//! tonic/prost code generated from them. The `.proto` files and code
//! generation arrive with the edge server; until then this crate is empty.
