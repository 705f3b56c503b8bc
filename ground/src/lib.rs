//! The ClickBAIT ground station: an axum server for the operator's browser UI
//! (`web/`) that talks to one edge or a fleet over gRPC.
//!
//! - [`journal`]: the flight journal, every click, box, trained frame and
//!   round in SQLite on the station's disk;
//! - [`export`]: a flight's labels as COCO, Pascal VOC or YOLO files.

pub mod export;
pub mod journal;
