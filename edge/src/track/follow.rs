//! Following one target through a sequence from a given box, with no user
//! to restart the tracker: what tracking unlabelled footage can do.

use super::scripted_user::{FrameRecord, Replay};
use super::Tracker;
use crate::geometry::BBox;
use crate::sequence::{Sequence, SequenceError};
use std::time::{Duration, Instant};

/// Starts `tracker` on frame 0 of `seq` from `start` and updates it on every
/// later frame until it fails: the frames after the first failure have no
/// box. Nothing is scored, so `seq` needs no ground truth.
pub fn follow<T: Tracker + ?Sized>(
    seq: &Sequence,
    tracker: &mut T,
    start: BBox,
) -> Result<Replay, SequenceError> {
    let mut records = Vec::with_capacity(seq.len());
    let mut tracker_time = Duration::ZERO;
    let mut tracker_calls = 0;
    let mut tracking = false;
    for frame in 0..seq.len() {
        let mut record = FrameRecord {
            frame,
            clicked: frame == 0,
            tracker: None,
            iou: None,
        };
        if frame == 0 || tracking {
            let image = seq.frame(frame)?;
            let began = Instant::now();
            let result = if frame == 0 {
                tracker.init(&image, start).map(|()| start)
            } else {
                tracker.update(&image)
            };
            tracker_time += began.elapsed();
            tracker_calls += 1;
            tracking = result.is_ok();
            record.tracker = Some(result);
        }
        records.push(record);
    }
    Ok(Replay {
        records,
        target_frames: seq.groundtruth().iter().flatten().count(),
        tracker_calls,
        tracker_time,
    })
}
