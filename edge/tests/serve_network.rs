//! `clickbait-edge serve` over the network: each test starts the server as
//! its own process on 127.0.0.1 port 0 (on a short rendered folder) and
//! talks to it with a tonic client, every wait inside a timeout.
//!
//! - the paper's scripted user, clicking from the folder's ground truth on
//!   the frame ids it receives: rounds happen, tracking trains without
//!   clicks, and the published model's AP on the test phase rises;
//! - bad input gets its status code and the server keeps serving, negative
//!   clicks name a detection (and send their training event);
//! - training events bring the clicked and the tracked frames as JPEG, tied
//!   to their click's number;
//! - checkpoints go out and back in, and bad uploads change nothing;
//! - a token guards every call;
//! - a WebRTC viewer signalled through `Offer` decodes the frames and gets
//!   their overlays under the frame ids `Subscribe` reports.

use clickbait_edge::geometry::BBox;
use clickbait_edge::scenario::{Phase, Scenario, ScenarioName, ScenarioSpec};
use clickbait_edge::sequence::Sequence;
use clickbait_proto::v1 as pb;
use pb::edge_client::EdgeClient;
use std::path::Path;
use std::process::Stdio;
use std::time::Duration;
use tokio::io::{AsyncBufReadExt, BufReader};
use tokio::time::{timeout, Instant};
use tokio_stream::StreamExt;
use tonic::transport::Channel;
use tonic::Code;

/// Loading the models and the test folder, on a busy 2-core machine.
const STARTUP: Duration = Duration::from_secs(120);
/// One call.
const CALL: Duration = Duration::from_secs(30);

/// The rendered frames' side: the detector's input size.
const SIDE: u32 = 300;

/// A short, small render of a scenario phase.
fn render(phase: Phase, frames: usize, dir: &Path) -> Sequence {
    let spec = ScenarioSpec {
        frames,
        width: SIDE,
        height: SIDE,
        detail: 0.5,
        ..ScenarioSpec::new(ScenarioName::CarChaser, phase, 3)
    };
    Scenario::new(spec).unwrap().write(dir, |_, _| {}).unwrap();
    Sequence::open(dir).unwrap()
}

/// A server process, killed when dropped.
struct Edge {
    child: tokio::process::Child,
    url: String,
}

impl Edge {
    /// Starts `serve` with `args` and waits for its `listening on` line.
    async fn start(args: &[&str]) -> Edge {
        let mut child = tokio::process::Command::new(env!("CARGO_BIN_EXE_clickbait-edge"))
            .args(["serve", "--listen", "127.0.0.1:0"])
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .kill_on_drop(true)
            .spawn()
            .expect("starting clickbait-edge serve");
        let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
        let line = timeout(STARTUP, lines.next_line())
            .await
            .expect("the server did not start in time")
            .unwrap()
            .expect("the server exited before listening");
        let addr = line
            .strip_prefix("listening on ")
            .expect("a `listening on ADDR` line");
        Edge {
            child,
            url: format!("http://{addr}"),
        }
    }

    /// Sends the server SIGTERM and waits for it to exit.
    async fn terminate(mut self) -> std::process::ExitStatus {
        let pid = self.child.id().expect("the server is running");
        let sent = std::process::Command::new("kill")
            .args(["-TERM", &pid.to_string()])
            .status()
            .unwrap();
        assert!(sent.success());
        timeout(STARTUP, self.child.wait())
            .await
            .expect("the server did not exit in time")
            .unwrap()
    }

    async fn client(&self) -> EdgeClient<Channel> {
        timeout(CALL, EdgeClient::connect(self.url.clone()))
            .await
            .expect("connecting in time")
            .expect("connecting")
    }
}

/// Waits for `f` within [`CALL`].
async fn within<T>(f: impl std::future::Future<Output = T>) -> T {
    timeout(CALL, f).await.expect("no answer in time")
}

/// The client's streams of frame updates and training reports.
async fn streams(
    client: &mut EdgeClient<Channel>,
) -> (
    tonic::Streaming<pb::FrameUpdate>,
    tonic::Streaming<pb::TrainingReport>,
) {
    let updates = within(client.subscribe(pb::SubscribeRequest {})).await.unwrap();
    let reports = within(client.training_reports(pb::TrainingReportsRequest {}))
        .await
        .unwrap();
    (updates.into_inner(), reports.into_inner())
}

fn to_bbox(b: &pb::BoundingBox) -> BBox {
    BBox::new(b.x, b.y, b.w, b.h)
}

#[tokio::test]
async fn the_scripted_user_trains_the_edge_over_the_network() {
    let tmp = tempfile::tempdir().unwrap();
    let (train_dir, test_dir) = (tmp.path().join("train"), tmp.path().join("test"));
    let train = render(Phase::Train, 60, &train_dir);
    render(Phase::Test, 16, &test_dir);
    let edge = Edge::start(&[
        "--source",
        train_dir.to_str().unwrap(),
        "--fps",
        "8",
        "--test",
        test_dir.to_str().unwrap(),
        "--test-every",
        "3",
    ])
    .await;
    let mut client = edge.client().await;
    let (mut updates, mut reports) = streams(&mut client).await;

    let (mut clicks, mut clicked_rounds, mut tracked_rounds) = (0, 0, 0);
    // Updates already on their way when a click lands still show the old
    // state: no second click until a second of frames has passed.
    let mut quiet_until = 0;
    let mut ap: Vec<(u64, f64)> = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(300);
    // Until tracking has trained and a later model beats the starting one.
    let enough = |ap: &[(u64, f64)], tracked: usize| {
        let p0 = ap.iter().find(|&&(v, _)| v == 0).map(|&(_, p)| p);
        tracked >= 5 && p0.is_some_and(|p0| ap.iter().any(|&(v, p)| v > 0 && p > p0))
    };
    while !enough(&ap, tracked_rounds) {
        assert!(
            Instant::now() < deadline,
            "not enough training in time: {clicks} clicks, {clicked_rounds} clicked and {tracked_rounds} tracked rounds, AP {ap:?}"
        );
        tokio::select! {
            update = updates.next() => {
                let update = update.expect("the update stream ended").unwrap();
                let truth = train.truth((update.frame_id % train.len() as u64) as usize);
                let waiting = update.state == pb::EngineState::Waiting as i32;
                let tracked = update.tracker.as_ref().map(to_bbox);
                match (waiting, truth, tracked) {
                    (true, Some(target), _) if update.frame_id > quiet_until => {
                        let (x, y) = target.center();
                        let request = pb::ClickRequest { frame_id: update.frame_id, x, y };
                        match within(client.click(request)).await {
                            Ok(reply) => {
                                clicks += 1;
                                quiet_until = update.frame_id + 8;
                                assert!(reply.get_ref().bbox.is_some());
                            }
                            // The frame may have left the ring meanwhile.
                            Err(status) => assert_eq!(status.code(), Code::NotFound, "{status}"),
                        }
                    }
                    // The paper's user stops a tracker that is off the target.
                    (false, truth, Some(tracked))
                        if truth.is_none_or(|t| t.iou(&tracked) < 0.5) =>
                    {
                        within(client.stop_tracking(pb::StopTrackingRequest {})).await.unwrap();
                    }
                    _ => {}
                }
            }
            report = reports.next() => {
                let report = report.expect("the report stream ended").unwrap();
                assert!(report.error.is_empty(), "a round failed: {}", report.error);
                match report.ap {
                    Some(value) => ap.push((report.model_version, value)),
                    None if report.clicked => clicked_rounds += 1,
                    None => tracked_rounds += 1,
                }
            }
        }
    }
    assert!(
        clicks > 0 && clicked_rounds > 0,
        "{clicks} clicks, {clicked_rounds} clicked rounds"
    );
    let p0 = ap.iter().find(|&&(v, _)| v == 0).unwrap().1;
    let best = ap
        .iter()
        .filter(|&&(v, _)| v > 0)
        .map(|&(_, p)| p)
        .fold(0.0, f64::max);
    assert!(best > p0, "the AP did not rise: {ap:?}");
    let status = within(client.status(pb::StatusRequest {}))
        .await
        .unwrap()
        .into_inner();
    let counters = status.counters.unwrap();
    assert!(counters.rounds_finished as usize >= clicked_rounds + tracked_rounds);
    eprintln!("{clicks} clicks, {clicked_rounds} clicked and {tracked_rounds} tracked rounds, AP {ap:?}, {counters:?}");
}

#[tokio::test]
async fn bad_requests_get_their_codes_and_the_server_keeps_serving() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("seq");
    render(Phase::Train, 30, &dir);
    let edge = Edge::start(&[
        "--source",
        dir.to_str().unwrap(),
        "--fps",
        "20",
        "--ring-seconds",
        "0.5",
    ])
    .await;
    let mut client = edge.client().await;

    // A subscriber that leaves mid-stream disturbs nobody.
    let mut leaving = within(client.subscribe(pb::SubscribeRequest {}))
        .await
        .unwrap()
        .into_inner();
    within(leaving.next()).await.unwrap().unwrap();
    drop(leaving);
    let mut updates = within(client.subscribe(pb::SubscribeRequest {}))
        .await
        .unwrap()
        .into_inner();
    let first = within(updates.next()).await.unwrap().unwrap();
    let size = within(client.status(pb::StatusRequest {}))
        .await
        .unwrap()
        .into_inner();
    assert_eq!((size.frame_width, size.frame_height), (SIDE, SIDE));

    let click = |frame_id, x, y| pb::ClickRequest { frame_id, x, y };
    let code = |r: Result<tonic::Response<pb::ClickReply>, tonic::Status>| r.unwrap_err().code();
    let newest = within(updates.next()).await.unwrap().unwrap().frame_id;
    assert_eq!(
        code(within(client.click(click(newest, 400.0, 10.0))).await),
        Code::InvalidArgument
    );
    assert_eq!(
        code(within(client.click(click(newest, f64::NAN, 10.0))).await),
        Code::InvalidArgument
    );
    assert_eq!(
        code(within(client.click(click(newest + 1000, 10.0, 10.0))).await),
        Code::NotFound
    );
    // The ring keeps half a second of frames, 10 at 20 fps: after 15 more
    // handled frames the first has left it.
    for _ in 0..15 {
        within(updates.next()).await.unwrap().unwrap();
    }
    assert_eq!(
        code(within(client.click(click(first.frame_id, 10.0, 10.0))).await),
        Code::NotFound
    );
    // A bad point is named as such even on a frame no longer kept.
    assert_eq!(
        code(within(client.click(click(first.frame_id, -5.0, 1e6))).await),
        Code::InvalidArgument
    );

    // A checkpoint goes out and back in.
    let chunks: Vec<pb::CheckpointChunk> = within(async {
        let stream = client
            .download_checkpoint(pb::DownloadCheckpointRequest {})
            .await
            .unwrap()
            .into_inner();
        stream.map(Result::unwrap).collect().await
    })
    .await;
    assert!(chunks.len() > 1 && chunks[0].total_size > 0);
    let uploader = client.clone();
    let upload = move |chunks: Vec<pb::CheckpointChunk>| {
        let mut client = uploader.clone();
        async move { within(client.upload_checkpoint(tokio_stream::iter(chunks))).await }
    };
    let before = within(client.status(pb::StatusRequest {}))
        .await
        .unwrap()
        .into_inner()
        .model_version;
    let truncated = chunks[..chunks.len() - 1].to_vec();
    assert_eq!(upload(truncated).await.unwrap_err().code(), Code::InvalidArgument);
    let mut corrupt = chunks.clone();
    corrupt[1].data[7] ^= 0x5a;
    assert_eq!(upload(corrupt).await.unwrap_err().code(), Code::InvalidArgument);
    let mut unannounced = chunks.clone();
    unannounced[0].total_size = 0;
    assert_eq!(
        upload(unannounced).await.unwrap_err().code(),
        Code::InvalidArgument
    );
    let after = within(client.status(pb::StatusRequest {}))
        .await
        .unwrap()
        .into_inner()
        .model_version;
    assert_eq!(after, before, "a refused upload published nothing");
    let loaded = upload(chunks).await.unwrap().into_inner();
    assert!(loaded.model_version > before);

    // A negative click names a detection on the frame, inside the frame,
    // and its frame goes out as a training event.
    let mut events = within(client.training_events(pb::TrainingEventsRequest { quality: 60 }))
        .await
        .unwrap()
        .into_inner();
    let with_boxes = loop {
        let update = within(updates.next()).await.unwrap().unwrap();
        if !update.detections.is_empty() {
            break update;
        }
    };
    let wrong = to_bbox(with_boxes.detections[0].bbox.as_ref().unwrap());
    let (cx, cy) = wrong.center();
    let negative = within(client.negative_click(click(with_boxes.frame_id, cx, cy)))
        .await
        .unwrap();
    let region = to_bbox(negative.get_ref().region.as_ref().unwrap());
    assert!((region.x..region.right()).contains(&cx) && (region.y..region.bottom()).contains(&cy));
    let event = loop {
        let event = within(events.next()).await.unwrap().unwrap();
        if event.kind == pb::TrainingEventKind::Negative as i32 {
            break event;
        }
    };
    assert_eq!(
        (event.frame_id, event.click),
        (with_boxes.frame_id, negative.get_ref().click)
    );
    assert_eq!(to_bbox(event.bbox.as_ref().unwrap()), region);
    let outside = within(client.negative_click(click(with_boxes.frame_id, -1.0, cy))).await;
    assert_eq!(outside.unwrap_err().code(), Code::InvalidArgument);

    // Pause, resume and reset answer; frames still flow.
    assert!(
        within(client.pause_training(pb::PauseTrainingRequest {}))
            .await
            .unwrap()
            .into_inner()
            .paused
    );
    assert!(
        !within(client.resume_training(pb::ResumeTrainingRequest {}))
            .await
            .unwrap()
            .into_inner()
            .paused
    );
    let reset = within(client.reset(pb::ResetRequest {}))
        .await
        .unwrap()
        .into_inner();
    assert!(reset.model_version > loaded.model_version);
    let frames = within(client.frames(pb::FramesRequest { quality: 70 }))
        .await
        .unwrap();
    let jpeg = within(frames.into_inner().next()).await.unwrap().unwrap();
    assert_eq!(&jpeg.jpeg[..2], [0xff, 0xd8], "a JPEG");
    let bad_quality = within(client.frames(pb::FramesRequest { quality: 101 })).await;
    assert_eq!(bad_quality.unwrap_err().code(), Code::InvalidArgument);
    assert!(
        within(updates.next()).await.unwrap().is_ok(),
        "the first subscriber is still served"
    );
}

#[tokio::test]
async fn a_token_guards_every_call() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("seq");
    render(Phase::Train, 8, &dir);
    let edge = Edge::start(&["--source", dir.to_str().unwrap(), "--token", "s3cret"]).await;
    let channel = within(Channel::from_shared(edge.url.clone()).unwrap().connect())
        .await
        .unwrap();
    let with = |token: &'static str| {
        EdgeClient::with_interceptor(channel.clone(), move |mut r: tonic::Request<()>| {
            r.metadata_mut().insert("authorization", token.parse().unwrap());
            Ok(r)
        })
    };
    let mut none = EdgeClient::new(channel.clone());
    assert_eq!(
        within(none.status(pb::StatusRequest {}))
            .await
            .unwrap_err()
            .code(),
        Code::Unauthenticated
    );
    let mut wrong = with("Bearer guess");
    assert_eq!(
        within(wrong.status(pb::StatusRequest {}))
            .await
            .unwrap_err()
            .code(),
        Code::Unauthenticated
    );
    let subscribed = within(wrong.subscribe(pb::SubscribeRequest {})).await;
    assert_eq!(subscribed.unwrap_err().code(), Code::Unauthenticated);
    let offered = within(wrong.offer(pb::OfferRequest { sdp: String::new() })).await;
    assert_eq!(offered.unwrap_err().code(), Code::Unauthenticated);
    let status = within(with("Bearer s3cret").status(pb::StatusRequest {}))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(status.model, "ssd-light-fine");
    assert_eq!(status.id.len(), 16);
}

#[test]
fn without_a_token_only_loopback_is_served() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_clickbait-edge"))
        .args(["serve", "--listen", "0.0.0.0:0"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("loopback"), "{stderr}");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_clickbait-edge"))
        .args(["serve", "--source", "rtsp://127.0.0.1:1/cam"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("cannot reach the camera"), "{stderr}");
}

#[tokio::test]
async fn a_stock_client_lists_and_calls_the_service_by_reflection() {
    let python = std::env::var("CLICKBAIT_PYTHON").unwrap_or_else(|_| "python3".to_string());
    let ok = std::process::Command::new(&python)
        .args(["-c", "import grpc, grpc_reflection"])
        .status()
        .is_ok_and(|s| s.success());
    assert!(
        ok,
        "{python} cannot import grpc and grpc_reflection: run scripts/test \
         (it installs grpcio and grpcio-reflection in .venv-test and sets CLICKBAIT_PYTHON)"
    );
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("seq");
    render(Phase::Train, 8, &dir);
    let edge = Edge::start(&["--source", dir.to_str().unwrap(), "--name", "reflected"]).await;
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/reflection_client.py");
    let addr = edge.url.strip_prefix("http://").unwrap().to_string();
    let out = within(
        tokio::process::Command::new(&python)
            .arg(script)
            .arg(addr)
            .output(),
    )
    .await
    .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("\"clickbait.v1.Edge\""), "{stdout}");
    assert!(
        stdout.contains("grpc.reflection.v1alpha.ServerReflection"),
        "{stdout}"
    );
    assert!(stdout.contains("\"name\": \"reflected\""), "{stdout}");
    assert!(stdout.contains("\"model\": \"ssd-light-fine\""), "{stdout}");
}

#[tokio::test]
async fn tls_with_a_token_serves_only_tls_clients() {
    let tmp = tempfile::tempdir().unwrap();
    let (cert, key) = (tmp.path().join("cert.pem"), tmp.path().join("key.pem"));
    let config = tmp.path().join("leaf.cnf");
    std::fs::write(
        &config,
        "[req]\ndistinguished_name = dn\nx509_extensions = leaf\nprompt = no\n[dn]\nCN = localhost\n\
         [leaf]\nbasicConstraints = critical,CA:FALSE\nsubjectAltName = DNS:localhost\n\
         keyUsage = digitalSignature\nextendedKeyUsage = serverAuth\n",
    )
    .unwrap();
    let made = std::process::Command::new("openssl")
        .args([
            "req",
            "-x509",
            "-newkey",
            "ec",
            "-pkeyopt",
            "ec_paramgen_curve:prime256v1",
            "-nodes",
            "-days",
            "1",
        ])
        .arg("-config")
        .arg(&config)
        .arg("-keyout")
        .arg(&key)
        .arg("-out")
        .arg(&cert)
        .output()
        .expect("openssl (scripts/test installs it)");
    assert!(made.status.success(), "{}", String::from_utf8_lossy(&made.stderr));
    let dir = tmp.path().join("seq");
    render(Phase::Train, 8, &dir);
    let (cert_arg, key_arg) = (cert.to_str().unwrap(), key.to_str().unwrap());
    let args = [
        "--source",
        dir.to_str().unwrap(),
        "--token",
        "t0k",
        "--tls-cert",
        cert_arg,
        "--tls-key",
        key_arg,
    ];
    let edge = Edge::start(&args).await;
    let url = edge.url.replace("http://", "https://");
    let tls = tonic::transport::ClientTlsConfig::new()
        .ca_certificate(tonic::transport::Certificate::from_pem(
            std::fs::read(&cert).unwrap(),
        ))
        .domain_name("localhost");
    let channel = within(
        Channel::from_shared(url)
            .unwrap()
            .tls_config(tls)
            .unwrap()
            .connect(),
    )
    .await
    .unwrap();
    let mut client = EdgeClient::with_interceptor(channel, |mut r: tonic::Request<()>| {
        r.metadata_mut()
            .insert("authorization", "Bearer t0k".parse().unwrap());
        Ok(r)
    });
    let status = within(client.status(pb::StatusRequest {}))
        .await
        .unwrap()
        .into_inner();
    assert_eq!((status.frame_width, status.frame_height), (SIDE, SIDE));
    // A plaintext client gets no answer it can read.
    let plain = timeout(CALL, async {
        let mut client = EdgeClient::connect(edge.url.clone()).await?;
        client.status(pb::StatusRequest {}).await?;
        Ok::<(), Box<dyn std::error::Error + Send + Sync>>(())
    })
    .await
    .expect("an answer in time");
    assert!(plain.is_err(), "a plaintext call succeeded on a TLS server");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_webrtc_viewer_gets_the_subscribed_frames_with_their_overlays() {
    use clickbait_edge::stream::{rtp_timestamp, OverlayMessage, Viewer, ViewerEvent, ViewerFrame};
    use std::collections::HashMap;
    const FPS: u32 = 10;
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("seq");
    render(Phase::Train, 20, &dir);
    let edge = Edge::start(&["--source", dir.to_str().unwrap(), "--fps", &FPS.to_string()]).await;
    let mut client = edge.client().await;

    // Per frame id the subscriber saw: how many detections a viewer draws.
    let mut updates = within(client.subscribe(pb::SubscribeRequest {}))
        .await
        .unwrap()
        .into_inner();
    let (seen_tx, mut seen) = tokio::sync::mpsc::unbounded_channel();
    tokio::spawn(async move {
        while let Some(Ok(update)) = updates.next().await {
            let shown = update
                .detections
                .iter()
                .filter(|d| d.score >= clickbait_edge::serve::pipeline::DISPLAY_SCORE)
                .count();
            if seen_tx.send((update.frame_id, shown)).is_err() {
                break;
            }
        }
    });

    let refused = within(client.offer(pb::OfferRequest {
        sdp: "not a session description".into(),
    }))
    .await;
    assert_eq!(refused.unwrap_err().code(), Code::InvalidArgument);

    let (mut viewer, offer) = within(Viewer::offer("127.0.0.1:0".parse().unwrap()))
        .await
        .unwrap();
    let answer = within(client.offer(pb::OfferRequest { sdp: offer }))
        .await
        .unwrap()
        .into_inner()
        .sdp;
    within(viewer.accept(answer)).await.unwrap();

    // Decoded frames matched to their overlays by the RTP timestamp.
    let (mut overlays, mut frames) = (HashMap::<u32, OverlayMessage>::new(), Vec::<ViewerFrame>::new());
    let mut matched: Vec<OverlayMessage> = Vec::new();
    while matched.len() < 5 {
        match within(viewer.next()).await.expect("the viewer stays connected") {
            ViewerEvent::Overlay(overlay) => {
                // The RTP clock reads the capture time (to a tick of 11 us).
                assert!(rtp_timestamp(overlay.captured()).abs_diff(overlay.rtp_timestamp) <= 1);
                overlays.insert(overlay.rtp_timestamp, overlay);
            }
            ViewerEvent::Frame(frame) => frames.push(frame),
        }
        frames.retain(|frame| match overlays.remove(&frame.rtp_timestamp) {
            Some(overlay) => {
                assert_eq!((frame.luma.width, frame.luma.height), (SIDE, SIDE));
                matched.push(overlay);
                false
            }
            None => true,
        });
    }

    let newest = matched.iter().map(|o| o.frame_id).max().unwrap();
    let mut subscribed = HashMap::new();
    while !subscribed.contains_key(&newest) {
        let (frame_id, shown) = within(seen.recv()).await.expect("the update stream stays open");
        subscribed.insert(frame_id, shown);
    }
    for overlay in &matched {
        let shown = subscribed
            .get(&overlay.frame_id)
            .unwrap_or_else(|| panic!("frame {} never reached the subscriber", overlay.frame_id));
        assert_eq!(
            overlay.overlay.detections.len(),
            *shown,
            "frame {}",
            overlay.frame_id
        );
        assert_eq!(overlay.overlay.tracker.as_ref().unwrap().state, "waiting");
    }

    let status = within(client.status(pb::StatusRequest {}))
        .await
        .unwrap()
        .into_inner();
    let video = status.video.unwrap();
    assert_eq!(video.viewers, 1);
    assert!(video.frames_encoded >= 5, "{video:?}");
    within(viewer.close()).await.unwrap();
}

/// The published weights, from a checkpoint download.
async fn published_weights(client: &mut EdgeClient<Channel>) -> std::collections::HashMap<String, Vec<f32>> {
    let bytes: Vec<u8> = within(async {
        let stream = client
            .download_checkpoint(pb::DownloadCheckpointRequest {})
            .await
            .unwrap()
            .into_inner();
        let chunks: Vec<pb::CheckpointChunk> = stream.map(Result::unwrap).collect().await;
        chunks.into_iter().flat_map(|c| c.data).collect()
    })
    .await;
    candle_core::safetensors::load_buffer(&bytes, &candle_core::Device::Cpu)
        .unwrap()
        .into_iter()
        .map(|(name, t)| {
            let values = t
                .flatten_all()
                .unwrap()
                .to_dtype(candle_core::DType::F32)
                .unwrap();
            (name, values.to_vec1().unwrap())
        })
        .collect()
}

#[tokio::test]
async fn an_undo_takes_back_the_click_its_track_and_its_rounds() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("seq");
    let seq = render(Phase::Train, 40, &dir);
    let edge = Edge::start(&["--source", dir.to_str().unwrap(), "--fps", "8"]).await;
    let mut client = edge.client().await;
    let refused = within(client.undo_click(pb::UndoClickRequest {})).await;
    assert_eq!(
        refused.unwrap_err().code(),
        Code::FailedPrecondition,
        "no click yet"
    );
    let pretrained = published_weights(&mut client).await;

    let (mut updates, mut reports) = streams(&mut client).await;
    // A click on the target, as the scripted user makes it.
    let reply = loop {
        let update = within(updates.next()).await.unwrap().unwrap();
        let Some(target) = seq.truth((update.frame_id % seq.len() as u64) as usize) else {
            continue;
        };
        let (x, y) = target.center();
        let request = pb::ClickRequest {
            frame_id: update.frame_id,
            x,
            y,
        };
        match within(client.click(request)).await {
            Ok(reply) => break reply.into_inner(),
            Err(status) => assert_eq!(status.code(), Code::NotFound, "{status}"),
        }
    };
    assert_eq!(reply.click, 1);
    // Its round (tracked ones may come first and after).
    loop {
        let report = within(reports.next()).await.unwrap().unwrap();
        assert!(report.error.is_empty(), "a round failed: {}", report.error);
        if report.clicked {
            break;
        }
    }
    let before = within(client.status(pb::StatusRequest {}))
        .await
        .unwrap()
        .into_inner()
        .model_version;
    assert!(before >= 1);

    let undone = within(client.undo_click(pb::UndoClickRequest {}))
        .await
        .unwrap()
        .into_inner();
    assert_eq!((undone.click, undone.negative), (1, false));
    assert_eq!(undone.state, pb::EngineState::Waiting as i32);
    assert!(
        undone.model_version > before,
        "{} after {before}",
        undone.model_version
    );
    // The weights are those from before the click, to the bit.
    assert_eq!(published_weights(&mut client).await, pretrained);
    let status = within(client.status(pb::StatusRequest {}))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(status.counters.unwrap().clicks_undone, 1);
    assert_eq!(status.state, pb::EngineState::Waiting as i32);
    let again = within(client.undo_click(pb::UndoClickRequest {})).await;
    assert_eq!(again.unwrap_err().code(), Code::FailedPrecondition, "undone once");
}

#[tokio::test]
async fn training_events_bring_the_clicked_and_tracked_frames_as_jpeg() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("seq");
    let seq = render(Phase::Train, 40, &dir);
    let edge = Edge::start(&["--source", dir.to_str().unwrap(), "--fps", "10"]).await;
    let mut client = edge.client().await;
    let bad = within(client.training_events(pb::TrainingEventsRequest { quality: 101 })).await;
    assert_eq!(bad.unwrap_err().code(), Code::InvalidArgument);
    let mut events = within(client.training_events(pb::TrainingEventsRequest { quality: 0 }))
        .await
        .unwrap()
        .into_inner();
    let mut updates = within(client.subscribe(pb::SubscribeRequest {}))
        .await
        .unwrap()
        .into_inner();

    // (number, frame id, box) of every click the edge took.
    let mut clicked: Vec<(u64, u64, BBox)> = Vec::new();
    let (mut click_events, mut track_events) = (0, 0);
    // Updates on their way when a click lands still show the old state.
    let mut quiet_until = 0;
    let deadline = Instant::now() + Duration::from_secs(240);
    while click_events == 0 || track_events == 0 {
        assert!(
            Instant::now() < deadline,
            "no click and track events in time: {} clicks, {click_events} click and {track_events} track events",
            clicked.len()
        );
        tokio::select! {
            update = updates.next() => {
                let update = update.expect("the update stream ended").unwrap();
                let waiting = update.state == pb::EngineState::Waiting as i32;
                let truth = seq.truth((update.frame_id % seq.len() as u64) as usize);
                if let (true, Some(target)) = (waiting && update.frame_id > quiet_until, truth) {
                    let (x, y) = target.center();
                    let request = pb::ClickRequest { frame_id: update.frame_id, x, y };
                    match within(client.click(request)).await {
                        Ok(reply) => {
                            let reply = reply.into_inner();
                            clicked.push((reply.click, update.frame_id, to_bbox(reply.bbox.as_ref().unwrap())));
                            assert_eq!(reply.click, clicked.len() as u64, "clicks are numbered 1, 2, ...");
                            quiet_until = update.frame_id + 10;
                        }
                        // The frame may have left the ring meanwhile.
                        Err(status) => assert_eq!(status.code(), Code::NotFound, "{status}"),
                    }
                }
            }
            event = events.next() => {
                let event = event.expect("the event stream ended").unwrap();
                let frame = image::load_from_memory(&event.jpeg).expect("a decodable JPEG");
                assert_eq!((frame.width(), frame.height()), (SIDE, SIDE));
                assert_eq!((event.width, event.height), (SIDE, SIDE));
                let &(_, click_frame, click_box) = clicked
                    .iter()
                    .find(|c| c.0 == event.click)
                    .unwrap_or_else(|| panic!("event of click {}, not made", event.click));
                let bbox = to_bbox(event.bbox.as_ref().unwrap());
                if event.kind == pb::TrainingEventKind::Click as i32 {
                    assert_eq!((event.frame_id, bbox), (click_frame, click_box));
                    click_events += 1;
                } else {
                    assert_eq!(event.kind, pb::TrainingEventKind::Track as i32);
                    assert!(event.frame_id > click_frame, "a tracked frame after its click");
                    assert!(bbox.w > 0.0 && bbox.h > 0.0);
                    track_events += 1;
                }
            }
        }
    }
}

#[tokio::test]
async fn sigterm_shuts_the_server_down_gracefully() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("seq");
    render(Phase::Train, 8, &dir);
    let edge = Edge::start(&["--source", dir.to_str().unwrap()]).await;
    let mut client = edge.client().await;
    let mut updates = within(client.subscribe(pb::SubscribeRequest {}))
        .await
        .unwrap()
        .into_inner();
    within(updates.next()).await.unwrap().unwrap();
    let status = edge.terminate().await;
    // Killed by the signal, it would have no exit code.
    assert_eq!(status.code(), Some(0), "{status:?}");
    // The open stream was ended, not left hanging.
    within(async { while let Some(Ok(_)) = updates.next().await {} }).await;
}
