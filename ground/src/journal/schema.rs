//! The journal's tables and how an older file is brought up to date.
//!
//! The schema's version is SQLite's `user_version`: 0 for a new file, then
//! the number of [`MIGRATIONS`] applied. Each migration runs in one
//! transaction with the version bump, so a crash leaves a file at one
//! version or the next, never in between.

use rusqlite::Connection;

/// Each step from version `i` to `i + 1`. Append, never edit: a file written
/// by an older build replays only the steps it lacks.
pub(super) const MIGRATIONS: &[&str] = &[
    // 1: the first schema. Times are milliseconds since the Unix epoch,
    // boxes x, y, w, h in the frame's pixels (origin top-left).
    "
    CREATE TABLE flights (
        id INTEGER PRIMARY KEY,
        started_at_ms INTEGER NOT NULL
    );
    CREATE TABLE edges (
        ground_id TEXT PRIMARY KEY,
        url TEXT NOT NULL,
        name TEXT NOT NULL DEFAULT '',
        edge_id TEXT NOT NULL DEFAULT ''
    );
    CREATE TABLE clicks (
        id INTEGER PRIMARY KEY,
        flight INTEGER NOT NULL REFERENCES flights(id),
        edge TEXT NOT NULL,
        frame_id INTEGER NOT NULL,
        x REAL NOT NULL,
        y REAL NOT NULL,
        kind TEXT NOT NULL CHECK (kind IN ('click', 'negative')),
        box_x REAL, box_y REAL, box_w REAL, box_h REAL,
        edge_click INTEGER,
        undone INTEGER NOT NULL DEFAULT 0,
        recorded_at_ms INTEGER NOT NULL,
        acknowledged_at_ms INTEGER
    );
    CREATE INDEX clicks_by_edge_number ON clicks (flight, edge, kind, edge_click);
    CREATE TABLE trained_frames (
        id INTEGER PRIMARY KEY,
        flight INTEGER NOT NULL REFERENCES flights(id),
        edge TEXT NOT NULL,
        click INTEGER REFERENCES clicks(id),
        edge_click INTEGER,
        frame_id INTEGER NOT NULL,
        kind TEXT NOT NULL CHECK (kind IN ('click', 'track', 'negative')),
        box_x REAL NOT NULL, box_y REAL NOT NULL, box_w REAL NOT NULL, box_h REAL NOT NULL,
        width INTEGER NOT NULL,
        height INTEGER NOT NULL,
        jpeg BLOB NOT NULL,
        recorded_at_ms INTEGER NOT NULL
    );
    CREATE INDEX trained_frames_by_flight ON trained_frames (flight, id);
    CREATE TABLE rounds (
        id INTEGER PRIMARY KEY,
        flight INTEGER NOT NULL REFERENCES flights(id),
        edge TEXT NOT NULL,
        round INTEGER NOT NULL,
        loss REAL,
        model_version INTEGER NOT NULL,
        ap REAL,
        at_ms INTEGER NOT NULL
    );
    CREATE TABLE model_versions (
        id INTEGER PRIMARY KEY,
        flight INTEGER NOT NULL REFERENCES flights(id),
        edge TEXT NOT NULL,
        version INTEGER NOT NULL,
        cause TEXT NOT NULL,
        at_ms INTEGER NOT NULL
    );
    ",
];

/// The version this build writes.
pub(super) fn current() -> u32 {
    MIGRATIONS.len() as u32
}

/// What [`migrate`] found.
pub(super) enum Migrated {
    /// At the current version (now or already).
    Current,
    /// Written by a newer build, at this version: left untouched.
    Newer(u32),
}

/// Brings `conn`'s schema to the [`current`] version.
pub(super) fn migrate(conn: &mut Connection) -> rusqlite::Result<Migrated> {
    let found: u32 = conn.pragma_query_value(None, "user_version", |row| row.get(0))?;
    if found > current() {
        return Ok(Migrated::Newer(found));
    }
    for (version, step) in MIGRATIONS.iter().enumerate().skip(found as usize) {
        let tx = conn.transaction()?;
        tx.execute_batch(step)?;
        tx.pragma_update(None, "user_version", version as u32 + 1)?;
        tx.commit()?;
    }
    Ok(Migrated::Current)
}
