//! The contract's scripted user, replaying a sequence folder through any
//! [`Tracker`].
//!
//! The first target frame gets a click. On each later frame the tracker
//! updates; a target frame is scored by the IoU of the tracker's box with the
//! ground truth (0 when the tracker fails). After a scored frame with failure
//! or IoU < 0.5, or after a failure on a frame without the target, the next
//! target frame gets a click, which restarts the tracker from the box the
//! click produced. A click frame is not scored. [`Restart::Every`] replaces
//! these clicks with restarts at fixed intervals.

use super::{TrackFailure, Tracker};
use crate::geometry::BBox;
use crate::sequence::{Sequence, SequenceError};
use image::RgbImage;
use serde::Serialize;
use std::time::{Duration, Instant};

/// The IoU below which the scripted user considers the target lost.
pub const LOST_BELOW_IOU: f64 = 0.5;

/// What happened on one frame of a replay.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FrameRecord {
    /// 0-based frame index.
    pub frame: usize,
    /// The user clicked on this frame (the tracker was (re)started).
    pub clicked: bool,
    /// The tracker's answer: on a click frame the box it was started from
    /// (or why it refused it), otherwise its update. `None` while no tracker
    /// runs (waiting for the target to be clickable).
    pub tracker: Option<Result<BBox, TrackFailure>>,
    /// The frame's score, on scored frames only.
    pub iou: Option<f64>,
}

/// A finished replay: the per-frame records and the tracker's own time.
#[derive(Clone, Debug, PartialEq)]
pub struct Replay {
    /// One record per frame of the sequence.
    pub records: Vec<FrameRecord>,
    /// Frames with the target in the ground truth.
    pub target_frames: usize,
    /// Tracker inits and updates.
    pub tracker_calls: usize,
    /// Time spent inside those calls (frame decoding excluded).
    pub tracker_time: Duration,
}

impl Replay {
    /// Number of clicks.
    pub fn clicks(&self) -> usize {
        self.records.iter().filter(|r| r.clicked).count()
    }

    /// The IoUs of the scored frames, in frame order.
    pub fn scores(&self) -> impl Iterator<Item = f64> + '_ {
        self.records.iter().filter_map(|r| r.iou)
    }

    /// Number of scored frames.
    pub fn scored_frames(&self) -> usize {
        self.scores().count()
    }

    /// Mean IoU over the scored frames (`None` when none was scored).
    pub fn mean_iou(&self) -> Option<f64> {
        let n = self.scored_frames();
        (n > 0).then(|| self.scores().sum::<f64>() / n as f64)
    }

    /// Share of scored frames with IoU >= `threshold` (`None` when none was
    /// scored).
    pub fn success(&self, threshold: f64) -> Option<f64> {
        let n = self.scored_frames();
        (n > 0).then(|| self.scores().filter(|&iou| iou >= threshold).count() as f64 / n as f64)
    }

    /// Tracker inits and updates per second of their own time.
    pub fn calls_per_second(&self) -> f64 {
        self.tracker_calls as f64 / self.tracker_time.as_secs_f64().max(1e-9)
    }
}

/// Why a replay stopped.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError<E: std::error::Error + 'static> {
    /// A frame could not be read.
    #[error(transparent)]
    Sequence(#[from] SequenceError),
    /// The click on a frame produced no box.
    #[error("click on frame {}", frame + 1)]
    Click {
        /// 0-based index of the clicked frame.
        frame: usize,
        /// Why the click produced no box.
        #[source]
        source: E,
    },
}

/// When the scripted user restarts the tracker.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Restart {
    /// The contract's user: on the next target frame after a loss (a
    /// failure, or a scored IoU under [`LOST_BELOW_IOU`]).
    WhenLost,
    /// On the first target frame at least this many frames after the last
    /// restart, and never otherwise; a frame the target is in after a
    /// failure scores 0. Every tracker is then scored on the same frames at
    /// the same ages, so their accuracy can be compared without the one
    /// restarted more often getting more fresh boxes (as in OTB's TRE).
    Every(usize),
}

/// Replays `seq` through `tracker` with the contract's scripted user (see
/// [`replay_with`]).
pub fn replay<T: Tracker + ?Sized, E: std::error::Error + 'static>(
    seq: &Sequence,
    tracker: &mut T,
    click_box: impl FnMut(&RgbImage, BBox) -> Result<BBox, E>,
) -> Result<Replay, ReplayError<E>> {
    replay_with(seq, tracker, Restart::WhenLost, click_box)
}

/// Replays `seq` through `tracker`, restarting it as `restart` says.
/// `click_box` turns a click frame and its ground-truth box into the box
/// the tracker starts from (the box itself, or a segmenter's answer to a
/// click at its centre).
pub fn replay_with<T: Tracker + ?Sized, E: std::error::Error + 'static>(
    seq: &Sequence,
    tracker: &mut T,
    restart: Restart,
    mut click_box: impl FnMut(&RgbImage, BBox) -> Result<BBox, E>,
) -> Result<Replay, ReplayError<E>> {
    let mut records = Vec::with_capacity(seq.len());
    let mut tracker_calls = 0;
    let mut tracker_time = Duration::ZERO;
    let mut tracking = false;
    let mut last_click = None;
    for (frame, &truth) in seq.groundtruth().iter().enumerate() {
        let mut record = FrameRecord {
            frame,
            clicked: false,
            tracker: None,
            iou: None,
        };
        let due = match restart {
            Restart::WhenLost => !tracking,
            Restart::Every(n) => last_click.is_none_or(|clicked| frame >= clicked + n),
        };
        match truth {
            Some(truth) if due => {
                let image = seq.frame(frame)?;
                let start =
                    click_box(&image, truth).map_err(|source| ReplayError::Click { frame, source })?;
                let result = timed(&mut tracker_calls, &mut tracker_time, || {
                    tracker.init(&image, start)
                });
                tracking = result.is_ok();
                last_click = Some(frame);
                record.clicked = true;
                record.tracker = Some(result.map(|()| start));
            }
            _ if tracking => {
                let image = seq.frame(frame)?;
                let result = timed(&mut tracker_calls, &mut tracker_time, || tracker.update(&image));
                tracking = result.is_ok();
                if let Some(truth) = truth {
                    let iou = result.as_ref().map_or(0.0, |b| b.iou(&truth));
                    if restart == Restart::WhenLost {
                        tracking &= iou >= LOST_BELOW_IOU;
                    }
                    record.iou = Some(iou);
                }
                record.tracker = Some(result);
            }
            // Only `Restart::Every` waits with the target in view.
            Some(_) if last_click.is_some() => record.iou = Some(0.0),
            _ => {}
        }
        records.push(record);
    }
    let target_frames = seq.groundtruth().iter().filter(|b| b.is_some()).count();
    Ok(Replay {
        records,
        target_frames,
        tracker_calls,
        tracker_time,
    })
}

/// Runs one tracker `call`, counting it and adding its time to `time`.
fn timed<R>(calls: &mut usize, time: &mut Duration, call: impl FnOnce() -> R) -> R {
    let began = Instant::now();
    let result = call();
    *time += began.elapsed();
    *calls += 1;
    result
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sequence::SequenceWriter;
    use std::convert::Infallible;

    /// A tracker that plays back a script of answers, to test the clicker
    /// alone.
    struct Scripted(std::vec::IntoIter<Result<BBox, TrackFailure>>);

    impl Tracker for Scripted {
        fn init(&mut self, _: &RgbImage, _: BBox) -> Result<(), TrackFailure> {
            Ok(())
        }
        fn update(&mut self, _: &RgbImage) -> Result<BBox, TrackFailure> {
            self.0.next().expect("update past the script")
        }
    }

    /// A folder of blank frames with ground truth `gt`, and the temporary
    /// directory that holds it.
    fn blank_sequence(gt: &[Option<BBox>]) -> (tempfile::TempDir, Sequence) {
        let tmp = tempfile::tempdir().unwrap();
        let writer = SequenceWriter::create(tmp.path(), gt.len()).unwrap();
        for i in 0..gt.len() {
            writer.write_frame(i, &RgbImage::new(64, 64)).unwrap();
        }
        writer.finish(gt, None).unwrap();
        let seq = Sequence::open(tmp.path()).unwrap();
        (tmp, seq)
    }

    /// The clicked frames and the scored frames with their IoUs.
    fn clicks_and_scores(run: &Replay) -> (Vec<usize>, Vec<(usize, f64)>) {
        let clicked = run
            .records
            .iter()
            .filter(|r| r.clicked)
            .map(|r| r.frame)
            .collect();
        let scored = run
            .records
            .iter()
            .filter_map(|r| Some((r.frame, r.iou?)))
            .collect();
        (clicked, scored)
    }

    #[test]
    fn restarts_at_fixed_intervals_score_every_frame_after_the_first_click() {
        let truth = BBox::new(10.0, 10.0, 10.0, 10.0);
        let off = BBox::new(40.0, 40.0, 10.0, 10.0);
        // Every 3 frames: 1 click, 2 off (IoU 0, kept on, unlike the
        // contract's user), 3 held, 4 click, 5 absent + failure, 6 lost
        // (scored 0, no click before its time), 7 click, 8 and 9 held.
        let mut gt = vec![Some(truth); 10];
        gt[0] = None;
        gt[5] = None;
        let (_tmp, seq) = blank_sequence(&gt);
        let script = vec![
            Ok(off),
            Ok(truth),
            Err(TrackFailure::NoPoints),
            Ok(truth),
            Ok(truth),
        ];
        let run = replay_with(
            &seq,
            &mut Scripted(script.into_iter()),
            Restart::Every(3),
            |_, b| Ok::<_, Infallible>(b),
        )
        .unwrap();
        let (clicked, scored) = clicks_and_scores(&run);
        assert_eq!(clicked, [1, 4, 7]);
        assert_eq!(scored, [(2, 0.0), (3, 1.0), (6, 0.0), (8, 1.0), (9, 1.0)]);
        assert_eq!(run.mean_iou(), Some(0.6));
        assert_eq!(run.tracker_calls, 3 + 5);
    }

    #[test]
    fn clicks_follow_the_contract() {
        let truth = BBox::new(10.0, 10.0, 10.0, 10.0);
        let off = BBox::new(40.0, 40.0, 10.0, 10.0);
        // Frames: 0 absent, 1 click, 2 held, 3 lost (IoU 0), 4 click,
        // 5 absent + failure, 6 click, 7 failure, 8 click, 9 absent (held), 10 held.
        let gt = [
            None,
            Some(truth),
            Some(truth),
            Some(truth),
            Some(truth),
            None,
            Some(truth),
            Some(truth),
        ]
        .into_iter()
        .chain([Some(truth), None, Some(truth)])
        .collect::<Vec<_>>();
        let (_tmp, seq) = blank_sequence(&gt);
        let script = vec![
            Ok(truth),
            Ok(off),
            Err(TrackFailure::NoPoints),
            Err(TrackFailure::LeftFrame),
        ]
        .into_iter()
        .chain([Ok(truth), Ok(truth)])
        .collect::<Vec<_>>();
        let run = replay(&seq, &mut Scripted(script.into_iter()), |_, b| {
            Ok::<_, Infallible>(b)
        })
        .unwrap();
        let (clicked, scored) = clicks_and_scores(&run);
        assert_eq!(clicked, [1, 4, 6, 8]);
        assert_eq!(scored, [(2, 1.0), (3, 0.0), (7, 0.0), (10, 1.0)]);
        assert_eq!((run.clicks(), run.scored_frames(), run.target_frames), (4, 4, 8));
        assert_eq!(run.mean_iou(), Some(0.5));
        assert_eq!(run.success(0.5), Some(0.5));
        assert_eq!(run.tracker_calls, 4 + 6);
    }

    #[test]
    fn a_failed_click_names_its_frame() {
        let truth = BBox::new(10.0, 10.0, 10.0, 10.0);
        let (_tmp, seq) = blank_sequence(&[None, Some(truth), Some(truth)]);
        let failed = replay(&seq, &mut Scripted(Vec::new().into_iter()), |_, _| {
            Err(std::fmt::Error)
        });
        assert!(
            matches!(failed, Err(ReplayError::Click { frame: 1, .. })),
            "{failed:?}"
        );
    }
}
