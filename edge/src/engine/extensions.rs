//! Two behaviours beyond the paper's Figure 4, both asking the detector under
//! training about the frame (so they cost an inference, a fraction of a
//! round): re-acquiring a target the tracker lost, and skipping the rounds
//! of tracked frames on which the detector already finds the target (the
//! paper's future work on frame selection, judged by what the model gets
//! wrong rather than by how the frame looks).

use crate::detect::ScoredBox;
use crate::geometry::BBox;

/// When the tracker fails, the detector's best box near the last tracked
/// one, if it is confident enough, restarts the tracker without a click.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reacquire {
    /// The lowest detection score trusted.
    pub min_score: f64,
    /// How far from the last box's centre a detection's centre may be, in
    /// multiples of the last box's larger side.
    pub reach: f64,
    /// How much larger or smaller than the last box a detection may be
    /// (ratio of the square roots of the areas).
    pub max_scale: f64,
}

impl Default for Reacquire {
    fn default() -> Self {
        Self {
            min_score: 0.5,
            reach: 1.5,
            max_scale: 2.0,
        }
    }
}

impl Reacquire {
    /// The best of `detections` (sorted best first, as the detector returns
    /// them) that may be the target last seen at `last`.
    pub fn pick(&self, detections: &[ScoredBox], last: BBox) -> Option<BBox> {
        let (cx, cy) = last.center();
        let reach = self.reach * last.w.max(last.h);
        let size = (last.w * last.h).sqrt();
        detections
            .iter()
            .take_while(|d| d.score >= self.min_score)
            .map(|d| d.bbox)
            .find(|b| {
                let (x, y) = b.center();
                let scale = (b.w * b.h).sqrt() / size;
                (x - cx).hypot(y - cy) <= reach && (1.0 / self.max_scale..=self.max_scale).contains(&scale)
            })
    }
}

/// A tracked frame whose target the detector already finds (a confident
/// box overlapping it well) trains nothing new: its round is skipped.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SkipKnown {
    /// The lowest detection score that counts as found.
    pub min_score: f64,
    /// The lowest IoU with the target that counts as found.
    pub min_iou: f64,
}

impl Default for SkipKnown {
    fn default() -> Self {
        Self {
            min_score: 0.5,
            min_iou: 0.7,
        }
    }
}

impl SkipKnown {
    /// True when `detections` already hold `target`.
    pub fn known(&self, detections: &[ScoredBox], target: BBox) -> bool {
        detections
            .iter()
            .take_while(|d| d.score >= self.min_score)
            .any(|d| d.bbox.iou(&target) >= self.min_iou)
    }
}

/// On a tracked frame, the segmenter's box at the tracked box's centre
/// trains only when it agrees with the tracked box: the tracked box is the
/// one the user watches and would stop, the re-segmented box is not, and on
/// real footage it is often a part of the target or a neighbour.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LabelCheck {
    /// The lowest IoU of the segmenter's box with the tracked box that
    /// counts as agreeing.
    pub min_iou: f64,
    /// What trains when they disagree.
    pub otherwise: Disagreement,
}

/// What a tracked frame trains on when its segmenter box disagrees with
/// the tracked box ([`LabelCheck`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Disagreement {
    /// The tracked box.
    Tracked,
    /// Nothing: the round is skipped.
    Skip,
}

impl LabelCheck {
    /// A check at IoU 0.5 (the scripted user's own bar for the tracker).
    pub fn new(otherwise: Disagreement) -> Self {
        Self {
            min_iou: 0.5,
            otherwise,
        }
    }

    /// The box the frame trains on, given the segmenter's `label` and the
    /// `tracked` box; `None` to skip its round.
    pub fn label(&self, label: BBox, tracked: BBox) -> Option<BBox> {
        if label.iou(&tracked) >= self.min_iou {
            return Some(label);
        }
        match self.otherwise {
            Disagreement::Tracked => Some(tracked),
            Disagreement::Skip => None,
        }
    }
}

/// The behaviours switched on for an engine; none by default (the paper's
/// engine).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Extensions {
    /// Re-acquire a lost target from the detector.
    pub reacquire: Option<Reacquire>,
    /// Skip rounds on tracked frames the detector already gets right.
    pub skip_known: Option<SkipKnown>,
    /// Start the tracker from a click's tight box ([`ClickBoxes::track`])
    /// instead of the box that trains (the paper's).
    ///
    /// [`ClickBoxes::track`]: super::ClickBoxes::track
    pub tight_start: bool,
    /// Check tracked frames' labels against the tracked box.
    pub label_check: Option<LabelCheck>,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scored(score: f64, x: f64, y: f64, side: f64) -> ScoredBox {
        ScoredBox {
            score,
            bbox: BBox::new(x, y, side, side),
        }
    }

    #[test]
    fn reacquire_takes_the_best_confident_box_near_the_last_one() {
        let last = BBox::new(100.0, 100.0, 20.0, 20.0);
        let r = Reacquire::default();
        let far = scored(0.9, 300.0, 300.0, 20.0);
        let huge = scored(0.8, 90.0, 90.0, 60.0);
        let near = scored(0.7, 115.0, 105.0, 24.0);
        let faint = scored(0.3, 100.0, 100.0, 20.0);
        assert_eq!(r.pick(&[far, huge, near, faint], last), Some(near.bbox));
        assert_eq!(r.pick(&[far, huge, faint], last), None);
        // Reach is 1.5 sides of the last box: 30 px here.
        assert_eq!(r.pick(&[scored(0.9, 131.0, 100.0, 20.0)], last), None);
        assert!(r.pick(&[scored(0.9, 129.0, 100.0, 20.0)], last).is_some());
    }

    #[test]
    fn a_label_that_disagrees_with_the_tracked_box_is_replaced_or_skipped() {
        let tracked = BBox::new(100.0, 100.0, 40.0, 80.0);
        let close = BBox::new(104.0, 100.0, 40.0, 76.0);
        let part = BBox::new(110.0, 110.0, 16.0, 16.0);
        let replace = LabelCheck::new(Disagreement::Tracked);
        let skip = LabelCheck::new(Disagreement::Skip);
        assert_eq!(replace.label(close, tracked), Some(close));
        assert_eq!(skip.label(close, tracked), Some(close));
        assert_eq!(replace.label(part, tracked), Some(tracked));
        assert_eq!(skip.label(part, tracked), None);
    }

    #[test]
    fn skip_known_needs_a_confident_overlapping_box() {
        let target = BBox::new(50.0, 50.0, 20.0, 20.0);
        let s = SkipKnown::default();
        assert!(s.known(&[scored(0.9, 51.0, 50.0, 20.0)], target));
        assert!(!s.known(&[scored(0.4, 50.0, 50.0, 20.0)], target));
        assert!(!s.known(&[scored(0.9, 58.0, 50.0, 20.0)], target), "IoU 0.43");
        assert!(!s.known(&[], target));
    }
}
