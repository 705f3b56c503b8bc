//! WebRTC video from the edge: one VP8 track and one data channel of
//! overlays per viewer, fed by one encoder for all of them.
//!
//! # Threads and queues
//! ```text
//! publish(frame) --[2 frames, drop oldest]--> encoder thread (libvpx VP8)
//!     --[broadcast of 16 encoded frames]--> one task per viewer --> RTP packets + data-channel message
//! ```
//! - [`VideoHub::publish`] never blocks: the frame goes into a queue of two;
//!   when it is full the oldest waiting frame is dropped and counted
//!   ([`StreamStats::frames_dropped`]).
//! - The encoder thread encodes each frame once (only while some viewer is
//!   connected), whatever the number of viewers.
//! - Each viewer's task reads the encoded frames from a broadcast channel. A
//!   viewer that falls 16 frames behind skips them (counted in
//!   [`StreamStats::viewer_frames_skipped`]) and waits for the key frame it
//!   asks the encoder for; the other viewers are not slowed down.
//! - Overlays go with `try_send` on a data channel whose send buffer is
//!   bounded: a message that does not fit is dropped and counted
//!   ([`StreamStats::overlays_dropped`]) and never delays the video.
//! - A viewer whose connection disconnects (no answer to ICE consent checks
//!   for 5 s: it closed or vanished), fails or closes ends its task and
//!   frees its slot among [`StreamConfig::max_viewers`]; the others go on.
//!   A new viewer, or one that falls behind, gets a key frame at once; the
//!   encoder also makes one every 2 s (the RTCP PLI/FIR of the default
//!   interceptors does not reach the application in `webrtc` 0.21).
//!
//! # Frame identity
//! Every frame has the id its source gave it. Its video packets carry the
//! RTP timestamp [`rtp_timestamp`]`(captured)`: its capture time on the
//! 90 kHz video clock (modulo 2^32), so that a receiver's playout follows
//! real time whatever rate the source keeps; the overlay of the same frame
//! is one JSON text message ([`OverlayMessage`]) that carries both
//! `frame_id` and `rtp_timestamp`:
//! ```json
//! {"frame_id":42,"rtp_timestamp":2743254016,"captured_ms":1798142400000.0,
//!  "detections":[{"x":10.0,"y":20.0,"w":30.0,"h":40.0,"score":0.9}],
//!  "tracker":{"state":"tracking","bbox":{"x":12.0,"y":22.0,"w":28.0,"h":38.0}}}
//! ```
//! A browser matches the `rtpTimestamp` that `requestVideoFrameCallback`
//! reports for a displayed frame to the overlay with the same
//! `rtp_timestamp`; a Rust peer ([`Viewer`]) matches the RTP timestamp of
//! each frame it decodes the same way. The overlay of a frame is sent just
//! before the frame's video, so it is usually there first.
//!
//! # Signalling
//! Non-trickle, one round trip: the viewer creates the offer with a
//! receive-only video transceiver and one data channel (the edge sends the
//! overlays on the first channel the viewer opens), gathers its candidates,
//! and hands the offer's SDP to [`VideoHub::connect`], which answers with
//! an SDP that already holds the edge's host candidates (UDP on
//! [`StreamConfig::udp_addr`], 127.0.0.1 by default; no ICE servers).

mod client;
mod hub;
pub mod overlay;
mod peer;
mod session;
pub mod vp8;

pub use client::{Viewer, ViewerEvent, ViewerFrame};
pub use hub::VideoHub;
pub use overlay::{rtp_timestamp, Overlay, OverlayDetection, OverlayMessage, OverlayTracker, PixelBox};

use serde::Serialize;
use std::net::{Ipv4Addr, SocketAddr};

/// How the edge streams.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StreamConfig {
    /// Frame width in pixels (even); published frames of another size are
    /// rejected and counted.
    pub width: u32,
    /// Frame height in pixels (even).
    pub height: u32,
    /// The source's frame rate: the RTP clock of frame ids and the encoder's
    /// rate control.
    pub fps: u32,
    /// Target bit rate of the VP8 track in kbit/s.
    pub bitrate_kbps: u32,
    /// At most this many viewers at once; [`VideoHub::connect`] refuses more.
    pub max_viewers: usize,
    /// Where each viewer's UDP socket is bound (port 0: a free port each).
    pub udp_addr: SocketAddr,
    /// libvpx encoder threads.
    pub encoder_threads: u32,
}

impl StreamConfig {
    /// 720x720 at 30 fps, 2 Mbit/s, 4 viewers, UDP on 127.0.0.1, one
    /// encoder thread (the edge's other cores detect and train).
    pub fn new(width: u32, height: u32, fps: u32) -> Self {
        Self {
            width,
            height,
            fps,
            bitrate_kbps: 2000,
            max_viewers: 4,
            udp_addr: SocketAddr::from((Ipv4Addr::LOCALHOST, 0)),
            encoder_threads: 1,
        }
    }
}

/// Counters of the stream since the hub started.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct StreamStats {
    /// Viewers connected now.
    pub viewers: usize,
    /// Frames handed to [`VideoHub::publish`].
    pub frames_published: u64,
    /// Frames encoded and sent to the viewers.
    pub frames_encoded: u64,
    /// Frames dropped from the full encoder queue (the oldest first).
    pub frames_dropped: u64,
    /// Frames not encoded because no viewer was connected.
    pub frames_unwatched: u64,
    /// Frames the encoder refused (wrong size, libvpx error).
    pub frames_rejected: u64,
    /// Encoded frames some viewer skipped because it fell behind.
    pub viewer_frames_skipped: u64,
    /// Overlay messages dropped because a viewer's data channel was full
    /// or not open.
    pub overlays_dropped: u64,
    /// Mean time to convert and encode one frame, in milliseconds.
    pub encode_ms_mean: f64,
    /// Time of the last frame's conversion and encoding, in milliseconds.
    pub encode_ms_last: f64,
    /// The last error of the encoder, if any.
    pub last_error: Option<String>,
}

/// Why streaming to a viewer failed.
#[derive(Debug, thiserror::Error)]
pub enum StreamError {
    /// The configuration cannot be streamed (odd size, zero fps...).
    #[error("invalid stream configuration: {0}")]
    InvalidConfig(String),
    /// libvpx refused.
    #[error(transparent)]
    Codec(#[from] vp8::CodecError),
    /// The encoder thread could not be started.
    #[error("starting the encoder thread: {0}")]
    Thread(#[source] std::io::Error),
    /// Already [`StreamConfig::max_viewers`] viewers.
    #[error("already {0} viewers, the most this edge serves")]
    TooManyViewers(usize),
    /// The offer (or answer) is not SDP this peer can use.
    #[error("bad session description: {0}")]
    Sdp(#[source] webrtc::error::Error),
    /// The WebRTC stack failed.
    #[error("webrtc: {0}")]
    WebRtc(#[from] webrtc::error::Error),
    /// A step of the connection did not finish in time.
    #[error("timed out waiting for {0}")]
    Timeout(&'static str),
    /// The connection failed or was closed.
    #[error("the peer connection closed")]
    Closed,
}
