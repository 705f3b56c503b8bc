//! Hard negatives (beyond the paper): the regions a user's negative click
//! said hold no target, kept so that later rounds go on training them as
//! background. One negative round alone is soon outweighed by the positive
//! rounds that follow it; with a few kept regions, every later round adds
//! one of them to its batch.

use super::augment::Sample;
use rand::Rng;
use std::collections::VecDeque;
use std::sync::Arc;

/// A region the user said holds no target, on its frame.
#[derive(Clone, Debug)]
pub struct HardNegative {
    /// The frame at the detector's input size; its first box is the region,
    /// any later ones the frame's known objects (input pixels).
    pub sample: Sample,
    /// The user click that made it.
    pub click: u64,
}

/// The newest hard negatives, at most a fixed number: a new one pushes out
/// the oldest.
#[derive(Clone, Debug)]
pub struct HardNegatives {
    capacity: usize,
    kept: VecDeque<Arc<HardNegative>>,
}

impl HardNegatives {
    /// An empty set keeping at most `capacity` (0: none, the paper's rounds).
    pub fn new(capacity: usize) -> Self {
        Self {
            capacity,
            kept: VecDeque::with_capacity(capacity),
        }
    }

    /// How many are kept.
    pub fn len(&self) -> usize {
        self.kept.len()
    }

    /// True when none is kept.
    pub fn is_empty(&self) -> bool {
        self.kept.is_empty()
    }

    /// Keeps `negative` (the oldest leaves when full; nothing is kept with
    /// capacity 0).
    pub fn keep(&mut self, negative: HardNegative) {
        if self.capacity == 0 {
            return;
        }
        if self.kept.len() == self.capacity {
            self.kept.pop_front();
        }
        self.kept.push_back(Arc::new(negative));
    }

    /// One of them, drawn uniformly (shared, not copied); `rng` is not
    /// touched when none is kept, so a trainer without negative clicks
    /// draws what it always did.
    pub fn draw(&self, rng: &mut impl Rng) -> Option<Arc<HardNegative>> {
        if self.kept.is_empty() {
            return None;
        }
        self.kept.get(rng.random_range(0..self.kept.len())).cloned()
    }

    /// Forgets those made by click `click` and later ones (an undo).
    pub fn forget(&mut self, click: u64) {
        self.kept.retain(|n| n.click < click);
    }

    /// The clicks of those kept, oldest first.
    pub fn clicks(&self) -> impl Iterator<Item = u64> + '_ {
        self.kept.iter().map(|n| n.click)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::RgbImage;
    use rand::SeedableRng;

    fn negative(click: u64) -> HardNegative {
        HardNegative {
            sample: Sample {
                image: RgbImage::new(4, 4),
                boxes: Vec::new(),
            },
            click,
        }
    }

    #[test]
    fn the_newest_are_kept_and_an_undo_forgets_its_click_on() {
        let mut set = HardNegatives::new(3);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        assert!(set.draw(&mut rng).is_none());
        for click in [2, 4, 5, 7] {
            set.keep(negative(click));
        }
        assert_eq!(set.clicks().collect::<Vec<_>>(), [4, 5, 7]);
        let drawn: std::collections::BTreeSet<u64> =
            (0..50).map(|_| set.draw(&mut rng).unwrap().click).collect();
        assert_eq!(
            drawn.into_iter().collect::<Vec<_>>(),
            [4, 5, 7],
            "each can be drawn"
        );
        set.forget(5);
        assert_eq!(set.clicks().collect::<Vec<_>>(), [4]);

        let mut none = HardNegatives::new(0);
        none.keep(negative(1));
        assert!(none.is_empty());
    }
}
