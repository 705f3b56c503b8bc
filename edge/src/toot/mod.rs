//! The ToOT benchmark (paper Section V, the contract's `toot`): a strategy's
//! scripted user drives the [engine](crate::engine) through the train phase
//! of a scenario, the detector's AP on the test phase is measured before
//! training and after every K-th train frame, and the paper's figures
//! (`P_0`, `P_max`, clicks to `P_f`, mean ITB) are read from the runs'
//! mean run, averaged frame by frame.
//!
//! - [`user`]: the scripted user, one rule for every strategy;
//! - [`testset`]: the test phase in memory and batched AP;
//! - [`rounds`]: a run's timeline, the mean over runs, `rounds.csv`;
//! - [`labels`]: each round's label against the ground truth, `labels.csv`;
//! - [`run`]: the runs themselves and their summary;
//! - [`compare`]: strategies side by side up to a common `P_f` (Table I);
//! - [`plot`]: the paper's figures of a comparison, as images.

pub mod compare;
pub mod labels;
pub mod plot;
pub mod rounds;
pub mod run;
pub mod testset;
pub mod user;

pub use rounds::{Row, Timeline};
pub use run::{Benchmark, BestRound, EngineTotals, Outcome, StartingWeights, Summary, TrainPhase};
pub use testset::TestSet;

use crate::engine::{EngineError, Extensions, Reacquire, SkipKnown};
use crate::metrics::BenefitError;
use crate::sequence::SequenceError;
use serde::Serialize;
use std::path::PathBuf;

/// The paper's training strategies (Section V-B).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Strategy {
    /// Every target frame trains on its ground-truth box, one interaction
    /// each (the paper's baseline).
    Bbox,
    /// Every target frame trains on the segmenter's box for a click at the
    /// ground-truth centre.
    Click,
    /// Clicks only when the tracker has no target; trains on every frame
    /// the tracker holds.
    Track,
    /// `Track`, and when the tracker fails the detector under training
    /// restarts it without a click where it is confident ([`Reacquire`]).
    #[serde(rename = "track+reacquire")]
    TrackReacquire,
    /// `Track` without the rounds of tracked frames on which the detector
    /// already finds the target ([`SkipKnown`]).
    #[serde(rename = "track+select")]
    TrackSelect,
}

impl Strategy {
    /// Every strategy: the paper's three, then ours.
    pub const ALL: [Strategy; 5] = [
        Strategy::Bbox,
        Strategy::Click,
        Strategy::Track,
        Strategy::TrackReacquire,
        Strategy::TrackSelect,
    ];

    /// The strategies `toot-compare` runs by default: all but
    /// `track+reacquire`, which never restarts the tracker on the built-in
    /// scenarios (their tracks end with the user stopping a drift, not with
    /// a tracker failure), so its figures are `track`'s at one more
    /// benchmark's cost (docs/decisions/reacquire-select.md).
    pub const DEFAULT: [Strategy; 4] = [
        Strategy::Bbox,
        Strategy::Click,
        Strategy::Track,
        Strategy::TrackSelect,
    ];

    /// The command-line name.
    pub fn name(self) -> &'static str {
        match self {
            Strategy::Bbox => "bbox",
            Strategy::Click => "click",
            Strategy::Track => "track",
            Strategy::TrackReacquire => "track+reacquire",
            Strategy::TrackSelect => "track+select",
        }
    }

    /// The strategy named `name` ([`Strategy::name`]).
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.name() == name)
    }

    /// True for the paper's strategies (Section V-B), whose lowest `P_max`
    /// is Table I's `P_f`.
    pub fn in_paper(self) -> bool {
        matches!(self, Strategy::Bbox | Strategy::Click | Strategy::Track)
    }

    /// True when the engine runs a tracker for it.
    pub fn tracks(self) -> bool {
        !matches!(self, Strategy::Bbox | Strategy::Click)
    }

    /// The engine's behaviours beyond the paper for it.
    pub fn extensions(self) -> Extensions {
        Extensions {
            reacquire: (self == Strategy::TrackReacquire).then(Reacquire::default),
            skip_known: (self == Strategy::TrackSelect).then(SkipKnown::default),
            tight_start: false,
            label_check: None,
        }
    }
}

impl std::fmt::Display for Strategy {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Why a benchmark could not run.
#[derive(Debug, thiserror::Error)]
pub enum TootError {
    /// A sequence folder could not be read.
    #[error(transparent)]
    Sequence(#[from] SequenceError),
    /// The engine failed on a train frame.
    #[error("train frame {frame}: {source}")]
    Engine {
        /// The frame's 1-based index in its folder.
        frame: usize,
        /// The engine's error.
        #[source]
        source: EngineError,
    },
    /// The detector could not be built or evaluated.
    #[error("run {run}, round {round}: detector: {source}")]
    Detector {
        /// The run, 1-based (0 for the starting weights' `P_0`).
        run: usize,
        /// Rounds trained when it failed.
        round: usize,
        /// The tensor error.
        #[source]
        source: candle_core::Error,
    },
    /// Runs that should cover the same frames and evaluation grid do not.
    #[error("run {run} covers other frames or evaluated on other frames than run 1, so the runs cannot be averaged")]
    RunsDiffer {
        /// The first run that differs, 1-based.
        run: usize,
    },
    /// The rounds do not form a training curve.
    #[error(transparent)]
    Curve(#[from] BenefitError),
    /// An output file could not be written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A figure could not be drawn.
    #[error("{figure} plot: {message}")]
    Plot {
        /// The figure.
        figure: String,
        /// What the plotting library reported.
        message: String,
    },
    /// The request makes no sense (no runs, no frames, a zero grid).
    #[error("invalid benchmark: {0}")]
    Invalid(String),
}

#[cfg(test)]
mod tests;
