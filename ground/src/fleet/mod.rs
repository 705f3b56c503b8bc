//! The fleet: every edge the station links to, each kept live by its own
//! task ([`link`]), and the events the pages are told ([`Event`]).
//!
//! - [`client`]: the tonic client of one edge with its bearer token;
//! - [`link`]: one edge's state and the task that keeps it live;
//! - [`view`]: [`EdgeView`], the edge as the API shows it.

pub mod client;
pub mod link;
pub mod view;

pub use client::EdgeClient;
pub use link::{Acknowledged, EdgeLink};
pub use view::{BoxJson, EdgeView, LinkState};

use crate::events::Event;
use client::Bearer;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, OnceLock, Weak};
use std::time::Duration;
use tokio::sync::{broadcast, mpsc, Notify};
use tokio::task::JoinHandle;

/// Events a page may fall behind before it skips the oldest.
const EVENTS: usize = 256;
/// The longest time between two `fleet` events.
const FLEET_EVERY: Duration = Duration::from_secs(1);

/// Why the fleet refused a change.
#[derive(Debug, thiserror::Error)]
pub enum FleetError {
    /// The URL is not `http://host:port`.
    #[error("{0:?} is not an edge URL (http://host:port)")]
    BadUrl(String),
    /// The token cannot be sent as a header.
    #[error("the token is not a valid header value")]
    BadToken,
    /// The URL is in the fleet already.
    #[error("{url} is in the fleet already, as {id}")]
    Duplicate {
        /// The URL.
        url: String,
        /// The edge already linked to it.
        id: String,
    },
    /// No edge has this id.
    #[error("no edge {0} in the fleet")]
    Unknown(String),
}

/// Every edge the station links to.
pub struct Fleet {
    members: Mutex<Vec<Member>>,
    next_id: AtomicU64,
    events: broadcast::Sender<Event>,
    /// Notified when a link changes state, for a `fleet` event at once.
    changed: Arc<Notify>,
    /// Where the links send their edges' training events, once someone
    /// follows them ([`Fleet::follow_training_events`]).
    trained: Arc<OnceLock<mpsc::Sender<TrainedEvent>>>,
}

/// A frame that entered training on an edge: the edge's station id and the
/// edge's `TrainingEvent` (with the frame as JPEG).
pub type TrainedEvent = (String, clickbait_proto::v1::TrainingEvent);

/// Training events waiting for their follower; more are dropped (and said).
const TRAINED_EVENTS: usize = 64;

/// An edge and the task keeping its link; the task ends with it.
struct Member {
    link: Arc<EdgeLink>,
    task: JoinHandle<()>,
}

impl Drop for Member {
    fn drop(&mut self) {
        self.task.abort();
    }
}

impl Fleet {
    /// An empty fleet, announcing itself as `fleet` events (needs a tokio
    /// runtime).
    pub fn new() -> Arc<Self> {
        let fleet = Arc::new(Self {
            members: Mutex::new(Vec::new()),
            next_id: AtomicU64::new(1),
            events: broadcast::channel(EVENTS).0,
            changed: Arc::new(Notify::new()),
            trained: Arc::new(OnceLock::new()),
        });
        tokio::spawn(announce(Arc::downgrade(&fleet), fleet.changed.clone()));
        fleet
    }

    /// From now on every link also follows its edge's `TrainingEvents`
    /// (from its next connection on: call it before adding edges) and sends
    /// them here. Only the first call gets them.
    pub fn follow_training_events(&self) -> Option<mpsc::Receiver<TrainedEvent>> {
        let (sender, receiver) = mpsc::channel(TRAINED_EVENTS);
        self.trained.set(sender).ok().map(|()| receiver)
    }

    fn lock(&self) -> MutexGuard<'_, Vec<Member>> {
        self.members.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Adds the edge at `url` and starts its link (needs a tokio runtime).
    pub fn add(&self, url: &str, token: Option<&str>) -> Result<EdgeView, FleetError> {
        let endpoint = client::endpoint(url).ok_or_else(|| FleetError::BadUrl(url.to_string()))?;
        let bearer = Bearer::new(token).ok_or(FleetError::BadToken)?;
        let mut members = self.lock();
        if let Some(m) = members.iter().find(|m| m.link.url() == url) {
            return Err(FleetError::Duplicate {
                url: url.to_string(),
                id: m.link.id().to_string(),
            });
        }
        let id = format!("e{}", self.next_id.fetch_add(1, Ordering::Relaxed));
        let link = Arc::new(EdgeLink::new(id, url.to_string(), endpoint, bearer));
        let task = tokio::spawn(link::run(
            link.clone(),
            self.changed.clone(),
            self.events.clone(),
            self.trained.clone(),
        ));
        let view = link.view();
        members.push(Member { link, task });
        drop(members);
        self.changed.notify_one();
        Ok(view)
    }

    /// Removes edge `id`, ending its link.
    pub fn remove(&self, id: &str) -> Result<(), FleetError> {
        let mut members = self.lock();
        let at = members
            .iter()
            .position(|m| m.link.id() == id)
            .ok_or_else(|| FleetError::Unknown(id.to_string()))?;
        let member = members.remove(at);
        drop(members);
        drop(member);
        self.changed.notify_one();
        Ok(())
    }

    /// Edge `id`.
    pub fn get(&self, id: &str) -> Result<Arc<EdgeLink>, FleetError> {
        self.lock()
            .iter()
            .find(|m| m.link.id() == id)
            .map(|m| m.link.clone())
            .ok_or_else(|| FleetError::Unknown(id.to_string()))
    }

    /// Every edge as the API shows it, in the order added.
    pub fn views(&self) -> Vec<EdgeView> {
        let links: Vec<_> = self.lock().iter().map(|m| m.link.clone()).collect();
        links.iter().map(|l| l.view()).collect()
    }

    /// The station's events from now on.
    pub fn subscribe(&self) -> broadcast::Receiver<Event> {
        self.events.subscribe()
    }

    /// Tells every page `event`.
    pub fn announce(&self, event: Event) {
        // No page listening is not an error.
        let _ = self.events.send(event);
    }

    /// Ends every link (the fleet stays empty).
    pub fn clear(&self) {
        let members = std::mem::take(&mut *self.lock());
        drop(members);
    }
}

/// Sends a `fleet` event on every change and at least every second, while
/// the fleet exists.
async fn announce(fleet: Weak<Fleet>, changed: Arc<Notify>) {
    loop {
        let _ = tokio::time::timeout(FLEET_EVERY, changed.notified()).await;
        let Some(fleet) = fleet.upgrade() else { return };
        fleet.announce(Event::Fleet { edges: fleet.views() });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn edges_are_added_once_and_removed_by_id() {
        let fleet = Fleet::new();
        let e1 = fleet.add("http://127.0.0.1:9", None).unwrap();
        assert_eq!((e1.id.as_str(), e1.link), ("e1", LinkState::Connecting));
        assert!(matches!(
            fleet.add("http://127.0.0.1:9", None),
            Err(FleetError::Duplicate { .. })
        ));
        assert!(matches!(
            fleet.add("127.0.0.1:9", None),
            Err(FleetError::BadUrl(_))
        ));
        assert!(matches!(
            fleet.add("http://127.0.0.1:10", Some("a\nb")),
            Err(FleetError::BadToken)
        ));
        let e2 = fleet.add("http://127.0.0.1:10", Some("t")).unwrap();
        assert_eq!(e2.id, "e2");
        fleet.remove("e1").unwrap();
        assert!(matches!(fleet.remove("e1"), Err(FleetError::Unknown(_))));
        let ids: Vec<_> = fleet.views().into_iter().map(|v| v.id).collect();
        assert_eq!(ids, ["e2"]);
    }

    #[tokio::test]
    async fn an_unreachable_edge_shows_lost_with_its_error() {
        // Port 9 (discard) on loopback: nothing listens there.
        let fleet = Fleet::new();
        let mut events = fleet.subscribe();
        fleet.add("http://127.0.0.1:9", None).unwrap();
        let lost = tokio::time::timeout(Duration::from_secs(10), async {
            loop {
                if let Ok(Event::Fleet { edges }) = events.recv().await {
                    if edges[0].link == LinkState::Lost {
                        return edges.into_iter().next().unwrap();
                    }
                }
            }
        })
        .await
        .expect("lost within 10 s");
        assert!(!lost.error.is_empty());
        let retry = lost.retry_in_s.expect("a retry time");
        assert!(retry <= link::FIRST_RETRY.as_secs_f64());
    }
}
