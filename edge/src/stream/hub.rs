//! The hub: the frame queue, the encoder thread and the viewers' shared state.

use super::overlay::{rtp_timestamp, Overlay, OverlayMessage};
use super::vp8::{Encoder, EncoderConfig};
use super::{session, StreamConfig, StreamError, StreamStats};
use bytes::Bytes;
use image::RgbImage;
use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Instant, SystemTime, UNIX_EPOCH};
use tokio::sync::{broadcast, Semaphore};

/// Frames waiting for the encoder at most; a newer frame pushes out the oldest.
const ENCODER_QUEUE: usize = 2;
/// Encoded frames a viewer may fall behind before it skips ahead.
const VIEWER_BACKLOG: usize = 16;

/// One frame encoded once for every viewer.
pub(crate) struct EncodedFrame {
    /// Its RTP timestamp (from its frame id).
    pub rtp_timestamp: u32,
    /// Whether a viewer can start decoding with it.
    pub keyframe: bool,
    /// The VP8 bitstream.
    pub data: Bytes,
    /// Its [`OverlayMessage`] as JSON.
    pub overlay_json: String,
}

struct Pending {
    frame_id: u64,
    captured: SystemTime,
    image: Arc<RgbImage>,
    overlay: Overlay,
}

#[derive(Default)]
struct Queue {
    frames: VecDeque<Pending>,
    closed: bool,
}

#[derive(Default)]
pub(crate) struct Counters {
    pub viewers: AtomicUsize,
    pub frames_published: AtomicU64,
    pub frames_encoded: AtomicU64,
    pub frames_dropped: AtomicU64,
    pub frames_unwatched: AtomicU64,
    pub frames_rejected: AtomicU64,
    pub viewer_frames_skipped: AtomicU64,
    pub overlays_dropped: AtomicU64,
    encode_us_total: AtomicU64,
    encode_us_last: AtomicU64,
}

/// What the encoder thread and the viewers' tasks share.
pub(crate) struct Shared {
    pub config: StreamConfig,
    queue: Mutex<Queue>,
    ready: Condvar,
    /// Kept only to subscribe new viewers; the encoder thread owns the sender,
    /// so the viewers' streams end when it stops.
    frames: Mutex<broadcast::Receiver<Arc<EncodedFrame>>>,
    /// Set by a viewer that needs a key frame (a new or a lagging one).
    pub keyframe_wanted: AtomicBool,
    pub counters: Counters,
    last_error: Mutex<Option<String>>,
    pub viewer_slots: Arc<Semaphore>,
}

impl Shared {
    /// A new subscription to the encoded frames, from the next one on.
    pub fn subscribe(&self) -> broadcast::Receiver<Arc<EncodedFrame>> {
        lock(&self.frames).resubscribe()
    }
}

/// The edge's video stream: hand it frames, connect viewers to it.
///
/// Cheap to clone; the encoder thread stops when the last clone is dropped,
/// and every viewer's connection closes after it.
#[derive(Clone)]
pub struct VideoHub {
    shared: Arc<Shared>,
    _encoder: Arc<EncoderThread>,
}

impl VideoHub {
    /// Checks the configuration, opens the encoder and starts its thread.
    pub fn new(config: StreamConfig) -> Result<VideoHub, StreamError> {
        if config.max_viewers == 0 {
            return Err(StreamError::InvalidConfig("max_viewers is 0".into()));
        }
        if config.fps == 0 {
            return Err(StreamError::InvalidConfig("fps is 0".into()));
        }
        let encoder = Encoder::new(&EncoderConfig {
            width: config.width,
            height: config.height,
            fps: config.fps,
            bitrate_kbps: config.bitrate_kbps,
            threads: config.encoder_threads,
            // A key frame every 2 s at least: the longest a browser that lost
            // a packet waits for a clean picture.
            keyframe_interval: 2 * config.fps,
        })?;
        let (sender, receiver) = broadcast::channel(VIEWER_BACKLOG);
        let shared = Arc::new(Shared {
            config,
            queue: Mutex::default(),
            ready: Condvar::new(),
            frames: Mutex::new(receiver),
            keyframe_wanted: AtomicBool::new(true),
            counters: Counters::default(),
            last_error: Mutex::default(),
            viewer_slots: Arc::new(Semaphore::new(config.max_viewers)),
        });
        let thread_shared = Arc::clone(&shared);
        let handle = std::thread::Builder::new()
            .name("stream-encoder".into())
            .spawn(move || encode_frames(&thread_shared, encoder, sender))
            .map_err(StreamError::Thread)?;
        Ok(VideoHub {
            _encoder: Arc::new(EncoderThread {
                shared: Arc::clone(&shared),
                handle: Some(handle),
            }),
            shared,
        })
    }

    /// Hands a frame to the encoder. Never blocks: when two frames already
    /// wait, the oldest of them is dropped (and counted).
    pub fn publish(&self, frame_id: u64, captured: SystemTime, image: Arc<RgbImage>, overlay: Overlay) {
        let counters = &self.shared.counters;
        counters.frames_published.fetch_add(1, Ordering::Relaxed);
        let mut queue = lock(&self.shared.queue);
        if queue.frames.len() >= ENCODER_QUEUE {
            queue.frames.pop_front();
            counters.frames_dropped.fetch_add(1, Ordering::Relaxed);
        }
        queue.frames.push_back(Pending {
            frame_id,
            captured,
            image,
            overlay,
        });
        drop(queue);
        self.shared.ready.notify_one();
    }

    /// Signalling: answers a viewer's SDP offer with this edge's SDP answer,
    /// candidates included (non-trickle), and starts streaming to the
    /// viewer once it connects. Refused beyond [`StreamConfig::max_viewers`].
    pub async fn connect(&self, offer_sdp: String) -> Result<String, StreamError> {
        session::connect(Arc::clone(&self.shared), offer_sdp).await
    }

    /// The stream's counters.
    pub fn stats(&self) -> StreamStats {
        let c = &self.shared.counters;
        let encoded = c.frames_encoded.load(Ordering::Relaxed);
        let total_us = c.encode_us_total.load(Ordering::Relaxed);
        StreamStats {
            viewers: c.viewers.load(Ordering::Relaxed),
            frames_published: c.frames_published.load(Ordering::Relaxed),
            frames_encoded: encoded,
            frames_dropped: c.frames_dropped.load(Ordering::Relaxed),
            frames_unwatched: c.frames_unwatched.load(Ordering::Relaxed),
            frames_rejected: c.frames_rejected.load(Ordering::Relaxed),
            viewer_frames_skipped: c.viewer_frames_skipped.load(Ordering::Relaxed),
            overlays_dropped: c.overlays_dropped.load(Ordering::Relaxed),
            encode_ms_mean: if encoded == 0 {
                0.0
            } else {
                total_us as f64 / encoded as f64 / 1000.0
            },
            encode_ms_last: c.encode_us_last.load(Ordering::Relaxed) as f64 / 1000.0,
            last_error: lock(&self.shared.last_error).clone(),
        }
    }
}

/// Stops and joins the encoder thread when the last hub is gone (the
/// viewers' tasks hold only [`Shared`], so they end after it).
pub(crate) struct EncoderThread {
    shared: Arc<Shared>,
    handle: Option<JoinHandle<()>>,
}

impl Drop for EncoderThread {
    fn drop(&mut self) {
        lock(&self.shared.queue).closed = true;
        self.shared.ready.notify_one();
        if let Some(handle) = self.handle.take() {
            // The thread only finishes the frame it is encoding.
            let _ = handle.join();
        }
    }
}

/// The encoder thread: takes the newest frames, encodes each once and hands
/// it to every viewer.
fn encode_frames(shared: &Shared, mut encoder: Encoder, sender: broadcast::Sender<Arc<EncodedFrame>>) {
    let counters = &shared.counters;
    let mut pts = 0i64;
    while let Some(frame) = next_frame(shared) {
        if counters.viewers.load(Ordering::Relaxed) == 0 {
            counters.frames_unwatched.fetch_add(1, Ordering::Relaxed);
            continue;
        }
        let keyframe = shared.keyframe_wanted.swap(false, Ordering::Relaxed);
        let start = Instant::now();
        let encoded = match encoder.encode(&frame.image, pts, keyframe) {
            Ok(encoded) => encoded,
            Err(error) => {
                counters.frames_rejected.fetch_add(1, Ordering::Relaxed);
                *lock(&shared.last_error) = Some(format!("frame {}: {error}", frame.frame_id));
                shared.keyframe_wanted.fetch_or(keyframe, Ordering::Relaxed);
                continue;
            }
        };
        let micros = start.elapsed().as_micros() as u64;
        pts += 1;
        counters.encode_us_total.fetch_add(micros, Ordering::Relaxed);
        counters.encode_us_last.store(micros, Ordering::Relaxed);
        let rtp_timestamp = rtp_timestamp(frame.captured);
        let message = OverlayMessage {
            frame_id: frame.frame_id,
            rtp_timestamp,
            captured_ms: frame
                .captured
                .duration_since(UNIX_EPOCH)
                .map_or(0.0, |d| d.as_secs_f64() * 1000.0),
            overlay: frame.overlay,
        };
        let overlay_json = serde_json::to_string(&message).expect("an overlay serialises to JSON");
        counters.frames_encoded.fetch_add(1, Ordering::Relaxed);
        // No receiver (every viewer just left) is not an error.
        let _ = sender.send(Arc::new(EncodedFrame {
            rtp_timestamp,
            keyframe: encoded.keyframe,
            data: Bytes::from(encoded.data),
            overlay_json,
        }));
    }
}

/// Waits for the next frame; `None` once the hub is closed.
fn next_frame(shared: &Shared) -> Option<Pending> {
    let mut queue = lock(&shared.queue);
    loop {
        if queue.closed {
            return None;
        }
        if let Some(frame) = queue.frames.pop_front() {
            return Some(frame);
        }
        queue = shared
            .ready
            .wait(queue)
            .unwrap_or_else(|poisoned| poisoned.into_inner());
    }
}

/// Locks a mutex whose data stays consistent even if a holder panicked
/// (counters and queues only).
fn lock<T>(mutex: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    mutex.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}
