//! One edge's link: what the station holds of it ([`EdgeLink`]) and the task
//! that keeps it live (`run`): connect, read `Status`, hold `Subscribe` and
//! `TrainingReports` open (and `TrainingEvents` when the journal follows
//! them), and when anything fails, show the link `lost` with
//! its error and try again after a backoff (0.5 s doubling to 5 s, back to
//! 0.5 s once a link was live).

use super::client::{self, Bearer, EdgeClient};
use super::view::{state_name, EdgeView, LinkState};
use super::TrainedEvent;
use crate::events::{Event, ReportEvent};
use clickbait_proto::v1 as pb;
use std::collections::VecDeque;
use std::sync::{Arc, Mutex, MutexGuard, OnceLock};
use std::time::Duration;
use tokio::sync::{broadcast, mpsc, Notify};
use tokio::time::{timeout, Instant};
use tonic::transport::Endpoint;

/// The first retry's delay after a failure.
pub const FIRST_RETRY: Duration = Duration::from_millis(500);
/// The longest delay between retries.
pub const MAX_RETRY: Duration = Duration::from_secs(5);
/// How long `Status` and opening a stream may take.
const CALL: Duration = Duration::from_secs(5);
/// The window `fps` is measured over.
const FPS_WINDOW: Duration = Duration::from_secs(1);

/// An edge of the fleet: where it is, and what its link knows now.
pub struct EdgeLink {
    id: String,
    url: String,
    endpoint: Endpoint,
    bearer: Bearer,
    inner: Mutex<Inner>,
}

/// What changes, under one short lock.
struct Inner {
    view: EdgeView,
    /// The live link's client; `None` unless live.
    client: Option<EdgeClient>,
    /// Arrival times of the last second's `Subscribe` updates.
    arrivals: VecDeque<Instant>,
    /// When a lost link is tried again.
    retry_at: Option<Instant>,
    /// The last acknowledged clicks, newest last, for undo.
    clicks: VecDeque<Acknowledged>,
}

/// Clicks remembered per edge for undo (the edge undoes its last four).
const UNDOABLE: usize = 8;

/// An acknowledged click or negative click.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Acknowledged {
    /// The station's id.
    pub click_id: u64,
    /// The frame it was made on.
    pub frame_id: u64,
    /// The edge's number for it.
    pub edge_click: u64,
}

/// Why a link failed, in words for the operator.
#[derive(Debug, thiserror::Error)]
enum LinkError {
    #[error("{}", chain(.0))]
    Transport(#[from] tonic::transport::Error),
    #[error("{}: {}", .0.code(), .0.message())]
    Status(#[from] tonic::Status),
    #[error("the edge ended its {0} stream")]
    Ended(&'static str),
    #[error("no answer within {0:?}")]
    Timeout(Duration),
}

/// An error and its sources, one after the other.
fn chain(error: &dyn std::error::Error) -> String {
    let mut text = error.to_string();
    let mut source = error.source();
    while let Some(e) = source {
        text.push_str(": ");
        text.push_str(&e.to_string());
        source = e.source();
    }
    text
}

impl EdgeLink {
    pub(super) fn new(id: String, url: String, endpoint: Endpoint, bearer: Bearer) -> Self {
        let view = EdgeView::new(id.clone(), url.clone());
        Self {
            id,
            url,
            endpoint,
            bearer,
            inner: Mutex::new(Inner {
                view,
                client: None,
                arrivals: VecDeque::new(),
                retry_at: None,
                clicks: VecDeque::new(),
            }),
        }
    }

    /// The station's id of the edge.
    pub fn id(&self) -> &str {
        &self.id
    }

    /// Where the edge is reached.
    pub fn url(&self) -> &str {
        &self.url
    }

    fn lock(&self) -> MutexGuard<'_, Inner> {
        // A panic under this lock leaves plain data behind: keep using it.
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The edge as the API shows it now.
    pub fn view(&self) -> EdgeView {
        let now = Instant::now();
        let mut inner = self.lock();
        forget_before(&mut inner.arrivals, now);
        let mut view = inner.view.clone();
        view.fps = inner.arrivals.len() as f64 / FPS_WINDOW.as_secs_f64();
        view.retry_in_s = inner
            .retry_at
            .map(|at| at.saturating_duration_since(now).as_secs_f64());
        view
    }

    /// The live link's client, or the link's error while it is not live.
    pub fn client(&self) -> Result<EdgeClient, String> {
        let inner = self.lock();
        inner.client.clone().ok_or_else(|| match inner.view.link {
            LinkState::Connecting => format!("edge {} is still connecting", self.id),
            _ => format!("edge {} is not reachable: {}", self.id, inner.view.error),
        })
    }

    /// Changes the view with what a command's reply told.
    pub fn update(&self, change: impl FnOnce(&mut EdgeView)) {
        change(&mut self.lock().view);
    }

    /// Remembers an acknowledged click, for undo.
    pub fn push_click(&self, click: Acknowledged) {
        let mut inner = self.lock();
        if inner.clicks.len() == UNDOABLE {
            inner.clicks.pop_front();
        }
        inner.clicks.push_back(click);
    }

    /// Forgets the click the edge numbered `edge_click` (undone), if the
    /// station acknowledged it.
    pub fn undone(&self, edge_click: u64) -> Option<Acknowledged> {
        let mut inner = self.lock();
        let at = inner.clicks.iter().rposition(|c| c.edge_click == edge_click)?;
        inner.clicks.remove(at)
    }

    fn live(&self, status: &pb::StatusReply, client: EdgeClient) {
        let mut inner = self.lock();
        inner.view.status(status);
        // An edge that counts fewer clicks than it numbered has restarted:
        // its numbers start again, the old clicks cannot be undone.
        let counted = status
            .counters
            .as_ref()
            .map_or(0, |c| c.clicks + c.negative_clicks);
        if inner.clicks.back().is_some_and(|c| c.edge_click > counted) {
            inner.clicks.clear();
        }
        inner.view.link = LinkState::Live;
        inner.view.error.clear();
        inner.retry_at = None;
        inner.client = Some(client);
    }

    fn lost(&self, error: &LinkError, retry: Duration) {
        let mut inner = self.lock();
        inner.view.link = LinkState::Lost;
        inner.view.error = error.to_string();
        inner.retry_at = Some(Instant::now() + retry);
        inner.client = None;
        inner.arrivals.clear();
    }

    fn frame(&self, update: &pb::FrameUpdate) {
        let now = Instant::now();
        let mut inner = self.lock();
        forget_before(&mut inner.arrivals, now);
        inner.arrivals.push_back(now);
        let view = &mut inner.view;
        view.model_version = update.model_version;
        view.state = state_name(update.state).into();
        view.counters(update.counters.as_ref());
    }

    fn report(&self, report: &pb::TrainingReport) -> ReportEvent {
        let mut inner = self.lock();
        let view = &mut inner.view;
        view.model_version = view.model_version.max(report.model_version);
        view.counters(report.counters.as_ref());
        if report.ap.is_some() {
            view.ap = report.ap;
            view.has_test = true;
        }
        ReportEvent {
            edge: self.id.clone(),
            round: report.round,
            loss: report.loss,
            model_version: report.model_version,
            clicked: report.clicked,
            rounds: view.rounds,
            clicks: view.clicks,
            ap: report.ap,
            error: report.error.clone(),
        }
    }
}

/// Drops the arrivals older than the fps window.
fn forget_before(arrivals: &mut VecDeque<Instant>, now: Instant) {
    while arrivals
        .front()
        .is_some_and(|&t| now.duration_since(t) > FPS_WINDOW)
    {
        arrivals.pop_front();
    }
}

/// Keeps `link` live until the task is aborted: `changed` is notified on
/// every change of its state, reports go to `events`.
pub(super) async fn run(
    link: Arc<EdgeLink>,
    changed: Arc<Notify>,
    events: broadcast::Sender<Event>,
    trained: Arc<OnceLock<mpsc::Sender<TrainedEvent>>>,
) {
    let mut retry = FIRST_RETRY;
    loop {
        let (was_live, error) = session(&link, &changed, &events, trained.get()).await;
        if was_live {
            retry = FIRST_RETRY;
        }
        link.lost(&error, retry);
        changed.notify_one();
        tokio::time::sleep(retry).await;
        retry = (retry * 2).min(MAX_RETRY);
    }
}

/// One connection, until it fails: whether it got live, and why it ended.
async fn session(
    link: &EdgeLink,
    changed: &Notify,
    events: &broadcast::Sender<Event>,
    trained: Option<&mpsc::Sender<TrainedEvent>>,
) -> (bool, LinkError) {
    let (mut updates, mut reports, mut training) = match open(link, trained.is_some()).await {
        Ok(streams) => streams,
        Err(e) => return (false, e),
    };
    changed.notify_one();
    let mut lost_events = 0u64;
    let error = loop {
        tokio::select! {
            update = updates.message() => match update {
                Ok(Some(update)) => link.frame(&update),
                Ok(None) => break LinkError::Ended("Subscribe"),
                Err(status) => break status.into(),
            },
            report = reports.message() => match report {
                // Nobody listening is not an error.
                Ok(Some(report)) => drop(events.send(Event::Report(link.report(&report)))),
                Ok(None) => break LinkError::Ended("TrainingReports"),
                Err(status) => break status.into(),
            },
            event = next_event(&mut training) => match (event, trained) {
                (Ok(Some(event)), Some(follower)) => {
                    if follower.try_send((link.id().to_string(), event)).is_err() {
                        lost_events += 1;
                        eprintln!("ground: {} training events of {} not recorded (the journal is behind)", lost_events, link.id());
                    }
                }
                (Ok(None), _) => break LinkError::Ended("TrainingEvents"),
                (Err(status), _) => break status.into(),
                (Ok(Some(_)), None) => {}
            },
        }
    };
    (true, error)
}

type Streams = (
    tonic::Streaming<pb::FrameUpdate>,
    tonic::Streaming<pb::TrainingReport>,
    Option<tonic::Streaming<pb::TrainingEvent>>,
);

/// Connects, reads `Status`, opens the streams (`TrainingEvents` too when
/// `training` is asked for) and marks the link live.
async fn open(link: &EdgeLink, training: bool) -> Result<Streams, LinkError> {
    let mut client = client::connect(&link.endpoint, link.bearer.clone()).await?;
    let status = within(client.status(pb::StatusRequest {})).await?;
    let updates = within(client.subscribe(pb::SubscribeRequest {})).await?;
    let reports = within(client.training_reports(pb::TrainingReportsRequest {})).await?;
    let events = match training {
        true => Some(within(client.training_events(pb::TrainingEventsRequest { quality: 0 })).await?),
        false => None,
    };
    link.live(&status, client);
    Ok((updates, reports, events))
}

/// The next training event, or never when the link does not follow them.
async fn next_event(
    events: &mut Option<tonic::Streaming<pb::TrainingEvent>>,
) -> Result<Option<pb::TrainingEvent>, tonic::Status> {
    match events {
        Some(events) => events.message().await,
        None => std::future::pending().await,
    }
}

async fn within<T>(
    call: impl std::future::Future<Output = Result<tonic::Response<T>, tonic::Status>>,
) -> Result<T, LinkError> {
    match timeout(CALL, call).await {
        Ok(reply) => Ok(reply?.into_inner()),
        Err(_) => Err(LinkError::Timeout(CALL)),
    }
}
