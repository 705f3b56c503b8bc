//! The flight being flown: the journal every acknowledged command and every
//! training report of this run goes into ([`FlightLog`]).
//!
//! Handlers record a click after the edge answered and before they answer
//! the browser, in one durable write: a click the edge refused leaves no
//! trace, and a crash loses only clicks nobody was told about. Reports are
//! recorded by [`FlightLog::follow`] from the fleet's events, off the
//! handlers' path.

use crate::events::{ClickKind as EventKind, Event};
use crate::fleet::BoxJson;
use crate::fleet::{Fleet, TrainedEvent};
use crate::journal::TrainedFrame;
use crate::journal::{BBox, ClickId, ClickKind, FlightId, Journal, JournalError, NewClick, RoundRecord};
use std::sync::Arc;
use std::time::{SystemTime, UNIX_EPOCH};
use tokio::sync::broadcast::{self, error::RecvError};
use tokio::sync::mpsc;

/// The journal and this run's flight in it.
pub struct FlightLog {
    journal: Arc<Journal>,
    flight: FlightId,
}

/// Why the journal could not record something.
#[derive(Debug, thiserror::Error)]
pub enum FlightError {
    /// The journal refused.
    #[error(transparent)]
    Journal(#[from] JournalError),
    /// The blocking task that wrote it did not finish.
    #[error("the journal's writer stopped: {0}")]
    Writer(#[from] tokio::task::JoinError),
}

impl FlightLog {
    /// Begins a new flight in `journal`.
    pub fn begin(journal: Arc<Journal>) -> Result<Self, JournalError> {
        let flight = journal.begin_flight()?;
        Ok(Self { journal, flight })
    }

    /// The journal.
    pub fn journal(&self) -> &Arc<Journal> {
        &self.journal
    }

    /// This run's flight.
    pub fn flight(&self) -> FlightId {
        self.flight
    }

    /// Runs `write` on the journal off the async workers (it waits on the disk).
    async fn write<T: Send + 'static>(
        &self,
        write: impl FnOnce(&Journal, FlightId) -> Result<T, JournalError> + Send + 'static,
    ) -> Result<T, FlightError> {
        let (journal, flight) = (self.journal.clone(), self.flight);
        Ok(tokio::task::spawn_blocking(move || write(&journal, flight)).await??)
    }
}

/// What a handler records of an acknowledged click or negative click.
pub struct Acknowledged {
    /// The edge's station id.
    pub edge: String,
    /// The frame it was made on.
    pub frame_id: u64,
    /// Where, in frame pixels.
    pub x: f64,
    /// Where, in frame pixels.
    pub y: f64,
    /// Positive or negative.
    pub kind: EventKind,
    /// The box the edge answered.
    pub bbox: BoxJson,
    /// The edge's number for the click.
    pub edge_click: u64,
}

impl FlightLog {
    /// Records an acknowledged click: its id once it is durable.
    pub async fn click(&self, click: Acknowledged) -> Result<ClickId, FlightError> {
        let kind = match click.kind {
            EventKind::Negative => ClickKind::Negative,
            _ => ClickKind::Click,
        };
        let new = NewClick {
            edge: click.edge,
            frame_id: click.frame_id,
            x: click.x,
            y: click.y,
            kind,
            bbox: Some(BBox {
                x: click.bbox.x,
                y: click.bbox.y,
                w: click.bbox.w,
                h: click.bbox.h,
            }),
            edge_click: Some(click.edge_click),
        };
        self.write(move |j, flight| j.record_click(flight, &new)).await
    }

    /// Marks `click` undone on `edge`, and the model version the undo
    /// published.
    pub async fn undo(&self, click: ClickId, edge: String, model_version: u64) -> Result<(), FlightError> {
        self.write(move |j, flight| {
            j.record_undo(click)?;
            j.record_model_version(flight, &edge, model_version, "undo")
        })
        .await
    }

    /// Records that `edge` runs model `version` now, and why.
    pub async fn model_version(
        &self,
        edge: String,
        version: u64,
        cause: &'static str,
    ) -> Result<(), FlightError> {
        self.write(move |j, flight| j.record_model_version(flight, &edge, version, cause))
            .await
    }

    /// Records `fleet`'s training reports and the frames its edges train on
    /// into this flight, off the handlers' path. Call it before adding
    /// edges, so every link follows their frames.
    pub fn attach(self: &Arc<Self>, fleet: &Fleet) {
        tokio::spawn(self.clone().follow(fleet.subscribe()));
        if let Some(frames) = fleet.follow_training_events() {
            tokio::spawn(self.clone().record_frames(frames));
        }
    }

    /// Records every training report of the fleet's `events` until the
    /// fleet ends. Reports the journal fell too far behind to read (more
    /// than the events channel holds) are skipped.
    pub async fn follow(self: Arc<Self>, mut events: broadcast::Receiver<Event>) {
        loop {
            let report = match events.recv().await {
                Ok(Event::Report(report)) => report,
                Ok(_) | Err(RecvError::Lagged(_)) => continue,
                Err(RecvError::Closed) => return,
            };
            let at_ms = SystemTime::now()
                .duration_since(UNIX_EPOCH)
                .map_or(0, |d| d.as_millis() as u64);
            let trained = report.round > 0 && report.error.is_empty();
            let record = RoundRecord {
                edge: report.edge.clone(),
                round: report.round,
                loss: (report.round > 0).then_some(report.loss),
                model_version: report.model_version,
                ap: report.ap,
                at_ms,
            };
            let written = self
                .write(move |j, flight| {
                    j.record_round(flight, &record)?;
                    if trained {
                        j.record_model_version(flight, &record.edge, record.model_version, "round")?;
                    }
                    Ok(())
                })
                .await;
            if let Err(e) = written {
                eprintln!("journal: a report of {} was not recorded: {e}", report.edge);
            }
        }
    }

    /// Records every frame that entered training on an edge (the fleet's
    /// [`crate::fleet::Fleet::follow_training_events`]), with its JPEG, until
    /// the fleet ends: the exports' frames.
    pub async fn record_frames(self: Arc<Self>, mut frames: mpsc::Receiver<TrainedEvent>) {
        while let Some((edge, event)) = frames.recv().await {
            let Some(frame) = TrainedFrame::from_event(&edge, event) else {
                continue;
            };
            let written = self
                .write(move |j, flight| j.record_trained_frame(flight, &frame))
                .await;
            if let Err(e) = written {
                eprintln!("journal: a trained frame of {edge} was not recorded: {e}");
            }
        }
    }
}
