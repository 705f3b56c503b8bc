//! What the data channel carries: per frame, the boxes to draw on it, keyed
//! by the frame id and by the RTP timestamp the frame's video packets carry.

use serde::{Deserialize, Serialize};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

/// RTP clock rate of video (RFC 7741 for VP8): 90 kHz.
pub const VIDEO_CLOCK_RATE: u64 = 90_000;

/// The RTP timestamp of a frame captured at `captured`: the 90 kHz clock
/// since the Unix epoch, modulo 2^32 (RTP timestamps wrap, every 13 h 15
/// min). The sampling instant, as RTP means it, rather than the frame's
/// place in a nominal frame rate: a receiver paces its playout by these
/// timestamps, and a source that slows down (a replay rendering its first
/// loop, a camera that skips) must not look to it like a clock running
/// slow, which Chromium answers by buffering seconds of video.
pub fn rtp_timestamp(captured: SystemTime) -> u32 {
    let micros = captured.duration_since(UNIX_EPOCH).map_or(0, |d| d.as_micros());
    (micros * VIDEO_CLOCK_RATE as u128 / 1_000_000) as u32
}

/// A box in frame pixels: left, top, width, height.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PixelBox {
    /// Left edge.
    pub x: f32,
    /// Top edge.
    pub y: f32,
    /// Width.
    pub w: f32,
    /// Height.
    pub h: f32,
}

/// One detection of the detector on this frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct OverlayDetection {
    /// Where.
    #[serde(flatten)]
    pub bbox: PixelBox,
    /// Its score in [0, 1].
    pub score: f32,
}

/// The tracker on this frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OverlayTracker {
    /// The engine's state, e.g. `tracking`, `lost`, `idle`.
    pub state: String,
    /// The tracked box, when the tracker has one.
    pub bbox: Option<PixelBox>,
}

/// Per-frame metadata the edge draws nothing of itself: the viewer draws
/// it over the video frame of the same id.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Overlay {
    /// The detector's boxes after NMS.
    pub detections: Vec<OverlayDetection>,
    /// The tracker's box and state, `None` when no tracker runs.
    pub tracker: Option<OverlayTracker>,
}

/// One data-channel message (a JSON text message): an [`Overlay`] with the
/// identity of its frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OverlayMessage {
    /// The frame's id (the source's, counting up from 0).
    pub frame_id: u64,
    /// The RTP timestamp of the frame's video packets ([`rtp_timestamp`]
    /// of its capture time): what a browser's `requestVideoFrameCallback`
    /// reports as `rtpTimestamp`, by which a viewer finds the overlay of
    /// the frame on screen.
    pub rtp_timestamp: u32,
    /// When the frame was captured, in milliseconds since the Unix epoch.
    pub captured_ms: f64,
    /// What to draw.
    #[serde(flatten)]
    pub overlay: Overlay,
}

impl OverlayMessage {
    /// When the frame was captured (`captured_ms`, to the microsecond).
    pub fn captured(&self) -> SystemTime {
        UNIX_EPOCH + Duration::from_secs_f64(self.captured_ms.max(0.0) / 1000.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use std::time::Duration;

    fn at_micros(micros: u64) -> SystemTime {
        UNIX_EPOCH + Duration::from_micros(micros)
    }

    #[test]
    fn rtp_timestamps_follow_the_capture_clock_and_wrap() {
        assert_eq!(rtp_timestamp(at_micros(0)), 0);
        assert_eq!(rtp_timestamp(at_micros(1_000_000)), 90_000);
        // 1/25 s later, whatever the frame's number.
        let (t, next) = (at_micros(10_000_000), at_micros(10_040_000));
        assert_eq!(rtp_timestamp(next) - rtp_timestamp(t), 3600);
        // The 32-bit clock wraps after 2^32 / 90 kHz seconds.
        let wrap_micros = (1u64 << 32) * 1_000_000 / 90_000;
        assert!(rtp_timestamp(at_micros(wrap_micros + 1_000_000)).abs_diff(90_000) <= 1);
        assert_eq!(rtp_timestamp(UNIX_EPOCH - Duration::from_secs(1)), 0);
    }

    #[test]
    fn a_message_is_flat_json_with_both_keys() {
        let message = OverlayMessage {
            frame_id: 7,
            rtp_timestamp: rtp_timestamp(at_micros(280_000)),
            captured_ms: 1.5,
            overlay: Overlay {
                detections: vec![OverlayDetection {
                    bbox: PixelBox {
                        x: 1.0,
                        y: 2.0,
                        w: 3.0,
                        h: 4.0,
                    },
                    score: 0.5,
                }],
                tracker: Some(OverlayTracker {
                    state: "tracking".into(),
                    bbox: None,
                }),
            },
        };
        let json = serde_json::to_value(&message).unwrap();
        assert_eq!(json["frame_id"], 7);
        assert_eq!(json["rtp_timestamp"], 25_200);
        assert_eq!(json["detections"][0]["x"], 1.0);
        assert_eq!(json["detections"][0]["score"], 0.5);
        assert_eq!(json["tracker"]["state"], "tracking");
        let back: OverlayMessage = serde_json::from_value(json).unwrap();
        assert_eq!(back, message);
    }
}
