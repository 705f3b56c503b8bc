//! What the data channel carries: per frame, the boxes to draw on it, keyed
//! by the frame id and by the RTP timestamp the frame's video packets carry.

use serde::{Deserialize, Serialize};

/// RTP clock rate of video (RFC 7741 for VP8): 90 kHz.
pub const VIDEO_CLOCK_RATE: u64 = 90_000;

/// The RTP timestamp of frame `frame_id` at `fps`: `frame_id * 90000 / fps`,
/// modulo 2^32 (RTP timestamps wrap; at 30 fps after 13 h 15 min).
pub fn rtp_timestamp(frame_id: u64, fps: u32) -> u32 {
    let ticks = frame_id as u128 * VIDEO_CLOCK_RATE as u128 / fps.max(1) as u128;
    ticks as u32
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
    /// The RTP timestamp of the frame's video packets
    /// ([`rtp_timestamp`] of `frame_id`): what a browser's
    /// `requestVideoFrameCallback` reports as `rtpTimestamp`.
    pub rtp_timestamp: u32,
    /// When the frame was captured, in milliseconds since the Unix epoch.
    pub captured_ms: f64,
    /// What to draw.
    #[serde(flatten)]
    pub overlay: Overlay,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rtp_timestamps_step_by_the_frame_period_and_wrap() {
        assert_eq!(rtp_timestamp(0, 30), 0);
        assert_eq!(rtp_timestamp(1, 30), 3000);
        assert_eq!(rtp_timestamp(10, 25), 36_000);
        // 7 fps does not divide 90 kHz: still distinct and increasing.
        let ts: Vec<u32> = (0..8).map(|id| rtp_timestamp(id, 7)).collect();
        assert!(ts.windows(2).all(|w| w[0] < w[1]), "{ts:?}");
        let wrap = (1u64 << 32) / 3000 + 1;
        assert_eq!(rtp_timestamp(wrap, 30), ((wrap * 3000) % (1 << 32)) as u32);
    }

    #[test]
    fn a_message_is_flat_json_with_both_keys() {
        let message = OverlayMessage {
            frame_id: 7,
            rtp_timestamp: rtp_timestamp(7, 30),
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
        assert_eq!(json["rtp_timestamp"], 21_000);
        assert_eq!(json["detections"][0]["x"], 1.0);
        assert_eq!(json["detections"][0]["score"], 0.5);
        assert_eq!(json["tracker"]["state"], "tracking");
        let back: OverlayMessage = serde_json::from_value(json).unwrap();
        assert_eq!(back, message);
    }
}
