//! The reservoir of past training events that the online batch replays
//! (beyond the paper).
//!
//! The paper's batch is four views of one frame, and consecutive frames are
//! near-duplicates: a stretch of rounds on a large, close target fits the
//! network to that stretch and wears off what earlier rounds taught (small,
//! distant views, other backgrounds). With replay, the two augmented
//! duplicates of the batch are replaced by augmented past events drawn from a
//! reservoir that is a uniform sample of every event so far, at the same
//! cost per round ([`ReplayMode::Duplicates`]). With
//! [`ReplayMode::Batch`] the whole batch, the paper's four views, is built
//! from one event drawn from the reservoir after the new one is offered:
//! the rounds then see the past in a shuffled order rather than in time
//! order, as an offline training would, still one round per event.

use super::augment::Sample;
use rand::Rng;

/// Which views of the online batch come from the reservoir.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ReplayMode {
    /// The two augmented duplicates; the raw frame and its shrunk copy are
    /// the new event's.
    #[default]
    Duplicates,
    /// All four: the paper's batch of one event drawn from the reservoir,
    /// the new event offered first.
    Batch,
}

/// A fixed-size uniform sample of the training events seen so far
/// (reservoir sampling, Vitter's algorithm R).
#[derive(Clone, Debug)]
pub struct Reservoir {
    capacity: usize,
    seen: u64,
    events: Vec<Sample>,
}

impl Reservoir {
    /// An empty reservoir holding at most `capacity` events.
    pub fn new(capacity: usize) -> Self {
        Self {
            capacity,
            seen: 0,
            events: Vec::with_capacity(capacity),
        }
    }

    /// Events held now.
    pub fn len(&self) -> usize {
        self.events.len()
    }

    /// True before the first event.
    pub fn is_empty(&self) -> bool {
        self.events.is_empty()
    }

    /// Offers `event`: kept with probability `capacity / seen`, replacing a
    /// random held one once full, so every event seen is equally likely to
    /// be held.
    pub fn offer(&mut self, event: impl FnOnce() -> Sample, rng: &mut impl Rng) {
        self.seen += 1;
        if self.events.len() < self.capacity {
            self.events.push(event());
        } else if self.capacity > 0 {
            let slot = rng.random_range(0..self.seen);
            if let Some(held) = self.events.get_mut(slot as usize) {
                *held = event();
            }
        }
    }

    /// A held event drawn uniformly, if any.
    pub fn draw(&self, rng: &mut impl Rng) -> Option<&Sample> {
        if self.events.is_empty() {
            None
        } else {
            Some(&self.events[rng.random_range(0..self.events.len())])
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::BBox;
    use image::RgbImage;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn event(k: u32) -> Sample {
        Sample {
            image: RgbImage::new(1, 1),
            boxes: vec![BBox::new(k as f64, 0.0, 1.0, 1.0)],
        }
    }

    #[test]
    fn keeps_everything_until_full_then_a_uniform_sample() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut r = Reservoir::new(10);
        assert!(r.draw(&mut rng).is_none());
        for k in 0..10 {
            r.offer(|| event(k), &mut rng);
        }
        assert_eq!(r.len(), 10);
        // Over many streams of 100 events, each event is held with
        // probability 10 / 100: early and late ones alike.
        let mut held = [0u32; 100];
        for seed in 0..2000 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let mut r = Reservoir::new(10);
            for k in 0..100 {
                r.offer(|| event(k), &mut rng);
            }
            assert_eq!(r.len(), 10);
            for e in &r.events {
                held[e.boxes[0].x as usize] += 1;
            }
        }
        let (early, late) = (held[..20].iter().sum::<u32>(), held[80..].iter().sum::<u32>());
        // Expected 20 * 2000 * 0.1 = 4000 each; binomial sd ~ 60.
        for count in [early, late] {
            assert!((3700..4300).contains(&count), "{early} early vs {late} late");
        }
    }

    #[test]
    fn a_zero_capacity_holds_nothing() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut r = Reservoir::new(0);
        r.offer(|| event(1), &mut rng);
        assert!(r.is_empty() && r.draw(&mut rng).is_none());
    }
}
