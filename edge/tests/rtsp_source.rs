//! `source::rtsp::RtspSource` against a real RTSP server on loopback:
//! GStreamer's, started by each test (`scripts/rtsp_server.py`),
//! streaming a sequence folder's frames as H.264. Needs Debian's python3-gi,
//! gir1.2-gst-rtsp-server-1.0 and gstreamer1.0-plugins-{base,good,ugly}:
//! `scripts/test` installs them.

use clickbait_edge::geometry::BBox;
use clickbait_edge::scenario::{Phase, Scenario, ScenarioName, ScenarioSpec};
use clickbait_edge::sequence::SequenceWriter;
use clickbait_edge::source::rtsp::{RtspError, RtspOptions, RtspSource};
use image::{Rgb, RgbImage};
use std::io::{BufRead, BufReader};
use std::net::TcpListener;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// Debian's Python, where python3-gi installs (a venv first on PATH lacks it).
const PYTHON: &str = "/usr/bin/python3";
const SERVER: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../scripts/rtsp_server.py");

/// A running `rtsp_server.py`, killed when dropped.
struct Server {
    child: Child,
    url: String,
}

impl Server {
    fn start(seq: &Path, args: &[&str]) -> Server {
        let mut child = Command::new(PYTHON)
            .arg(SERVER)
            .arg("--seq")
            .arg(seq)
            .args(args)
            .stdout(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| {
                panic!("{PYTHON} {SERVER}: {e} (scripts/test installs GStreamer's RTSP server)")
            });
        let stdout = child.stdout.take().unwrap();
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            let mut line = String::new();
            let _ = BufReader::new(stdout).read_line(&mut line);
            let _ = tx.send(line);
        });
        let mut server = Server {
            child,
            url: String::new(),
        };
        let line = rx
            .recv_timeout(Duration::from_secs(30))
            .expect("the RTSP server printed no URL within 30 s");
        assert!(
            line.starts_with("rtsp://127.0.0.1:"),
            "the RTSP server did not start (its stderr is above): {line:?}"
        );
        server.url = line.trim().to_string();
        server
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A short, cheap sequence folder of `frames` synthetic 128x96 frames.
fn synthetic_folder(dir: &Path, frames: usize) {
    let writer = SequenceWriter::create(dir, frames).unwrap();
    for i in 0..frames {
        let frame = RgbImage::from_fn(128, 96, |x, y| {
            Rgb([(x * 2) as u8, (y * 2) as u8, (i * 20) as u8])
        });
        writer.write_frame(i, &frame).unwrap();
    }
    writer
        .finish(&vec![Some(BBox::new(8.0, 8.0, 16.0, 16.0)); frames], None)
        .unwrap();
}

fn psnr(a: &RgbImage, b: &RgbImage) -> f64 {
    let squared: f64 = a
        .as_raw()
        .iter()
        .zip(b.as_raw())
        .map(|(&x, &y)| (f64::from(x) - f64::from(y)).powi(2))
        .sum();
    let mse = squared / a.as_raw().len() as f64;
    10.0 * (255.0 * 255.0 / mse.max(1e-12)).log10()
}

fn short(timeout_s: f64) -> RtspOptions {
    RtspOptions {
        timeout: Duration::from_secs_f64(timeout_s),
        ..RtspOptions::default()
    }
}

#[test]
fn a_rendered_scenario_arrives_whole_and_close_to_its_frames() {
    let dir = tempfile::tempdir().unwrap();
    let frames = 40;
    let spec = ScenarioSpec {
        frames,
        detail: 0.1,
        ..ScenarioSpec::new(ScenarioName::CarChaser, Phase::Test, 1)
    };
    Scenario::new(spec).unwrap().write(dir.path(), |_, _| {}).unwrap();
    let server = Server::start(dir.path(), &["--fps", "30"]);

    // A queue that holds the whole stream: this test checks that every
    // frame arrives in order, not how fast it is read.
    let options = RtspOptions {
        queue: frames + 1,
        ..short(10.0)
    };
    let mut camera = RtspSource::open_with(&server.url, options).unwrap();
    assert_eq!(
        camera.frame_size(),
        Some((720, 720)),
        "from the stream's parameters"
    );
    // Read on a capture thread of its own, as the edge does.
    let capture = std::thread::spawn(move || {
        let mut received = vec![];
        while let Some(image) = camera.next_image().unwrap() {
            received.push(image);
            assert!(received.len() <= frames, "more frames than the folder has");
        }
        // Stream end is an end, not an error, and stays one.
        assert!(camera.next_image().unwrap().is_none());
        (received, camera.stats())
    });
    let (received, stats) = capture.join().unwrap();
    assert_eq!(received.len(), frames, "{stats:?}");
    assert_eq!((stats.received, stats.decoded), (frames as u64, frames as u64));
    assert_eq!((stats.skipped, stats.dropped), (0, 0));
    for (i, image) in received.iter().enumerate() {
        let path = dir.path().join(format!("img/{:06}.jpg", i + 1));
        let original = image::open(&path).unwrap().to_rgb8();
        assert_eq!(image.dimensions(), original.dimensions());
        let db = psnr(image, &original);
        // 32-37 dB on 2026-12-24; 28 dB when the server's colour range was wrong.
        assert!(db > 30.0, "frame {i}: PSNR {db:.1} dB against {}", path.display());
    }
}

#[test]
fn a_camera_that_dies_mid_stream_ends_it_without_waiting_for_the_timeout() {
    let dir = tempfile::tempdir().unwrap();
    synthetic_folder(dir.path(), 10);
    let mut server = Server::start(dir.path(), &["--loop"]);
    let timeout = 20.0;
    let mut camera = RtspSource::open_with(&server.url, short(timeout)).unwrap();
    assert!(camera.next_image().unwrap().is_some());
    server.child.kill().unwrap();
    let killed = Instant::now();
    // The frames already queued come first, then the end.
    let end = loop {
        match camera.next_image() {
            Ok(Some(_)) => assert!(killed.elapsed().as_secs_f64() < timeout),
            other => break other,
        }
    };
    match end {
        Ok(None)
        | Err(RtspError::Rtsp {
            stage: "streaming", ..
        }) => {}
        other => panic!("{:?}", other.map(|image| image.map(|i| i.dimensions()))),
    }
    assert!(killed.elapsed().as_secs_f64() < timeout);
}

#[test]
fn a_closed_port_is_unreachable() {
    let port = TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let err = RtspSource::open_with(&format!("rtsp://127.0.0.1:{port}/stream"), short(5.0))
        .err()
        .unwrap();
    assert!(matches!(err, RtspError::Unreachable { .. }), "{err}");
}

#[test]
fn a_server_that_never_answers_times_out() {
    // The kernel accepts the connection; nobody reads or answers it.
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let url = format!("rtsp://{}/stream", listener.local_addr().unwrap());
    let start = Instant::now();
    let err = RtspSource::open_with(&url, short(0.5)).err().unwrap();
    assert!(
        matches!(err, RtspError::Timeout { stage, .. } if stage.contains("DESCRIBE")),
        "{err}"
    );
    assert!(start.elapsed() < Duration::from_secs(10), "{:?}", start.elapsed());
}

#[test]
fn a_camera_without_h264_is_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    synthetic_folder(dir.path(), 3);
    let server = Server::start(dir.path(), &["--codec", "jpeg"]);
    let err = RtspSource::open_with(&server.url, short(10.0)).err().unwrap();
    match &err {
        RtspError::NoH264 { offered, .. } => assert_eq!(offered, "video/jpeg", "{err}"),
        _ => panic!("{err}"),
    }
}

#[test]
fn credentials_in_the_url_open_a_protected_camera() {
    let dir = tempfile::tempdir().unwrap();
    synthetic_folder(dir.path(), 3);
    let server = Server::start(dir.path(), &["--auth", "pilot:s3cret"]);
    let with = |credentials: &str| {
        let url = server
            .url
            .replacen("rtsp://", &format!("rtsp://{credentials}"), 1);
        RtspSource::open_with(&url, short(10.0))
    };
    for (credentials, sent) in [("", false), ("pilot:wrong@", true)] {
        let err = with(credentials).err().unwrap();
        assert!(
            matches!(err, RtspError::Unauthorized { sent_credentials, .. } if sent_credentials == sent),
            "{credentials:?}: {err}"
        );
        assert!(!err.to_string().contains("wrong"), "the password leaks: {err}");
    }
    let mut camera = with("pilot:s3cret@").unwrap();
    let image = camera.next_image().unwrap().unwrap();
    assert_eq!(image.dimensions(), (128, 96));
}
