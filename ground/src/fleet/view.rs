//! What the station knows of one edge, as the API shows it.

use clickbait_proto::v1 as pb;
use serde::{Deserialize, Serialize};

/// The state of a link to an edge.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LinkState {
    /// Added, first attempt under way.
    Connecting,
    /// `Status` answered and both streams are open.
    Live,
    /// The link failed; it is retried (see `retry_in_s`).
    Lost,
}

/// A box in frame pixels, as JSON.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct BoxJson {
    /// Left.
    pub x: f64,
    /// Top.
    pub y: f64,
    /// Width.
    pub w: f64,
    /// Height.
    pub h: f64,
}

impl From<pb::BoundingBox> for BoxJson {
    fn from(b: pb::BoundingBox) -> Self {
        Self {
            x: b.x,
            y: b.y,
            w: b.w,
            h: b.h,
        }
    }
}

/// One edge of the fleet (`EdgeView` in `docs/reference/ground-api.md`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EdgeView {
    /// The station's id for it (`e1`, `e2`, ... in the order added).
    pub id: String,
    /// Where it is reached.
    pub url: String,
    /// The link's state.
    pub link: LinkState,
    /// Seconds until the next attempt while `lost`.
    pub retry_in_s: Option<f64>,
    /// The last link error, empty while live.
    pub error: String,
    /// The edge's `--name`.
    pub name: String,
    /// Its stable id from `Status`.
    pub edge_id: String,
    /// Its detector configuration.
    pub model: String,
    /// Its frame source.
    pub source: String,
    /// Frame width in pixels.
    pub frame_width: u32,
    /// Frame height in pixels.
    pub frame_height: u32,
    /// The published model's version.
    pub model_version: u64,
    /// The engine's state (`WAITING`, `TRACKING`).
    pub state: String,
    /// Whether training is paused.
    pub training_paused: bool,
    /// `Subscribe` updates received over the last second.
    pub fps: f64,
    /// Rounds finished.
    pub rounds: u64,
    /// Clicks accepted.
    pub clicks: u64,
    /// The sum of the edge's drop counters.
    pub drops: u64,
    /// Whether a report carried an AP (the edge has a test folder).
    pub has_test: bool,
    /// The latest AP a report carried.
    pub ap: Option<f64>,
}

impl EdgeView {
    /// A new edge, before its first answer.
    pub(super) fn new(id: String, url: String) -> Self {
        Self {
            id,
            url,
            link: LinkState::Connecting,
            retry_in_s: None,
            error: String::new(),
            name: String::new(),
            edge_id: String::new(),
            model: String::new(),
            source: String::new(),
            frame_width: 0,
            frame_height: 0,
            model_version: 0,
            state: state_name(pb::EngineState::Unspecified as i32).into(),
            training_paused: false,
            fps: 0.0,
            rounds: 0,
            clicks: 0,
            drops: 0,
            has_test: false,
            ap: None,
        }
    }

    /// Takes what `Status` tells.
    pub(super) fn status(&mut self, s: &pb::StatusReply) {
        self.name.clone_from(&s.name);
        self.edge_id.clone_from(&s.id);
        self.model.clone_from(&s.model);
        self.source.clone_from(&s.source);
        self.frame_width = s.frame_width;
        self.frame_height = s.frame_height;
        self.model_version = s.model_version;
        self.state = state_name(s.state).into();
        self.training_paused = s.training_paused;
        self.counters(s.counters.as_ref());
    }

    /// Takes the training counters.
    pub(super) fn counters(&mut self, c: Option<&pb::Counters>) {
        let Some(c) = c else { return };
        self.rounds = c.rounds_finished;
        self.clicks = c.clicks;
        self.drops = drops(c);
    }
}

/// Every drop counter summed: what the edge lost on the way.
fn drops(c: &pb::Counters) -> u64 {
    c.events_dropped + c.clicks_replaced + c.frames_dropped_capture + c.frames_dropped_engine + c.lagged
}

/// An engine state's name as the API shows it (`TRACKING`, not
/// `ENGINE_STATE_TRACKING`).
pub fn state_name(state: i32) -> &'static str {
    let name = pb::EngineState::try_from(state)
        .unwrap_or(pb::EngineState::Unspecified)
        .as_str_name();
    name.strip_prefix("ENGINE_STATE_").unwrap_or(name)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn states_are_named_without_their_prefix() {
        assert_eq!(state_name(pb::EngineState::Tracking as i32), "TRACKING");
        assert_eq!(state_name(pb::EngineState::Waiting as i32), "WAITING");
        assert_eq!(state_name(99), "UNSPECIFIED");
    }

    #[test]
    fn drops_sum_every_drop_counter() {
        let c = pb::Counters {
            events_dropped: 1,
            clicks_replaced: 2,
            frames_dropped_capture: 4,
            frames_dropped_engine: 8,
            lagged: 16,
            tracker_failures: 32,
            round_errors: 64,
            ..Default::default()
        };
        assert_eq!(drops(&c), 31);
    }

    #[test]
    fn a_view_serialises_with_the_api_keys() {
        let view = EdgeView::new("e1".into(), "http://127.0.0.1:1".into());
        let json = serde_json::to_value(&view).unwrap();
        assert_eq!(json["link"], "connecting");
        assert_eq!(json["retry_in_s"], serde_json::Value::Null);
        assert_eq!(json["ap"], serde_json::Value::Null);
        for key in [
            "frame_width",
            "model_version",
            "training_paused",
            "fps",
            "drops",
            "has_test",
        ] {
            assert!(json.get(key).is_some(), "{key}");
        }
    }
}
