//! The edge's WebRTC stream watched by real peers on loopback: each viewer
//! decodes the VP8 track with libvpx and matches every decoded frame to the
//! overlay of the same frame id by its RTP timestamp; a second viewer joins,
//! the first leaves, and the second keeps getting frames.

use clickbait_edge::stream::{
    rtp_timestamp, Overlay, OverlayDetection, OverlayMessage, PixelBox, StreamConfig, StreamError, VideoHub,
    Viewer, ViewerEvent, ViewerFrame,
};
use image::{Rgb, RgbImage};
use std::collections::HashMap;
use std::net::{Ipv4Addr, SocketAddr};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, SystemTime};
use tokio::time::timeout;

const SIDE: u32 = 64;
const FPS: u32 = 30;

/// Each frame is one flat grey whose level follows from its id, so a
/// decoded frame shows which frame it is.
fn level(frame_id: u64) -> u8 {
    (40 + frame_id * 53 % 180) as u8
}

/// The decoded luma of a flat grey (BT.601, limited range).
fn luma_of(level: u8) -> f64 {
    16.0 + 219.0 * level as f64 / 255.0
}

/// Publishes one frame per period until `stop`, on its own thread (as the
/// edge's capture thread would).
fn publish(hub: VideoHub, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        let mut frame_id = 0u64;
        while !stop.load(Ordering::Relaxed) {
            let grey = level(frame_id);
            let image = Arc::new(RgbImage::from_pixel(SIDE, SIDE, Rgb([grey, grey, grey])));
            let overlay = Overlay {
                detections: vec![OverlayDetection {
                    bbox: PixelBox {
                        x: frame_id as f32,
                        y: 1.0,
                        w: 10.0,
                        h: 12.0,
                    },
                    score: 0.75,
                }],
                tracker: None,
            };
            hub.publish(frame_id, SystemTime::now(), image, overlay);
            frame_id += 1;
            std::thread::sleep(Duration::from_secs(1) / FPS);
        }
    })
}

fn loopback() -> SocketAddr {
    SocketAddr::from((Ipv4Addr::LOCALHOST, 0))
}

async fn connect(hub: &VideoHub) -> Result<Viewer, StreamError> {
    let (viewer, offer) = Viewer::offer(loopback()).await?;
    let answer = hub.connect(offer).await?;
    viewer.accept(answer).await?;
    Ok(viewer)
}

/// Reads `viewer` until `count` decoded frames have found their overlay and
/// checks each pair: the overlay is of the frame its RTP timestamp names,
/// and the picture is that frame's grey. Returns the frame ids seen.
async fn watch(viewer: &mut Viewer, count: usize) -> Vec<u64> {
    let mut overlays: HashMap<u32, OverlayMessage> = HashMap::new();
    let mut frames: Vec<ViewerFrame> = Vec::new();
    let mut matched = Vec::new();
    while matched.len() < count {
        match viewer.next().await.expect("the track and the channel stay open") {
            ViewerEvent::Overlay(overlay) => {
                // The RTP clock reads the capture time (to a tick of 11 us).
                assert!(rtp_timestamp(overlay.captured()).abs_diff(overlay.rtp_timestamp) <= 1);
                assert_eq!(overlay.overlay.detections[0].bbox.x, overlay.frame_id as f32);
                overlays.insert(overlay.rtp_timestamp, overlay);
            }
            ViewerEvent::Frame(frame) => frames.push(frame),
        }
        frames.retain(|frame| {
            let Some(overlay) = overlays.get(&frame.rtp_timestamp) else {
                return true;
            };
            assert_eq!((frame.luma.width, frame.luma.height), (SIDE, SIDE));
            let expected = luma_of(level(overlay.frame_id));
            let mean = frame.luma.mean();
            assert!(
                (mean - expected).abs() < 6.0,
                "frame {}: luma {mean:.1}, its grey gives {expected:.1}",
                overlay.frame_id
            );
            matched.push(overlay.frame_id);
            false
        });
    }
    matched
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn viewers_decode_frames_matched_to_their_overlays_and_come_and_go() {
    let config = StreamConfig {
        bitrate_kbps: 300,
        max_viewers: 2,
        ..StreamConfig::new(SIDE, SIDE, FPS)
    };
    let hub = VideoHub::new(config).expect("libvpx opens");
    let stop = Arc::new(AtomicBool::new(false));
    let publisher = publish(hub.clone(), Arc::clone(&stop));
    let wait = Duration::from_secs(20);

    let mut first = timeout(wait, connect(&hub))
        .await
        .expect("in time")
        .expect("first viewer");
    let seen = timeout(wait, watch(&mut first, 15))
        .await
        .expect("first viewer's frames in time");
    assert!(seen.windows(2).all(|w| w[0] < w[1]), "frames in order: {seen:?}");

    let mut second = timeout(wait, connect(&hub))
        .await
        .expect("in time")
        .expect("second viewer");
    timeout(wait, watch(&mut second, 10))
        .await
        .expect("second viewer's frames in time");
    timeout(wait, watch(&mut first, 10))
        .await
        .expect("the first keeps its frames");

    let refused = timeout(wait, connect(&hub)).await.expect("in time");
    assert!(
        matches!(refused, Err(StreamError::TooManyViewers(2))),
        "{:?}",
        refused.err()
    );

    first.close().await.expect("first viewer leaves");
    drop(first);
    let after = timeout(wait, watch(&mut second, 20))
        .await
        .expect("second viewer's frames after the first left");
    assert!(
        after.windows(2).all(|w| w[0] < w[1]),
        "frames in order: {after:?}"
    );
    timeout(wait, async {
        while hub.stats().viewers != 1 {
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    })
    .await
    .expect("the edge notices the first viewer left");

    let stats = hub.stats();
    assert!(stats.frames_encoded >= 45, "{stats:?}");
    assert_eq!(stats.frames_rejected, 0, "{stats:?}");
    stop.store(true, Ordering::Relaxed);
    publisher.join().expect("publisher thread");
    second.close().await.expect("second viewer leaves");
}

#[test]
fn a_bad_configuration_is_an_error() {
    assert!(matches!(
        VideoHub::new(StreamConfig::new(63, 64, FPS)),
        Err(StreamError::Codec(_))
    ));
    let no_viewers = StreamConfig {
        max_viewers: 0,
        ..StreamConfig::new(SIDE, SIDE, FPS)
    };
    assert!(matches!(
        VideoHub::new(no_viewers),
        Err(StreamError::InvalidConfig(_))
    ));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_malformed_offer_is_refused_and_frees_its_slot() {
    let config = StreamConfig {
        max_viewers: 1,
        ..StreamConfig::new(SIDE, SIDE, FPS)
    };
    let hub = VideoHub::new(config).expect("libvpx opens");
    let wait = Duration::from_secs(10);
    let refused = timeout(wait, hub.connect("not sdp".into()))
        .await
        .expect("in time");
    assert!(matches!(refused, Err(StreamError::Sdp(_))), "{:?}", refused.err());
    let viewer = timeout(wait, connect(&hub)).await.expect("in time");
    viewer
        .expect("the slot is free again")
        .close()
        .await
        .expect("closes");
}
