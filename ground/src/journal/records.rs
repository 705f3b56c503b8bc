//! What the journal stores, as the ground station's handlers hand it over
//! and read it back.

use rusqlite::types::{FromSql, FromSqlError, FromSqlResult, ToSql, ToSqlOutput, ValueRef};
use std::fmt;

/// A flight: one run of the ground station.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct FlightId(pub i64);

/// A click (positive or negative) in the journal; ids count up across
/// flights.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct ClickId(pub i64);

impl fmt::Display for FlightId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.0.fmt(f)
    }
}

impl fmt::Display for ClickId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.0.fmt(f)
    }
}

/// A box: x, y, width, height in the frame's pixels, origin top-left.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BBox {
    /// Left edge.
    pub x: f64,
    /// Top edge.
    pub y: f64,
    /// Width.
    pub w: f64,
    /// Height.
    pub h: f64,
}

/// What an operator's click said.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ClickKind {
    /// "The target is here."
    Click,
    /// "This detection is wrong."
    Negative,
}

/// Why a frame entered training on the edge.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum FrameKind {
    /// The frame a click was made on.
    Click,
    /// A frame the tracker followed the clicked target on.
    Track,
    /// A negative click's frame: its region trained as background.
    Negative,
}

impl ClickKind {
    /// The word stored (and shown in the API).
    pub fn as_str(self) -> &'static str {
        match self {
            ClickKind::Click => "click",
            ClickKind::Negative => "negative",
        }
    }
}

impl FrameKind {
    /// The word stored.
    pub fn as_str(self) -> &'static str {
        match self {
            FrameKind::Click => "click",
            FrameKind::Track => "track",
            FrameKind::Negative => "negative",
        }
    }

    /// The kind of click a frame of this kind descends from.
    pub fn click_kind(self) -> ClickKind {
        match self {
            FrameKind::Click | FrameKind::Track => ClickKind::Click,
            FrameKind::Negative => ClickKind::Negative,
        }
    }
}

/// An edge of the fleet, under the id the ground station gave it.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct EdgeRecord {
    /// The ground station's id for it (`"e1"`).
    pub ground_id: String,
    /// Where it is reached.
    pub url: String,
    /// Its `Status` name (empty until known).
    pub name: String,
    /// Its `Status` id (empty until known).
    pub edge_id: String,
}

/// A click to record.
#[derive(Clone, Debug, PartialEq)]
pub struct NewClick {
    /// The ground station's id of the edge it went to.
    pub edge: String,
    /// The frame it was made on.
    pub frame_id: u64,
    /// Column, in the frame's pixels.
    pub x: f64,
    /// Row.
    pub y: f64,
    /// Positive or negative.
    pub kind: ClickKind,
    /// The box the edge answered (the segmenter's box or the negative
    /// region), when already known: the click is then acknowledged.
    pub bbox: Option<BBox>,
    /// The edge's number for the click (`ClickReply.click`), when known.
    pub edge_click: Option<u64>,
}

/// A click as recorded.
#[derive(Clone, Debug, PartialEq)]
pub struct Click {
    /// Its id.
    pub id: ClickId,
    /// Its flight.
    pub flight: FlightId,
    /// The click as it was recorded (with its box once acknowledged).
    pub click: NewClick,
    /// Whether the operator undid it.
    pub undone: bool,
    /// When it was recorded.
    pub recorded_at_ms: u64,
    /// When its box was recorded (`None`: the edge never answered).
    pub acknowledged_at_ms: Option<u64>,
}

/// A frame the edge trained on, with the frame itself.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainedFrame {
    /// The ground station's id of the edge.
    pub edge: String,
    /// The edge's number of the click it descends from.
    pub edge_click: u64,
    /// The edge's frame id.
    pub frame_id: u64,
    /// Why it trained.
    pub kind: FrameKind,
    /// The target's box (or the negative region).
    pub bbox: BBox,
    /// Frame width in pixels.
    pub width: u32,
    /// Frame height.
    pub height: u32,
    /// The frame as JPEG.
    pub jpeg: Vec<u8>,
}

/// A trained frame as recorded, tied to its click where the journal has it.
#[derive(Clone, Debug, PartialEq)]
pub struct StoredFrame {
    /// Its row id (unique in the journal).
    pub id: i64,
    /// The click it descends from (`None`: the click never reached the
    /// journal, e.g. it came from another ground station).
    pub click: Option<ClickId>,
    /// The frame.
    pub frame: TrainedFrame,
}

/// A finished training round on an edge (or an AP evaluation).
#[derive(Clone, Debug, PartialEq)]
pub struct RoundRecord {
    /// The ground station's id of the edge.
    pub edge: String,
    /// The edge's round number (0 for an AP report alone).
    pub round: u64,
    /// The round's loss (`None` when it failed or for an AP report).
    pub loss: Option<f64>,
    /// The model version it published (or was evaluated).
    pub model_version: u64,
    /// AP on the edge's test folder, when evaluated.
    pub ap: Option<f64>,
    /// When it was reported.
    pub at_ms: u64,
}

/// A flight as recorded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Flight {
    /// Its id.
    pub id: FlightId,
    /// When the ground station started it.
    pub started_at_ms: u64,
}

fn parse_kind<T>(value: ValueRef<'_>, kinds: &[(&str, T)]) -> FromSqlResult<T>
where
    T: Copy,
{
    let word = value.as_str()?;
    kinds
        .iter()
        .find(|(w, _)| *w == word)
        .map(|&(_, k)| k)
        .ok_or_else(|| FromSqlError::Other(format!("unknown kind {word:?}").into()))
}

impl ToSql for ClickKind {
    fn to_sql(&self) -> rusqlite::Result<ToSqlOutput<'_>> {
        Ok(self.as_str().into())
    }
}

impl FromSql for ClickKind {
    fn column_result(value: ValueRef<'_>) -> FromSqlResult<Self> {
        parse_kind(value, &[("click", Self::Click), ("negative", Self::Negative)])
    }
}

impl ToSql for FrameKind {
    fn to_sql(&self) -> rusqlite::Result<ToSqlOutput<'_>> {
        Ok(self.as_str().into())
    }
}

impl FromSql for FrameKind {
    fn column_result(value: ValueRef<'_>) -> FromSqlResult<Self> {
        parse_kind(
            value,
            &[
                ("click", Self::Click),
                ("track", Self::Track),
                ("negative", Self::Negative),
            ],
        )
    }
}

/// A model version an edge ran in a flight.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ModelVersion {
    /// The ground station's id of the edge.
    pub edge: String,
    /// The edge's model version.
    pub version: u64,
    /// Why it changed (`"round"`, `"reset"`, `"undo"`, `"push"`).
    pub cause: String,
    /// When it was recorded.
    pub at_ms: u64,
}
