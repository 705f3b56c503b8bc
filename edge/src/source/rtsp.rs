//! An RTSP/H.264 camera: [`RtspSource`] connects to an `rtsp://` URL, plays
//! its first H.264 video stream over TCP-interleaved RTP and hands out the
//! decoded frames as RGB images.
//!
//! The RTSP client (`retina`) is async: it runs on a thread of its own with a
//! current-thread tokio runtime, which also decodes (OpenH264, Cisco's
//! decoder built from source) and converts to RGB, so that
//! [`RtspSource::next_image`] is a plain blocking call for the edge's capture
//! thread. Decoded frames wait in a bounded queue ([`RtspOptions::queue`]);
//! when the reader falls behind, the oldest frame is dropped and counted, so
//! the reader always gets the newest picture the camera sent.
//!
//! Nothing is lost silently: [`RtspStats`] counts the frames received, decoded,
//! skipped by the decoder (before the first key frame, after packet loss until
//! the next key frame, or undecodable) and dropped from the queue.
//!
//! The YUV to RGB conversion assumes BT.601 limited range (what OpenH264's
//! converter implements); a camera that signals BT.709 gets slightly shifted
//! colours.

use image::RgbImage;
use openh264::decoder::Decoder;
use openh264::formats::YUVSource;
use retina::client::{Credentials, Demuxed, PlayOptions, Session, SessionOptions, SetupOptions, Transport};
use retina::codec::{CodecItem, FrameFormat, ParametersRef, VideoFrame};
use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{mpsc, Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use tokio::net::TcpStream;
use tokio::sync::oneshot;
use url::Url;

/// The port of `rtsp://` URLs that name none.
const DEFAULT_PORT: u16 = 554;

/// Why a camera could not be opened or read.
#[derive(Debug, thiserror::Error)]
pub enum RtspError {
    /// The URL does not parse or is not `rtsp://host[:port]/...`.
    #[error("{url:?} is not an RTSP URL: {reason}")]
    BadUrl {
        /// The URL as given.
        url: String,
        /// What is wrong with it.
        reason: String,
    },
    /// No TCP connection to the camera (refused, no route, unknown host).
    #[error("{url}: cannot reach the camera: {source}")]
    Unreachable {
        /// The URL, without credentials.
        url: String,
        /// The connection's error.
        #[source]
        source: std::io::Error,
    },
    /// The camera answered 401: it wants credentials, or refused those sent.
    #[error("{url}: the camera {}", if *.sent_credentials { "refused the user and password in the URL" } else { "requires a user and password (rtsp://USER:PASSWORD@host/...)" })]
    Unauthorized {
        /// The URL, without credentials.
        url: String,
        /// Whether the URL carried a user and password.
        sent_credentials: bool,
    },
    /// The camera offers no H.264 video stream.
    #[error("{url}: no H.264 video stream; the camera offers {offered}")]
    NoH264 {
        /// The URL, without credentials.
        url: String,
        /// The streams it offers, as `media/encoding`.
        offered: String,
    },
    /// The camera did not answer in time.
    #[error("{url}: no answer within {:.1} s while {stage}", timeout.as_secs_f64())]
    Timeout {
        /// The URL, without credentials.
        url: String,
        /// What was waited for.
        stage: &'static str,
        /// How long.
        timeout: Duration,
    },
    /// The RTSP exchange or the RTP stream failed.
    #[error("{url}: {stage} failed: {source}")]
    Rtsp {
        /// The URL, without credentials.
        url: String,
        /// `DESCRIBE`, `SETUP`, `PLAY` or `streaming`.
        stage: &'static str,
        /// Retina's error (it names the packet or message).
        #[source]
        source: retina::Error,
    },
    /// The H.264 decoder could not be created.
    #[error("the H.264 decoder could not start: {0}")]
    Decoder(#[source] openh264::Error),
    /// The camera's thread or its runtime could not be started.
    #[error("the RTSP client thread could not start: {0}")]
    Thread(#[source] std::io::Error),
    /// The camera's thread ended without saying why (a panic: a bug).
    #[error("{url}: the RTSP client thread stopped unexpectedly")]
    ThreadLost {
        /// The URL, without credentials.
        url: String,
    },
}

/// How a camera is read.
#[derive(Clone, Copy, Debug)]
pub struct RtspOptions {
    /// The longest wait for each step of opening (connection, `DESCRIBE`,
    /// `SETUP`, `PLAY`) and for each frame in [`RtspSource::next_image`].
    pub timeout: Duration,
    /// Decoded frames kept for a reader that falls behind (at least 1); the
    /// oldest is dropped when a new one arrives into a full queue.
    pub queue: usize,
}

impl Default for RtspOptions {
    /// 10 s, and 4 frames (about 130 ms at 30 fps).
    fn default() -> Self {
        Self {
            timeout: Duration::from_secs(10),
            queue: 4,
        }
    }
}

/// A camera's counters since it was opened.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RtspStats {
    /// Encoded frames received from the camera.
    pub received: u64,
    /// Frames decoded to RGB.
    pub decoded: u64,
    /// Received frames that gave no image: before the first key frame, after
    /// packet loss until the next key frame, or rejected by the decoder.
    pub skipped: u64,
    /// Decoded frames dropped because the reader fell behind.
    pub dropped: u64,
    /// Time spent in the H.264 decoder, all frames together.
    pub decode_time: Duration,
    /// Time spent converting YUV 4:2:0 to RGB, all frames together.
    pub convert_time: Duration,
}

/// A live RTSP/H.264 camera; see the [module docs](self).
pub struct RtspSource {
    queue: Arc<FrameQueue>,
    counters: Arc<Counters>,
    frame_size: Option<(u32, u32)>,
    url: String,
    timeout: Duration,
    /// Dropping it tells the client thread to stop.
    stop: Option<oneshot::Sender<()>>,
    thread: Option<JoinHandle<()>>,
}

impl RtspSource {
    /// Connects (TCP-interleaved RTP), then `DESCRIBE`, `SETUP` and `PLAY`
    /// the first H.264 video stream, with the default [`RtspOptions`].
    /// A user and password in the URL (`rtsp://USER:PASSWORD@host/path`)
    /// are sent when the camera asks for them.
    pub fn open(url: &str) -> Result<RtspSource, RtspError> {
        Self::open_with(url, RtspOptions::default())
    }

    /// [`open`](Self::open) with other options.
    pub fn open_with(url: &str, options: RtspOptions) -> Result<RtspSource, RtspError> {
        let camera = Camera::parse(url)?;
        let shown = camera.url.to_string();
        let queue = Arc::new(FrameQueue::new(options.queue.max(1)));
        let counters = Arc::new(Counters::default());
        let (opened_tx, opened) = mpsc::channel();
        let (stop, stopped) = oneshot::channel();
        let thread = {
            let (queue, counters) = (queue.clone(), counters.clone());
            std::thread::Builder::new()
                .name("rtsp-client".into())
                .spawn(move || camera.run(options.timeout, &opened_tx, stopped, &queue, &counters))
                .map_err(RtspError::Thread)?
        };
        let frame_size = match opened.recv() {
            Ok(Ok(size)) => size,
            Ok(Err(e)) => return Err(e),
            Err(mpsc::RecvError) => return Err(RtspError::ThreadLost { url: shown }),
        };
        Ok(RtspSource {
            queue,
            counters,
            frame_size,
            url: shown,
            timeout: options.timeout,
            stop: Some(stop),
            thread: Some(thread),
        })
    }

    /// Blocks for the next decoded frame; `Ok(None)` once the camera has
    /// ended the stream (and on every call after it or after an error).
    /// [`RtspError::Timeout`] when no frame came within the timeout: the
    /// stream may still resume, so calling again waits again.
    pub fn next_image(&mut self) -> Result<Option<RgbImage>, RtspError> {
        match self.queue.pop(self.timeout) {
            Popped::Frame(image) => {
                self.frame_size = Some(image.dimensions());
                Ok(Some(image))
            }
            Popped::End(end) => end.map(|()| None),
            Popped::TimedOut => Err(RtspError::Timeout {
                url: self.url.clone(),
                stage: "waiting for a frame",
                timeout: self.timeout,
            }),
        }
    }

    /// The picture's size: from the stream's parameters once it plays, then
    /// that of the last frame read; `None` while neither is known.
    pub fn frame_size(&self) -> Option<(u32, u32)> {
        self.frame_size
    }

    /// The counters so far.
    pub fn stats(&self) -> RtspStats {
        let c = &*self.counters;
        let read = |n: &AtomicU64| n.load(Ordering::Relaxed);
        RtspStats {
            received: read(&c.received),
            decoded: read(&c.decoded),
            skipped: read(&c.skipped),
            dropped: read(&self.queue.dropped),
            decode_time: Duration::from_nanos(read(&c.decode_ns)),
            convert_time: Duration::from_nanos(read(&c.convert_ns)),
        }
    }

    /// The camera's URL, without credentials.
    pub fn url(&self) -> &str {
        &self.url
    }
}

impl Drop for RtspSource {
    fn drop(&mut self) {
        drop(self.stop.take());
        if let Some(thread) = self.thread.take() {
            // Ends at its next poll: the stop signal wakes it.
            let _ = thread.join();
        }
    }
}

/// Counters the client thread writes and [`RtspSource::stats`] reads.
#[derive(Default)]
struct Counters {
    received: AtomicU64,
    decoded: AtomicU64,
    skipped: AtomicU64,
    decode_ns: AtomicU64,
    convert_ns: AtomicU64,
}

impl Counters {
    fn add(counter: &AtomicU64, n: u64) {
        counter.fetch_add(n, Ordering::Relaxed);
    }

    fn add_time(counter: &AtomicU64, since: Instant) {
        Self::add(counter, since.elapsed().as_nanos() as u64);
    }
}

/// The bounded hand-over from the client thread to the reader: drop the
/// oldest frame when full, and the stream's end after the last frame.
struct FrameQueue {
    state: Mutex<QueueState>,
    changed: Condvar,
    capacity: usize,
    dropped: AtomicU64,
}

struct QueueState {
    frames: VecDeque<RgbImage>,
    /// Set once by the client thread: how the stream ended.
    end: Option<Result<(), RtspError>>,
}

enum Popped {
    Frame(RgbImage),
    End(Result<(), RtspError>),
    TimedOut,
}

impl FrameQueue {
    fn new(capacity: usize) -> Self {
        Self {
            state: Mutex::new(QueueState {
                frames: VecDeque::with_capacity(capacity),
                end: None,
            }),
            changed: Condvar::new(),
            capacity,
            dropped: AtomicU64::new(0),
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, QueueState> {
        // The state stays consistent even if a holder panicked: every
        // change is a single push, pop or assignment.
        self.state.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    fn push(&self, image: RgbImage) {
        let mut state = self.lock();
        if state.frames.len() == self.capacity {
            state.frames.pop_front();
            Counters::add(&self.dropped, 1);
        }
        state.frames.push_back(image);
        self.changed.notify_one();
    }

    fn finish(&self, end: Result<(), RtspError>) {
        self.lock().end = Some(end);
        self.changed.notify_one();
    }

    fn pop(&self, timeout: Duration) -> Popped {
        let deadline = Instant::now() + timeout;
        let mut state = self.lock();
        loop {
            if let Some(image) = state.frames.pop_front() {
                return Popped::Frame(image);
            }
            if let Some(end) = &mut state.end {
                // The error once, then a plain end.
                return Popped::End(std::mem::replace(end, Ok(())));
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Popped::TimedOut;
            }
            state = self
                .changed
                .wait_timeout(state, left)
                .unwrap_or_else(|poisoned| poisoned.into_inner())
                .0;
        }
    }
}

/// What the client thread needs to reach a camera.
struct Camera {
    /// Without credentials: retina refuses URLs that carry them.
    url: Url,
    host: url::Host<String>,
    credentials: Option<Credentials>,
}

impl Camera {
    fn parse(given: &str) -> Result<Self, RtspError> {
        let bad = |reason: String| RtspError::BadUrl {
            url: given.to_string(),
            reason,
        };
        let mut url = Url::parse(given).map_err(|e| bad(e.to_string()))?;
        if url.scheme() != "rtsp" {
            return Err(bad(format!("the scheme is {:?}, not \"rtsp\"", url.scheme())));
        }
        let host = url.host().ok_or_else(|| bad("no host".into()))?.to_owned();
        let decode = |s: &str| {
            percent_encoding::percent_decode_str(s)
                .decode_utf8_lossy()
                .into_owned()
        };
        let credentials = (!url.username().is_empty()).then(|| Credentials {
            username: decode(url.username()),
            password: decode(url.password().unwrap_or("")),
        });
        // Cannot fail on a URL with a host.
        let _ = url.set_username("");
        let _ = url.set_password(None);
        Ok(Self {
            url,
            host,
            credentials,
        })
    }

    /// The client thread: opens the camera, reports the outcome on `opened`,
    /// then decodes frames into `queue` until the stream ends or `stop` fires.
    fn run(
        self,
        timeout: Duration,
        opened: &mpsc::Sender<Result<Option<(u32, u32)>, RtspError>>,
        stop: oneshot::Receiver<()>,
        queue: &FrameQueue,
        counters: &Counters,
    ) {
        let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build();
        let runtime = match runtime {
            Ok(runtime) => runtime,
            Err(e) => {
                let _ = opened.send(Err(RtspError::Thread(e)));
                return;
            }
        };
        runtime.block_on(async {
            let started = self.play(timeout).await.and_then(|(session, size)| {
                let decoder = Decoder::new().map_err(RtspError::Decoder)?;
                Ok((session, size, decoder))
            });
            let (session, decoder) = match started {
                Ok((session, size, decoder)) => {
                    let _ = opened.send(Ok(size));
                    (session, decoder)
                }
                Err(e) => {
                    let _ = opened.send(Err(e));
                    return;
                }
            };
            let mut frames = H264Frames::new(decoder, counters);
            let end = self.stream(session, &mut frames, queue, stop).await;
            queue.finish(end);
        });
    }

    /// Connects, `DESCRIBE`, `SETUP` and `PLAY`: the playing session and the
    /// picture size its parameters give.
    async fn play(&self, timeout: Duration) -> Result<(Demuxed, Option<(u32, u32)>), RtspError> {
        let url = self.url.to_string();
        let within = |stage: &'static str| {
            let url = url.clone();
            move |_| RtspError::Timeout { url, stage, timeout }
        };
        let failed = |stage: &'static str| {
            let url = url.clone();
            move |source| RtspError::Rtsp { url, stage, source }
        };
        // Retina's errors are opaque; a first connection of our own tells an
        // unreachable camera apart from one that answers wrongly.
        let port = self.url.port().unwrap_or(DEFAULT_PORT);
        let probe = async {
            match &self.host {
                url::Host::Domain(host) => TcpStream::connect((host.as_str(), port)).await,
                url::Host::Ipv4(ip) => TcpStream::connect((*ip, port)).await,
                url::Host::Ipv6(ip) => TcpStream::connect((*ip, port)).await,
            }
        };
        drop(
            tokio::time::timeout(timeout, probe)
                .await
                .map_err(within("connecting"))?
                .map_err(|source| RtspError::Unreachable {
                    url: url.clone(),
                    source,
                })?,
        );

        let options = SessionOptions::default()
            .creds(self.credentials.clone())
            .user_agent(concat!("clickbait-edge/", env!("CARGO_PKG_VERSION")).into());
        let mut session = tokio::time::timeout(timeout, Session::describe(self.url.clone(), options))
            .await
            .map_err(within("waiting for the DESCRIBE answer"))?
            .map_err(|e| match e.status_code() {
                Some(401) => RtspError::Unauthorized {
                    url: url.clone(),
                    sent_credentials: self.credentials.is_some(),
                },
                _ => failed("DESCRIBE")(e),
            })?;
        let streams = session.streams();
        let index = streams
            .iter()
            .position(|s| s.media() == "video" && s.encoding_name() == "h264")
            .ok_or_else(|| RtspError::NoH264 {
                url: url.clone(),
                offered: match streams {
                    [] => "no stream".into(),
                    _ => streams
                        .iter()
                        .map(|s| format!("{}/{}", s.media(), s.encoding_name()))
                        .collect::<Vec<_>>()
                        .join(", "),
                },
            })?;
        let setup = SetupOptions::default()
            .transport(Transport::default())
            .frame_format(FrameFormat::SIMPLE);
        tokio::time::timeout(timeout, session.setup(index, setup))
            .await
            .map_err(within("waiting for the SETUP answer"))?
            .map_err(failed("SETUP"))?;
        let playing = tokio::time::timeout(timeout, session.play(PlayOptions::default()))
            .await
            .map_err(within("waiting for the PLAY answer"))?
            .map_err(failed("PLAY"))?;
        let demuxed = playing.demuxed().map_err(failed("PLAY"))?;
        let size = match demuxed.streams()[index].parameters() {
            Some(ParametersRef::Video(video)) => Some(video.pixel_dimensions()),
            _ => None,
        };
        Ok((demuxed, size))
    }

    /// Reads the playing session until the camera ends it, it fails, or
    /// `stop` fires (the [`RtspSource`] was dropped).
    async fn stream(
        &self,
        mut session: Demuxed,
        frames: &mut H264Frames<'_>,
        queue: &FrameQueue,
        mut stop: oneshot::Receiver<()>,
    ) -> Result<(), RtspError> {
        use futures::StreamExt;
        loop {
            let item = tokio::select! {
                _ = &mut stop => return Ok(()),
                item = session.next() => item,
            };
            match item {
                None => return Ok(()),
                Some(Err(source)) => {
                    return Err(RtspError::Rtsp {
                        url: self.url.to_string(),
                        stage: "streaming",
                        source,
                    })
                }
                Some(Ok(CodecItem::VideoFrame(frame))) => {
                    if let Some(image) = frames.decode(&frame) {
                        queue.push(image);
                    }
                }
                // RTCP reports and the streams not set up.
                Some(Ok(_)) => {}
            }
        }
    }
}

/// The decoder's side: H.264 access units in, RGB images out, every frame
/// that gives none counted.
struct H264Frames<'a> {
    decoder: Decoder,
    counters: &'a Counters,
    /// Until a key frame: at the start, and after loss or a decoding error,
    /// since the frames that follow reference pictures the decoder lacks.
    need_key_frame: bool,
}

impl<'a> H264Frames<'a> {
    fn new(decoder: Decoder, counters: &'a Counters) -> Self {
        Self {
            decoder,
            counters,
            need_key_frame: true,
        }
    }

    fn decode(&mut self, frame: &VideoFrame) -> Option<RgbImage> {
        let c = self.counters;
        Counters::add(&c.received, 1);
        let key = frame.is_random_access_point();
        if frame.loss() > 0 && !key {
            self.need_key_frame = true;
        }
        if self.need_key_frame && !key {
            Counters::add(&c.skipped, 1);
            return None;
        }
        let start = Instant::now();
        let decoded = self.decoder.decode(frame.data());
        Counters::add_time(&c.decode_ns, start);
        match decoded {
            Ok(Some(yuv)) => {
                self.need_key_frame = false;
                let start = Instant::now();
                let (w, h) = yuv.dimensions();
                // Straight into the image's own buffer: one pass, no copy.
                let mut rgb = vec![0; w * h * 3];
                yuv.write_rgb8(&mut rgb);
                Counters::add_time(&c.convert_ns, start);
                Counters::add(&c.decoded, 1);
                RgbImage::from_raw(w as u32, h as u32, rgb)
            }
            Ok(None) => {
                Counters::add(&c.skipped, 1);
                None
            }
            Err(_) => {
                self.need_key_frame = true;
                Counters::add(&c.skipped, 1);
                None
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn credentials_leave_the_url_and_are_decoded() {
        let camera = Camera::parse("rtsp://op%40drone:p%3Ass@10.0.0.7:8554/cam").unwrap();
        assert_eq!(camera.url.as_str(), "rtsp://10.0.0.7:8554/cam");
        let credentials = camera.credentials.unwrap();
        assert_eq!(
            (credentials.username.as_str(), credentials.password.as_str()),
            ("op@drone", "p:ss")
        );
        assert!(Camera::parse("rtsp://[::1]/cam").unwrap().credentials.is_none());
    }

    #[test]
    fn urls_that_are_not_rtsp_are_refused() {
        for url in ["http://10.0.0.7/cam", "rtsp:/cam", "not a url", ""] {
            let err = RtspSource::open(url).err().unwrap();
            assert!(matches!(err, RtspError::BadUrl { .. }), "{url}: {err}");
        }
    }

    #[test]
    fn a_full_queue_drops_the_oldest_frame_and_counts_it() {
        let queue = FrameQueue::new(2);
        for shade in 1..=3 {
            queue.push(RgbImage::from_pixel(1, 1, image::Rgb([shade; 3])));
        }
        queue.finish(Ok(()));
        let mut shades = vec![];
        while let Popped::Frame(image) = queue.pop(Duration::ZERO) {
            shades.push(image.get_pixel(0, 0)[0]);
        }
        assert_eq!(shades, [2, 3]);
        assert_eq!(queue.dropped.load(Ordering::Relaxed), 1);
        assert!(matches!(queue.pop(Duration::ZERO), Popped::End(Ok(()))));
    }

    #[test]
    fn an_empty_queue_times_out_then_reports_the_error_once() {
        let queue = FrameQueue::new(1);
        assert!(matches!(queue.pop(Duration::from_millis(20)), Popped::TimedOut));
        queue.finish(Err(RtspError::ThreadLost {
            url: "rtsp://x/".into(),
        }));
        assert!(matches!(
            queue.pop(Duration::ZERO),
            Popped::End(Err(RtspError::ThreadLost { .. }))
        ));
        assert!(matches!(queue.pop(Duration::ZERO), Popped::End(Ok(()))));
    }
}
