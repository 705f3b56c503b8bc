//! A run's timeline, one row per training frame, its mean over runs, the
//! paper's training curve read from it, and `rounds.csv`.
//!
//! Row 0 is the state before the first frame (`P_0`); each later row is a
//! train frame: whether the user annotated it (`u`), whether a round
//! ran on it (`trained`), the rounds run so far, and `P` after it where it
//! was evaluated. The paper's index `i` is the round: its curve has one
//! entry per trained row, so frames that train nothing (the target away)
//! leave it unchanged, as the flat stretches of its plots.

use super::TootError;
use crate::metrics::TrainingCurve;
use std::fmt::Write as _;
use std::path::Path;

/// The header of `rounds.csv`.
pub const ROUNDS_HEADER: &str = "run,round,frame,u,trained,p";

/// One row of a run's timeline (see the [module docs](self)).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Row {
    /// Rounds trained up to and including this frame.
    pub round: usize,
    /// Train frame: its 1-based index in its folder; 0 for the row before
    /// any frame.
    pub frame: usize,
    /// The user annotated this frame.
    pub u: bool,
    /// A round ran on this frame.
    pub trained: bool,
    /// The detector's AP on the test phase after this frame, where evaluated.
    pub p: Option<f64>,
}

/// One run's rows, row 0 first.
pub type Timeline = Vec<Row>;

/// The paper's curve over rounds: `u_i` of each trained row and the
/// evaluated `P` of each round (`P_0` from row 0, `P_n` from the last
/// evaluated row of the last round).
pub fn curve(rows: &[Row]) -> Result<TrainingCurve, TootError> {
    let clicks: Vec<bool> = rows.iter().filter(|r| r.trained).map(|r| r.u).collect();
    let mut performance = vec![None; clicks.len() + 1];
    for row in rows {
        if let Some(p) = row.p {
            performance[row.round] = Some(p);
        }
    }
    Ok(TrainingCurve::new(&clicks, &performance)?)
}

/// The runs' mean run, frame by frame, as the paper averages its figures
/// over runs. Its clicks and rounds so far are, on every frame, the runs'
/// means rounded (clicks first, since a click always trains, so its rounds
/// may run one ahead of their rounded mean), and its `P` is the mean `P`
/// where every run has one. Runs that annotated and trained on the same
/// frames (the paper's strategies do: the scripted user, the segmenter and
/// the tracker do not depend on the detector, only `P` does) average into
/// exactly their shared schedule; strategies that consult the detector
/// (re-acquisition, frame selection) average into a run of typical clicks
/// and rounds. The runs must cover the same frames and have `P` on the same
/// frames (the evaluation grid is over frames for that reason).
pub fn mean(runs: &[Timeline]) -> Result<Timeline, TootError> {
    let first = runs
        .first()
        .ok_or_else(|| TootError::Invalid("no runs to average".into()))?;
    let aligned = |run: &Timeline| {
        run.len() == first.len()
            && run
                .iter()
                .zip(first)
                .all(|(a, b)| (a.frame, a.p.is_some()) == (b.frame, b.p.is_some()))
    };
    if let Some(k) = runs.iter().position(|run| !aligned(run)) {
        return Err(TootError::RunsDiffer { run: k + 1 });
    }
    let n = runs.len() as f64;
    let mut clicked = vec![0usize; runs.len()];
    let (mut round, mut clicks) = (0, 0);
    Ok((0..first.len())
        .map(|t| {
            for (so_far, run) in clicked.iter_mut().zip(runs) {
                *so_far += usize::from(run[t].u);
            }
            let rounded_mean = |total: usize| (total as f64 / n).round() as usize;
            let u = rounded_mean(clicked.iter().sum()) > clicks;
            let trained = u || rounded_mean(runs.iter().map(|run| run[t].round).sum()) > round;
            clicks += usize::from(u);
            round += usize::from(trained);
            let p: Option<Vec<f64>> = runs.iter().map(|run| run[t].p).collect();
            Row {
                round,
                frame: first[t].frame,
                u,
                trained,
                p: p.map(|p| p.iter().sum::<f64>() / n),
            }
        })
        .collect())
}

/// Writes `rounds.csv` (columns [`ROUNDS_HEADER`], `run` 1-based, `u` and
/// `trained` as 0/1, `p` empty where not evaluated) for `runs` to `path`.
pub fn write_csv(path: &Path, runs: &[Timeline]) -> Result<(), TootError> {
    let mut text = String::from(ROUNDS_HEADER);
    text.push('\n');
    for (k, run) in runs.iter().enumerate() {
        for row in run {
            let p = row.p.map(|p| format!("{p:.6}")).unwrap_or_default();
            writeln!(
                text,
                "{},{},{},{},{},{p}",
                k + 1,
                row.round,
                row.frame,
                u8::from(row.u),
                u8::from(row.trained)
            )
            .expect("writing to a String");
        }
    }
    std::fs::write(path, text).map_err(|source| TootError::Io {
        path: path.to_path_buf(),
        source,
    })
}
