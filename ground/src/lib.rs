//! The ClickBAIT ground station: an axum server for the operator's browser
//! page (`web/`) that links to one edge or a fleet of them over gRPC.
//!
//! - [`fleet`]: one link per edge (connect, `Status`, the `Subscribe` and
//!   `TrainingReports` streams, retry with backoff) and the [`fleet::EdgeView`]
//!   each link keeps up to date;
//! - [`events`]: what the station tells its pages ([`events::Event`]), as the
//!   `/api/events` WebSocket sends it;
//! - [`http`]: the HTTP API of `docs/reference/ground-api.md` and the page's
//!   static files;
//! - [`flight`]: this run's flight in the journal, fed by the handlers and
//!   the fleet's reports;
//! - [`journal`]: the flight journal, every click, box, trained frame and
//!   round in SQLite on the station's disk;
//! - [`export`]: a flight's labels as COCO, Pascal VOC or YOLO files.
//!
//! State is passed explicitly: the HTTP handlers share an [`http::AppState`]
//! holding an `Arc<Fleet>`; nothing is global.

pub mod events;
pub mod export;
pub mod fleet;
pub mod flight;
pub mod http;
pub mod journal;
