//! What the station tells its pages: the messages of the `/api/events`
//! WebSocket, one JSON object each, tagged by `type`.

use crate::fleet::{BoxJson, EdgeView};
use serde::{Deserialize, Serialize};

/// One message to every page.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "lowercase")]
pub enum Event {
    /// The whole fleet: on every change of a link and at least once a second.
    Fleet {
        /// Every edge, in the order added.
        edges: Vec<EdgeView>,
    },
    /// A training report of one edge.
    Report(ReportEvent),
    /// A command of some client was acknowledged.
    Click(ClickEvent),
}

/// A finished round (or an AP evaluation) on an edge.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReportEvent {
    /// The edge's station id.
    pub edge: String,
    /// The round's number (0 for a report of AP alone).
    pub round: u64,
    /// The round's loss, before its step.
    pub loss: f64,
    /// The model version it published.
    pub model_version: u64,
    /// Whether a user's click made the round.
    pub clicked: bool,
    /// Rounds finished so far.
    pub rounds: u64,
    /// Clicks accepted so far.
    pub clicks: u64,
    /// AP on the edge's test folder, when this report carries one.
    pub ap: Option<f64>,
    /// Empty unless the round failed.
    pub error: String,
}

/// What an acknowledged click, negative click or undo was.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ClickKind {
    /// The target is here.
    Click,
    /// This detection is wrong.
    Negative,
    /// The last click was taken back.
    Undo,
}

/// An acknowledged click, negative click or undo.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ClickEvent {
    /// The edge's station id.
    pub edge: String,
    /// The click's id (for an undo, the undone click's).
    pub click_id: u64,
    /// The frame it was made on.
    pub frame_id: u64,
    /// Which command.
    pub kind: ClickKind,
    /// The click's box, the negative click's region; none for an undo.
    #[serde(rename = "box")]
    pub bbox: Option<BoxJson>,
}
