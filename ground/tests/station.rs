//! The ground station against real edges: each test starts edges in this
//! process on a short rendered folder (the edge's pipeline, trainer and
//! gRPC service, as `demo` does) and the station on 127.0.0.1 port 0, then
//! drives the station over HTTP and its events WebSocket, every wait inside
//! a timeout.

use clickbait_edge::scenario::{Phase, Scenario, ScenarioName, ScenarioSpec};
use clickbait_edge::sequence::Sequence;
use clickbait_edge::serve::{self, service, Options, Shutdown, ShutdownTrigger};
use clickbait_edge::source::SourceSpec;
use clickbait_ground::fleet::{EdgeView, Fleet, LinkState};
use clickbait_ground::flight::FlightLog;
use clickbait_ground::http::{self, AppState, Web};
use clickbait_ground::journal::Journal;
use clickbait_proto::v1 as pb;
use reqwest::StatusCode;
use serde_json::{json, Value};
use std::net::SocketAddr;
use std::path::Path;
use std::sync::Arc;
use std::time::Duration;
use tokio::time::timeout;
use tokio_stream::StreamExt;
use tokio_tungstenite::tungstenite;

/// Loading the models and the first frames, on a busy 2-core machine.
const STARTUP: Duration = Duration::from_secs(120);
/// One request, or one change to show.
const CALL: Duration = Duration::from_secs(30);
/// The rendered frames' side.
const SIDE: u32 = 300;
/// Frames per second of the replay.
const FPS: f64 = 10.0;

/// A short, small render of car-chaser's train phase.
fn render(dir: &Path) -> Sequence {
    let spec = ScenarioSpec {
        frames: 40,
        width: SIDE,
        height: SIDE,
        detail: 0.5,
        ..ScenarioSpec::new(ScenarioName::CarChaser, Phase::Train, 3)
    };
    Scenario::new(spec).unwrap().write(dir, |_, _| {}).unwrap();
    Sequence::open(dir).unwrap()
}

/// An edge in this process, serving on `addr` until stopped.
struct Edge {
    addr: SocketAddr,
    trigger: ShutdownTrigger,
    server: tokio::task::JoinHandle<Result<(), tonic::transport::Error>>,
    started: serve::Started,
}

impl Edge {
    /// Starts an edge on `folder`, listening on `addr` (port 0: any).
    async fn start(folder: &Path, addr: SocketAddr) -> Edge {
        let options = Options {
            source: SourceSpec::Folder(folder.to_path_buf()),
            fps: FPS,
            name: "test-edge".into(),
            models: None,
            train_threads: 1,
            ring_seconds: 1.0,
            test: None,
            seed: 1,
            max_viewers: 1,
        };
        let (trigger, shutdown) = Shutdown::pair();
        let started = timeout(
            STARTUP,
            tokio::task::spawn_blocking(move || serve::start(&options, shutdown)),
        )
        .await
        .expect("the edge started in time")
        .unwrap()
        .expect("starting the edge");
        let (listener, addr) = service::bind(addr).await.expect("binding the edge");
        let server = tokio::spawn(service::serve(
            started.state.clone(),
            service::Listen {
                listener,
                token: None,
                tls: None,
            },
        ));
        Edge {
            addr,
            trigger,
            server,
            started,
        }
    }

    fn url(&self) -> String {
        format!("http://{}", self.addr)
    }

    /// Stops serving and ends the edge's threads.
    async fn stop(self) {
        self.trigger.fire();
        within(self.server).await.unwrap().unwrap();
        let started = self.started;
        tokio::task::spawn_blocking(move || drop(started)).await.unwrap();
    }

    async fn status(&self) -> pb::StatusReply {
        let mut client = within(pb::edge_client::EdgeClient::connect(self.url()))
            .await
            .unwrap();
        within(client.status(pb::StatusRequest {}))
            .await
            .unwrap()
            .into_inner()
    }
}

/// A ground station on 127.0.0.1 port 0 over its own fleet.
struct Station {
    base: String,
    fleet: Arc<Fleet>,
    http: reqwest::Client,
    _trigger: ShutdownTrigger,
}

impl Station {
    async fn start(edges: &[&Edge], flight: Option<Arc<FlightLog>>) -> Station {
        let fleet = Fleet::new();
        if let Some(log) = &flight {
            log.attach(&fleet);
        }
        for edge in edges {
            fleet.add(&edge.url(), None).unwrap();
        }
        let (trigger, shutdown) = Shutdown::pair();
        let state = AppState::new(fleet.clone(), Web::Embedded, flight, shutdown);
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let base = format!("http://{}", listener.local_addr().unwrap());
        tokio::spawn(http::serve(listener, state));
        Station {
            base,
            fleet,
            http: reqwest::Client::new(),
            _trigger: trigger,
        }
    }

    /// POSTs `body` (raw text) to `path`: the status and the JSON answer.
    async fn post_raw(&self, path: &str, body: &str) -> (StatusCode, Value) {
        let request = self
            .http
            .post(format!("{}{path}", self.base))
            .header("content-type", "application/json")
            .body(body.to_string());
        let response = within(request.send()).await.unwrap();
        let status = response.status();
        let text = within(response.text()).await.unwrap();
        (status, serde_json::from_str(&text).unwrap_or(Value::Null))
    }

    async fn post(&self, path: &str, body: Value) -> (StatusCode, Value) {
        self.post_raw(path, &body.to_string()).await
    }

    async fn fleet(&self) -> Vec<EdgeView> {
        let response = within(self.http.get(format!("{}/api/fleet", self.base)).send())
            .await
            .unwrap();
        assert_eq!(response.status(), StatusCode::OK);
        let body: Value = within(response.json()).await.unwrap();
        serde_json::from_value(body["edges"].clone()).unwrap()
    }

    /// Waits until edge `id` shows `link`, and returns its view.
    async fn until_link(&self, id: &str, link: LinkState, wait: Duration) -> EdgeView {
        timeout(wait, async {
            loop {
                if let Some(view) = self
                    .fleet()
                    .await
                    .into_iter()
                    .find(|v| v.id == id && v.link == link)
                {
                    return view;
                }
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
        })
        .await
        .unwrap_or_else(|_| panic!("{id} not {link:?} in time: {:?}", self.fleet.views()))
    }
}

/// Waits for `f` within [`CALL`].
async fn within<T>(f: impl std::future::Future<Output = T>) -> T {
    timeout(CALL, f).await.expect("no answer in time")
}

fn assert_error(answer: &(StatusCode, Value), status: u16, code: &str) {
    assert_eq!(answer.0.as_u16(), status, "{answer:?}");
    assert_eq!(answer.1["code"], code, "{answer:?}");
    assert!(
        answer.1["error"].as_str().is_some_and(|e| !e.is_empty()),
        "{answer:?}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_click_on_the_target_gets_a_box_and_bad_input_changes_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let seq = render(tmp.path());
    let edge = Edge::start(tmp.path(), "127.0.0.1:0".parse().unwrap()).await;
    let journal = Arc::new(Journal::open(tmp.path().join("journal.sqlite")).unwrap());
    let log = Arc::new(FlightLog::begin(journal.clone()).unwrap());
    let flight = log.flight();
    let station = Station::start(&[&edge], Some(log)).await;
    let (mut events, _) = within(tokio_tungstenite::connect_async(format!(
        "{}/api/events",
        station.base.replace("http://", "ws://")
    )))
    .await
    .unwrap();

    let live = station.until_link("e1", LinkState::Live, STARTUP).await;
    assert_eq!((live.frame_width, live.frame_height), (SIDE, SIDE));
    assert_eq!(
        (live.model_version, live.clicks, live.name.as_str()),
        (0, 0, "test-edge")
    );
    assert!(live.error.is_empty() && live.retry_in_s.is_none());

    // The ring keeps a second of frames: once it has moved on, frame 0 is stale.
    let status = timeout(STARTUP, async {
        loop {
            let status = edge.status().await;
            if status.oldest_frame_id > 0 {
                return status;
            }
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
    })
    .await
    .expect("the ring moved on in time");
    let newest = status.newest_frame_id;
    let click = "/api/edges/e1/click";
    assert_error(
        &station.post_raw(click, "{\"frame_id\": ").await,
        400,
        "invalid_argument",
    );
    assert_error(
        &station.post(click, json!({"frame_id": newest})).await,
        400,
        "invalid_argument",
    );
    assert_error(
        &station
            .post(click, json!({"frame_id": "one", "x": 1, "y": 1}))
            .await,
        400,
        "invalid_argument",
    );
    let outside = json!({"frame_id": newest, "x": -5.0, "y": 10.0});
    assert_error(
        &station.post(click, outside.clone()).await,
        400,
        "invalid_argument",
    );
    assert_error(
        &station.post("/api/edges/e1/negative", outside).await,
        400,
        "invalid_argument",
    );
    let stale = json!({"frame_id": 0, "x": 10.0, "y": 10.0});
    assert_error(&station.post(click, stale).await, 404, "not_found");
    let elsewhere = json!({"frame_id": newest, "x": 10.0, "y": 10.0});
    assert_error(
        &station.post("/api/edges/e9/click", elsewhere).await,
        404,
        "not_found",
    );
    assert_error(
        &station.post("/api/edges", json!({"url": "nonsense"})).await,
        400,
        "invalid_argument",
    );
    assert_error(
        &station.post("/api/edges", json!({"url": edge.url()})).await,
        409,
        "failed_precondition",
    );
    assert_error(&station.post("/api/nothing", json!({})).await, 404, "not_found");
    assert_eq!(edge.status().await.counters.unwrap().clicks, 0);
    assert_eq!(station.fleet().await.len(), 1);

    // A click at the centre of the target, on a frame still in the ring.
    let (frame_id, target) = timeout(CALL, async {
        loop {
            let status = edge.status().await;
            let id = status.newest_frame_id;
            if let Some(target) = seq.truth((id % seq.len() as u64) as usize) {
                return (id, target);
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    })
    .await
    .expect("a frame with the target in time");
    let (x, y) = target.center();
    let (status, reply) = station
        .post(click, json!({"frame_id": frame_id, "x": x, "y": y}))
        .await;
    assert_eq!(status, StatusCode::OK, "{reply}");
    assert_eq!(reply["click_id"], 1);
    let b = &reply["box"];
    let (bx, by, bw, bh) = (
        b["x"].as_f64().unwrap(),
        b["y"].as_f64().unwrap(),
        b["w"].as_f64().unwrap(),
        b["h"].as_f64().unwrap(),
    );
    assert!(
        bw > 0.0 && bh > 0.0 && (bx..bx + bw).contains(&x) && (by..by + bh).contains(&y),
        "{reply}"
    );
    assert!(
        ["started", "queued", "dropped"].contains(&reply["round"].as_str().unwrap()),
        "{reply}"
    );

    // The events socket tells the fleet, the click and the click's round.
    let (mut fleet, mut clicked, mut report) = (false, false, false);
    timeout(STARTUP, async {
        while !(fleet && clicked && report) {
            let message = events.next().await.expect("the socket stays open").unwrap();
            let tungstenite::Message::Text(text) = message else {
                continue;
            };
            let event: Value = serde_json::from_str(&text).unwrap();
            match event["type"].as_str().unwrap() {
                "fleet" => fleet = event["edges"][0]["id"] == "e1",
                "click" => {
                    clicked =
                        event["click_id"] == 1 && event["kind"] == "click" && event["frame_id"] == frame_id
                }
                "report" => report = event["edge"] == "e1" && event["model_version"].as_u64() > Some(0),
                other => panic!("unknown event {other}"),
            }
        }
    })
    .await
    .unwrap_or_else(|_| panic!("events in time: fleet {fleet}, click {clicked}, report {report}"));
    let view = station.until_link("e1", LinkState::Live, CALL).await;
    assert!(
        view.clicks == 1 && view.rounds >= 1 && view.model_version >= 1,
        "{view:?}"
    );
    assert!(view.fps > 0.0, "{view:?}");

    // The click's frame (and tracked ones) reach the journal with their JPEG.
    timeout(STARTUP, async {
        loop {
            let mut frames = Vec::new();
            journal
                .kept_frames(flight, |f| {
                    frames.push(f);
                    Ok::<_, clickbait_ground::journal::JournalError>(())
                })
                .unwrap();
            if frames.iter().any(|f| f.frame.frame_id == frame_id) {
                break;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    })
    .await
    .expect("the clicked frame in the journal in time");

    let (status, reply) = station.post("/api/edges/e1/undo", json!({})).await;
    assert_eq!(
        (status, reply["undone_click_id"].as_u64()),
        (StatusCode::OK, Some(1)),
        "{reply}"
    );
    assert!(journal.clicks(flight).unwrap()[0].undone);
    assert_error(
        &station.post("/api/edges/e1/undo", json!({})).await,
        409,
        "failed_precondition",
    );
    let zip = within(
        station
            .http
            .get(format!("{}/api/export?format=coco", station.base))
            .send(),
    )
    .await
    .unwrap();
    assert_eq!(zip.status(), StatusCode::OK);
    assert_eq!(zip.headers()["content-type"], "application/zip");
    let bad = within(
        station
            .http
            .get(format!("{}/api/export?format=png", station.base))
            .send(),
    )
    .await
    .unwrap();
    assert_eq!(bad.status(), StatusCode::BAD_REQUEST);

    let (status, reply) = station.post("/api/edges/e1/stop", json!({})).await;
    assert_eq!(
        (status, reply["state"].as_str()),
        (StatusCode::OK, Some("WAITING"))
    );
    let (status, reply) = station.post("/api/edges/e1/pause", json!({})).await;
    assert_eq!((status, reply["paused"].as_bool()), (StatusCode::OK, Some(true)));
    let (status, reply) = station.post("/api/edges/e1/resume", json!({})).await;
    assert_eq!((status, reply["paused"].as_bool()), (StatusCode::OK, Some(false)));
    edge.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_edge_that_restarts_shows_lost_then_live_again() {
    let tmp = tempfile::tempdir().unwrap();
    render(tmp.path());
    let edge = Edge::start(tmp.path(), "127.0.0.1:0".parse().unwrap()).await;
    let addr = edge.addr;
    let station = Station::start(&[&edge], None).await;
    station.until_link("e1", LinkState::Live, STARTUP).await;

    edge.stop().await;
    let lost = station.until_link("e1", LinkState::Lost, CALL).await;
    assert!(!lost.error.is_empty(), "{lost:?}");
    assert!(lost.retry_in_s.is_some_and(|s| s <= 5.0), "{lost:?}");
    let click = json!({"frame_id": 1, "x": 10.0, "y": 10.0});
    assert_error(
        &station.post("/api/edges/e1/click", click).await,
        503,
        "unavailable",
    );

    // The same port, a new edge process's worth of state.
    let edge = Edge::start(tmp.path(), addr).await;
    let live = station.until_link("e1", LinkState::Live, STARTUP).await;
    assert!(live.error.is_empty(), "{live:?}");
    edge.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_pushed_checkpoint_gives_the_second_edge_a_new_model() {
    let tmp = tempfile::tempdir().unwrap();
    render(tmp.path());
    let first = Edge::start(tmp.path(), "127.0.0.1:0".parse().unwrap()).await;
    let second = Edge::start(tmp.path(), "127.0.0.1:0".parse().unwrap()).await;
    let station = Station::start(&[&first, &second], None).await;
    station.until_link("e1", LinkState::Live, STARTUP).await;
    let before = station
        .until_link("e2", LinkState::Live, STARTUP)
        .await
        .model_version;

    assert_error(
        &station.post("/api/edges/e1/push", json!({"to": "e1"})).await,
        400,
        "invalid_argument",
    );
    assert_error(
        &station.post("/api/edges/e1/push", json!({"to": "e7"})).await,
        404,
        "not_found",
    );
    assert_error(
        &station.post("/api/edges/e1/push", json!({})).await,
        400,
        "invalid_argument",
    );
    let (status, reply) = station.post("/api/edges/e1/push", json!({"to": "e2"})).await;
    assert_eq!(status, StatusCode::OK, "{reply}");
    let version = reply["model_version"].as_u64().unwrap();
    assert!(version > before, "{reply}");
    assert_eq!(second.status().await.model_version, version);
    // The fleet view follows the edge's status on its next poll.
    let view = timeout(CALL, async {
        loop {
            let view = station.until_link("e2", LinkState::Live, CALL).await;
            if view.model_version >= version {
                return view;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    })
    .await
    .expect("the fleet view shows the pushed model");
    assert!(view.model_version >= version, "{view:?}");
    first.stop().await;
    second.stop().await;
}
