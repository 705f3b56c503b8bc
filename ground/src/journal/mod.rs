//! The flight journal: every click, negative click, box, undo, trained
//! frame, round and model version of the ground station, in one SQLite file
//! on its disk.
//!
//! A flight is one run of the ground station ([`Journal::begin_flight`]).
//! Each `record_*` call is one transaction that SQLite has made durable
//! (WAL with `synchronous=FULL`: the log is fsync'd at every commit) before
//! it returns, so a handler that records a click before it answers the
//! browser never acknowledges a click a crash could lose.
//!
//! Calls block on the disk: from async handlers, run them in
//! `tokio::task::spawn_blocking` with the `Arc<Journal>` moved in. The
//! connection sits behind a plain mutex rather than on a writer thread of
//! its own: SQLite serialises writers anyway, each call is one short
//! transaction, and a caller wants its own result back (the click's id)
//! before it goes on, which a writer thread would only add a channel and a
//! reply to. Reads that take long ([`Journal::kept_frames`], the exports)
//! open their own read-only connection, so they never hold the writers up
//! (WAL lets readers and a writer run together).

mod records;
mod schema;

pub use records::{
    BBox, Click, ClickId, ClickKind, EdgeRecord, Flight, FlightId, FrameKind, ModelVersion, NewClick,
    RoundRecord, StoredFrame, TrainedFrame,
};

use rusqlite::{params, Connection, OpenFlags, OptionalExtension, Row};
use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard, PoisonError};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

/// How long a call waits for another connection's lock (an export's
/// reader, another process) before it fails.
const BUSY_TIMEOUT: Duration = Duration::from_secs(5);

/// Why a journal call failed.
#[derive(Debug, thiserror::Error)]
pub enum JournalError {
    /// The file could not be opened or set up.
    #[error("opening the journal {path}: {source}")]
    Open {
        /// The journal's file.
        path: PathBuf,
        /// SQLite's error.
        #[source]
        source: rusqlite::Error,
    },
    /// The file was written by a newer build (left untouched).
    #[error("the journal {path} has schema version {found}; this build knows up to {known}")]
    Newer {
        /// The journal's file.
        path: PathBuf,
        /// Its schema version.
        found: u32,
        /// The newest this build knows.
        known: u32,
    },
    /// A click id the journal does not hold.
    #[error("no click {0} in the journal")]
    NoClick(ClickId),
    /// A read or write failed.
    #[error("journal: {0}")]
    Sql(#[from] rusqlite::Error),
}

/// The journal (see the [module docs](self)); share it as `Arc<Journal>`.
pub struct Journal {
    path: PathBuf,
    conn: Mutex<Connection>,
}

fn now_ms() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as u64)
}

impl Journal {
    /// Opens the journal at `path`, creating the file and its tables, or
    /// bringing an older file's schema up to date.
    pub fn open(path: impl AsRef<Path>) -> Result<Self, JournalError> {
        let path = path.as_ref().to_path_buf();
        let open_error = |source| JournalError::Open {
            path: path.clone(),
            source,
        };
        let mut conn = Connection::open(&path).map_err(open_error)?;
        conn.busy_timeout(BUSY_TIMEOUT).map_err(open_error)?;
        // WAL keeps readers off the writer's back; FULL fsyncs every commit.
        let mode: String = conn
            .pragma_update_and_check(None, "journal_mode", "wal", |row| row.get(0))
            .map_err(open_error)?;
        if !mode.eq_ignore_ascii_case("wal") {
            // A file system without shared memory keeps the rollback
            // journal, which is as durable with `synchronous=FULL`.
            eprintln!("journal {}: journal_mode {mode}, not wal", path.display());
        }
        conn.pragma_update(None, "synchronous", "FULL")
            .map_err(open_error)?;
        conn.pragma_update(None, "foreign_keys", true)
            .map_err(open_error)?;
        match schema::migrate(&mut conn).map_err(open_error)? {
            schema::Migrated::Current => {}
            schema::Migrated::Newer(found) => {
                return Err(JournalError::Newer {
                    path,
                    found,
                    known: schema::current(),
                })
            }
        }
        Ok(Self {
            path,
            conn: Mutex::new(conn),
        })
    }

    /// The journal's file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn conn(&self) -> MutexGuard<'_, Connection> {
        // A caller that panicked left no transaction open (it rolls back
        // on drop), so the connection is still sound.
        self.conn.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Starts a new flight (call once per run of the ground station).
    pub fn begin_flight(&self) -> Result<FlightId, JournalError> {
        let conn = self.conn();
        conn.execute("INSERT INTO flights (started_at_ms) VALUES (?1)", [now_ms()])?;
        Ok(FlightId(conn.last_insert_rowid()))
    }

    /// Every flight, oldest first.
    pub fn flights(&self) -> Result<Vec<Flight>, JournalError> {
        let conn = self.conn();
        let mut statement = conn.prepare("SELECT id, started_at_ms FROM flights ORDER BY id")?;
        let flights = statement.query_map([], |row| {
            Ok(Flight {
                id: FlightId(row.get(0)?),
                started_at_ms: row.get(1)?,
            })
        })?;
        Ok(flights.collect::<Result<_, _>>()?)
    }

    /// The newest flight, if any.
    pub fn latest_flight(&self) -> Result<Option<FlightId>, JournalError> {
        let conn = self.conn();
        let id = conn.query_row("SELECT max(id) FROM flights", [], |row| {
            row.get::<_, Option<i64>>(0)
        })?;
        Ok(id.map(FlightId))
    }

    /// Records an edge of the fleet, or updates the one with its ground id.
    pub fn record_edge(&self, edge: &EdgeRecord) -> Result<(), JournalError> {
        self.conn().execute(
            "INSERT INTO edges (ground_id, url, name, edge_id) VALUES (?1, ?2, ?3, ?4)
             ON CONFLICT (ground_id) DO UPDATE
             SET url = excluded.url, name = excluded.name, edge_id = excluded.edge_id",
            params![edge.ground_id, edge.url, edge.name, edge.edge_id],
        )?;
        Ok(())
    }

    /// Every edge ever recorded, by ground id.
    pub fn edges(&self) -> Result<Vec<EdgeRecord>, JournalError> {
        let conn = self.conn();
        let mut statement =
            conn.prepare("SELECT ground_id, url, name, edge_id FROM edges ORDER BY ground_id")?;
        let edges = statement.query_map([], |row| {
            Ok(EdgeRecord {
                ground_id: row.get(0)?,
                url: row.get(1)?,
                name: row.get(2)?,
                edge_id: row.get(3)?,
            })
        })?;
        Ok(edges.collect::<Result<_, _>>()?)
    }

    /// Records a click of `flight`; it is durable when this returns.
    pub fn record_click(&self, flight: FlightId, click: &NewClick) -> Result<ClickId, JournalError> {
        let now = now_ms();
        let acknowledged = click.bbox.map(|_| now);
        let b = click.bbox;
        let conn = self.conn();
        conn.execute(
            "INSERT INTO clicks (flight, edge, frame_id, x, y, kind, box_x, box_y, box_w, box_h,
                                 edge_click, recorded_at_ms, acknowledged_at_ms)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13)",
            params![
                flight.0,
                click.edge,
                click.frame_id,
                click.x,
                click.y,
                click.kind,
                b.map(|b| b.x),
                b.map(|b| b.y),
                b.map(|b| b.w),
                b.map(|b| b.h),
                click.edge_click,
                now,
                acknowledged,
            ],
        )?;
        Ok(ClickId(conn.last_insert_rowid()))
    }

    /// Records the box the edge answered for `click` (and its number for
    /// the click): the click is acknowledged from now on.
    pub fn record_box(
        &self,
        click: ClickId,
        bbox: BBox,
        edge_click: Option<u64>,
    ) -> Result<(), JournalError> {
        let changed = self.conn().execute(
            "UPDATE clicks SET box_x = ?2, box_y = ?3, box_w = ?4, box_h = ?5,
                               edge_click = coalesce(?6, edge_click), acknowledged_at_ms = ?7
             WHERE id = ?1",
            params![click.0, bbox.x, bbox.y, bbox.w, bbox.h, edge_click, now_ms()],
        )?;
        if changed == 0 {
            return Err(JournalError::NoClick(click));
        }
        Ok(())
    }

    /// Marks `click` undone: it and every frame trained from it leave the
    /// exports.
    pub fn record_undo(&self, click: ClickId) -> Result<(), JournalError> {
        let changed = self
            .conn()
            .execute("UPDATE clicks SET undone = 1 WHERE id = ?1", [click.0])?;
        if changed == 0 {
            return Err(JournalError::NoClick(click));
        }
        Ok(())
    }

    /// The newest positive click on `edge` in `flight` not undone yet (what
    /// an undo names).
    pub fn last_click(&self, flight: FlightId, edge: &str) -> Result<Option<ClickId>, JournalError> {
        let id = self.conn().query_row(
            "SELECT max(id) FROM clicks
                 WHERE flight = ?1 AND edge = ?2 AND kind = 'click' AND undone = 0",
            params![flight.0, edge],
            |row| row.get::<_, Option<i64>>(0),
        )?;
        Ok(id.map(ClickId))
    }

    /// The click of `flight` on `edge` that the edge numbered `edge_click`
    /// (the newest, should the edge have restarted and counted again).
    pub fn find_click(
        &self,
        flight: FlightId,
        edge: &str,
        kind: ClickKind,
        edge_click: u64,
    ) -> Result<Option<ClickId>, JournalError> {
        find_click(&self.conn(), flight, edge, kind, edge_click)
    }

    /// Records a frame the edge trained on, tied to the click it descends
    /// from when the journal has that click (which it returns).
    pub fn record_trained_frame(
        &self,
        flight: FlightId,
        frame: &TrainedFrame,
    ) -> Result<Option<ClickId>, JournalError> {
        let conn = self.conn();
        let click = find_click(
            &conn,
            flight,
            &frame.edge,
            frame.kind.click_kind(),
            frame.edge_click,
        )?;
        let b = frame.bbox;
        conn.execute(
            "INSERT INTO trained_frames (flight, edge, click, edge_click, frame_id, kind,
                                         box_x, box_y, box_w, box_h, width, height, jpeg,
                                         recorded_at_ms)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14)",
            params![
                flight.0,
                frame.edge,
                click.map(|c| c.0),
                frame.edge_click,
                frame.frame_id,
                frame.kind,
                b.x,
                b.y,
                b.w,
                b.h,
                frame.width,
                frame.height,
                frame.jpeg,
                now_ms(),
            ],
        )?;
        Ok(click)
    }

    /// Records a finished round (or an AP report) of `flight`.
    pub fn record_round(&self, flight: FlightId, round: &RoundRecord) -> Result<(), JournalError> {
        self.conn().execute(
            "INSERT INTO rounds (flight, edge, round, loss, model_version, ap, at_ms)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)",
            params![
                flight.0,
                round.edge,
                round.round,
                round.loss,
                round.model_version,
                round.ap,
                round.at_ms
            ],
        )?;
        Ok(())
    }

    /// Records that `edge` now runs model `version`, and why (`"round"`,
    /// `"reset"`, `"undo"`, `"push"`: a word for people).
    pub fn record_model_version(
        &self,
        flight: FlightId,
        edge: &str,
        version: u64,
        cause: &str,
    ) -> Result<(), JournalError> {
        self.conn().execute(
            "INSERT INTO model_versions (flight, edge, version, cause, at_ms)
             VALUES (?1, ?2, ?3, ?4, ?5)",
            params![flight.0, edge, version, cause, now_ms()],
        )?;
        Ok(())
    }

    /// The clicks of `flight`, oldest first.
    pub fn clicks(&self, flight: FlightId) -> Result<Vec<Click>, JournalError> {
        let conn = self.conn();
        let mut statement = conn.prepare(
            "SELECT id, flight, edge, frame_id, x, y, kind, box_x, box_y, box_w, box_h,
                    edge_click, undone, recorded_at_ms, acknowledged_at_ms
             FROM clicks WHERE flight = ?1 ORDER BY id",
        )?;
        let clicks = statement.query_map([flight.0], |row| {
            Ok(Click {
                id: ClickId(row.get(0)?),
                flight: FlightId(row.get(1)?),
                click: NewClick {
                    edge: row.get(2)?,
                    frame_id: row.get(3)?,
                    x: row.get(4)?,
                    y: row.get(5)?,
                    kind: row.get(6)?,
                    bbox: optional_box(row, 7)?,
                    edge_click: row.get(11)?,
                },
                undone: row.get(12)?,
                recorded_at_ms: row.get(13)?,
                acknowledged_at_ms: row.get(14)?,
            })
        })?;
        Ok(clicks.collect::<Result<_, _>>()?)
    }

    /// The rounds (and AP reports) of `flight`, oldest first.
    pub fn rounds(&self, flight: FlightId) -> Result<Vec<RoundRecord>, JournalError> {
        let conn = self.conn();
        let mut statement = conn.prepare(
            "SELECT edge, round, loss, model_version, ap, at_ms FROM rounds
             WHERE flight = ?1 ORDER BY id",
        )?;
        let rounds = statement.query_map([flight.0], |row| {
            Ok(RoundRecord {
                edge: row.get(0)?,
                round: row.get(1)?,
                loss: row.get(2)?,
                model_version: row.get(3)?,
                ap: row.get(4)?,
                at_ms: row.get(5)?,
            })
        })?;
        Ok(rounds.collect::<Result<_, _>>()?)
    }

    /// The model versions recorded in `flight`, oldest first.
    pub fn model_versions(&self, flight: FlightId) -> Result<Vec<ModelVersion>, JournalError> {
        let conn = self.conn();
        let mut statement = conn.prepare(
            "SELECT edge, version, cause, at_ms FROM model_versions
             WHERE flight = ?1 ORDER BY id",
        )?;
        let versions = statement.query_map([flight.0], |row| {
            Ok(ModelVersion {
                edge: row.get(0)?,
                version: row.get(1)?,
                cause: row.get(2)?,
                at_ms: row.get(3)?,
            })
        })?;
        Ok(versions.collect::<Result<_, _>>()?)
    }

    /// Calls `each` on every trained frame of `flight` whose click was not
    /// undone (frames with no click in the journal included), oldest
    /// first, one frame in memory at a time. Reads on a connection of its
    /// own, so writers go on meanwhile.
    pub fn kept_frames<E: From<JournalError>>(
        &self,
        flight: FlightId,
        mut each: impl FnMut(StoredFrame) -> Result<(), E>,
    ) -> Result<(), E> {
        let open_error = |source| JournalError::Open {
            path: self.path.clone(),
            source,
        };
        let conn =
            Connection::open_with_flags(&self.path, OpenFlags::SQLITE_OPEN_READ_ONLY).map_err(open_error)?;
        conn.busy_timeout(BUSY_TIMEOUT).map_err(open_error)?;
        let mut statement = conn
            .prepare(
                "SELECT t.id, t.click, t.edge, t.edge_click, t.frame_id, t.kind,
                        t.box_x, t.box_y, t.box_w, t.box_h, t.width, t.height, t.jpeg
                 FROM trained_frames t LEFT JOIN clicks c ON c.id = t.click
                 WHERE t.flight = ?1 AND coalesce(c.undone, 0) = 0
                 ORDER BY t.id",
            )
            .map_err(JournalError::from)?;
        let mut rows = statement.query([flight.0]).map_err(JournalError::from)?;
        while let Some(row) = rows.next().map_err(JournalError::from)? {
            each(stored_frame(row).map_err(JournalError::from)?)?;
        }
        Ok(())
    }
}

fn find_click(
    conn: &Connection,
    flight: FlightId,
    edge: &str,
    kind: ClickKind,
    edge_click: u64,
) -> Result<Option<ClickId>, JournalError> {
    let id = conn
        .query_row(
            "SELECT id FROM clicks WHERE flight = ?1 AND edge = ?2 AND kind = ?3 AND edge_click = ?4
             ORDER BY id DESC LIMIT 1",
            params![flight.0, edge, kind, edge_click],
            |row| row.get(0),
        )
        .optional()?;
    Ok(id.map(ClickId))
}

/// The box in columns `first..first + 4`, when its x is set.
fn optional_box(row: &Row<'_>, first: usize) -> rusqlite::Result<Option<BBox>> {
    let Some(x) = row.get::<_, Option<f64>>(first)? else {
        return Ok(None);
    };
    Ok(Some(BBox {
        x,
        y: row.get(first + 1)?,
        w: row.get(first + 2)?,
        h: row.get(first + 3)?,
    }))
}

fn stored_frame(row: &Row<'_>) -> rusqlite::Result<StoredFrame> {
    Ok(StoredFrame {
        id: row.get(0)?,
        click: row.get::<_, Option<i64>>(1)?.map(ClickId),
        frame: TrainedFrame {
            edge: row.get(2)?,
            edge_click: row.get(3)?,
            frame_id: row.get(4)?,
            kind: row.get(5)?,
            bbox: BBox {
                x: row.get(6)?,
                y: row.get(7)?,
                w: row.get(8)?,
                h: row.get(9)?,
            },
            width: row.get(10)?,
            height: row.get(11)?,
            jpeg: row.get(12)?,
        },
    })
}

#[cfg(test)]
mod tests;
