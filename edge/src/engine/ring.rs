//! The last few seconds of frames, by id, so that a click lands on the
//! frame the operator saw even though newer frames have come since.

use crate::detect::ScoredBox;
use crate::source::Frame;
use std::collections::VecDeque;
use std::sync::Arc;

/// A frame as the engine keeps it: with the detector's boxes on it.
#[derive(Clone, Debug)]
pub struct Seen {
    /// The frame.
    pub frame: Frame,
    /// The detector's boxes on it, best first.
    pub detections: Arc<Vec<ScoredBox>>,
}

/// Why a frame id is not in the ring.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum RingMiss {
    /// The frame has left the ring (or was dropped before the engine).
    #[error("frame {id} is no longer kept (the oldest kept is {oldest:?})")]
    Gone {
        /// The id asked for.
        id: u64,
        /// The oldest id kept, if any.
        oldest: Option<u64>,
    },
    /// The frame has not been seen yet.
    #[error("frame {id} has not been captured yet (the newest is {newest:?})")]
    Future {
        /// The id asked for.
        id: u64,
        /// The newest id kept, if any.
        newest: Option<u64>,
    },
}

/// A bounded ring of frames in id order; the oldest leave first.
#[derive(Debug)]
pub struct FrameRing {
    frames: VecDeque<Seen>,
    capacity: usize,
}

impl FrameRing {
    /// An empty ring keeping at most `capacity` frames (at least one).
    pub fn new(capacity: usize) -> Self {
        let capacity = capacity.max(1);
        Self {
            frames: VecDeque::with_capacity(capacity),
            capacity,
        }
    }

    /// Adds `seen`, whose id must be above every kept one, and returns the
    /// frame that left to make room, if one did.
    pub fn push(&mut self, seen: Seen) -> Option<Seen> {
        debug_assert!(self.newest().is_none_or(|n| n < seen.frame.id));
        let left = (self.frames.len() == self.capacity)
            .then(|| self.frames.pop_front())
            .flatten();
        self.frames.push_back(seen);
        left
    }

    /// The oldest id kept.
    pub fn oldest(&self) -> Option<u64> {
        self.frames.front().map(|s| s.frame.id)
    }

    /// The newest id kept.
    pub fn newest(&self) -> Option<u64> {
        self.newest_seen().map(|s| s.frame.id)
    }

    /// The newest frame kept.
    pub fn newest_seen(&self) -> Option<&Seen> {
        self.frames.back()
    }

    /// The position of frame `id`. Ids may have gaps (frames dropped before
    /// the engine): a missing id inside the kept span is `Gone`.
    fn position(&self, id: u64) -> Result<usize, RingMiss> {
        if self.newest().is_none_or(|n| id > n) {
            return Err(RingMiss::Future {
                id,
                newest: self.newest(),
            });
        }
        self.frames
            .binary_search_by_key(&id, |s| s.frame.id)
            .map_err(|_| RingMiss::Gone {
                id,
                oldest: self.oldest(),
            })
    }

    /// Frame `id`.
    pub fn get(&self, id: u64) -> Result<&Seen, RingMiss> {
        self.position(id).map(|i| &self.frames[i])
    }

    /// The frames after `id`, oldest first (`id` must be kept).
    pub fn after(&self, id: u64) -> Result<impl Iterator<Item = &Seen>, RingMiss> {
        Ok(self.frames.range(self.position(id)? + 1..))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::RgbImage;
    use std::time::SystemTime;

    fn seen(id: u64) -> Seen {
        Seen {
            frame: Frame {
                id,
                timestamp: SystemTime::now(),
                image: Arc::new(RgbImage::new(2, 2)),
            },
            detections: Arc::default(),
        }
    }

    #[test]
    fn the_ring_keeps_the_newest_frames_by_id() {
        let mut ring = FrameRing::new(3);
        for id in [0, 1, 2] {
            assert!(ring.push(seen(id)).is_none());
        }
        // Frame 3 is dropped before the engine: a gap.
        assert_eq!(ring.push(seen(4)).map(|s| s.frame.id), Some(0));
        assert_eq!((ring.oldest(), ring.newest()), (Some(1), Some(4)));
        assert_eq!(ring.get(2).unwrap().frame.id, 2);
        assert_eq!(
            ring.get(0).unwrap_err(),
            RingMiss::Gone {
                id: 0,
                oldest: Some(1)
            }
        );
        assert_eq!(
            ring.get(3).unwrap_err(),
            RingMiss::Gone {
                id: 3,
                oldest: Some(1)
            }
        );
        assert_eq!(
            ring.get(5).unwrap_err(),
            RingMiss::Future {
                id: 5,
                newest: Some(4)
            }
        );
        let after: Vec<u64> = ring.after(1).unwrap().map(|s| s.frame.id).collect();
        assert_eq!(after, [2, 4]);
        assert_eq!(ring.after(4).unwrap().count(), 0);
    }
}
