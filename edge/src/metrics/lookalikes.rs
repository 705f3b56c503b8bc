//! How much of a detector's error is confusion with the target's look-alikes
//! (cars of its colour, people dressed like it: the rendered scenarios mark
//! them in `lookalikes.txt`). A detector that learns the target's colour but
//! not its details scores the look-alikes as high as the target; one that
//! cannot tell them apart at all suppresses both.
//!
//! A detection is *on a look-alike* when it does not match its frame's target
//! (VOC overlap `<=` [`IOU_THRESHOLD`]) but overlaps one of the frame's
//! look-alikes by more than that.

use super::ap::{ranked_matches, voc07_ap, voc_overlap, IOU_THRESHOLD};
use super::Detection;
use crate::geometry::BBox;
use serde::Serialize;

/// The look-alikes' share of a detector's error; serialises into the `ap`
/// command's JSON.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct LookalikeConfusion {
    /// VOC2007 AP with the detections on look-alikes left out (neither true
    /// nor false positives, as VOC treats its "difficult" objects): the AP
    /// the detector would have if it never fired on a look-alike.
    pub ap_without_lookalikes: f64,
    /// Detections on look-alikes, at any score.
    pub on_lookalikes: usize,
    /// Of the `positives` highest-scored detections (as many as a perfect
    /// detector needs): the true positives...
    pub top_true: usize,
    /// ...those on look-alikes...
    pub top_lookalikes: usize,
    /// ...and the other false positives.
    pub top_other: usize,
}

/// The look-alike confusion of `detections` against `groundtruth` and the
/// look-alike boxes of each frame (`lookalikes[i]` for frame `i`; frames past
/// its end have none).
pub fn lookalike_confusion(
    groundtruth: &[Option<BBox>],
    lookalikes: &[Vec<BBox>],
    detections: &[Detection],
) -> LookalikeConfusion {
    let on_lookalike = |d: &Detection| {
        let truth = groundtruth.get(d.index).copied().flatten();
        let on_target = truth.is_some_and(|t| voc_overlap(&d.bbox, &t) > IOU_THRESHOLD);
        !on_target
            && lookalikes
                .get(d.index)
                .is_some_and(|boxes| boxes.iter().any(|b| voc_overlap(&d.bbox, b) > IOU_THRESHOLD))
    };
    let on: Vec<bool> = detections.iter().map(on_lookalike).collect();
    // Leaving them out changes no other detection's match: they match nothing.
    let kept: Vec<Detection> = detections
        .iter()
        .zip(&on)
        .filter(|(_, &on)| !on)
        .map(|(d, _)| *d)
        .collect();
    let positives = groundtruth.iter().flatten().count();
    let (mut top_true, mut top_lookalikes, mut top_other) = (0, 0, 0);
    for (k, hit) in ranked_matches(groundtruth, detections)
        .into_iter()
        .take(positives)
    {
        if hit {
            top_true += 1;
        } else if on[k] {
            top_lookalikes += 1;
        } else {
            top_other += 1;
        }
    }
    LookalikeConfusion {
        ap_without_lookalikes: voc07_ap(groundtruth, &kept).ap,
        on_lookalikes: detections.len() - kept.len(),
        top_true,
        top_lookalikes,
        top_other,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn det(index: usize, score: f64, x: f64) -> Detection {
        Detection {
            index,
            score,
            bbox: BBox::new(x, 0.0, 10.0, 10.0),
        }
    }

    #[test]
    fn look_alikes_above_the_target_cost_ap_and_are_counted() {
        // Two frames, the target at x = 0, a look-alike at x = 50 in frame 0.
        let truth = [Some(BBox::new(0.0, 0.0, 10.0, 10.0)); 2];
        let lookalikes = [vec![BBox::new(50.0, 0.0, 10.0, 10.0)], vec![]];
        // Ranked: look-alike (0.9), target 0 (0.8), stray (0.7), target 1 (0.6).
        let detections = [
            det(0, 0.9, 50.0),
            det(0, 0.8, 0.0),
            det(1, 0.7, 200.0),
            det(1, 0.6, 1.0),
        ];
        let ap = voc07_ap(&truth, &detections).ap;
        let c = lookalike_confusion(&truth, &lookalikes, &detections);
        assert!(ap < 1.0);
        assert!(c.ap_without_lookalikes > ap, "{c:?} against AP {ap}");
        assert_eq!(c.on_lookalikes, 1);
        assert_eq!((c.top_true, c.top_lookalikes, c.top_other), (1, 1, 0));
        // The look-alike file covers frame 0 only: the stray in frame 1 is not one.
        let c = lookalike_confusion(&truth, &lookalikes[..1], &detections);
        assert_eq!(c.on_lookalikes, 1);
    }

    #[test]
    fn a_detection_on_the_target_is_never_on_a_look_alike() {
        // A look-alike right next to the target: the detection matches both.
        let truth = [Some(BBox::new(0.0, 0.0, 10.0, 10.0))];
        let lookalikes = [vec![BBox::new(1.0, 0.0, 10.0, 10.0)]];
        let detections = [det(0, 0.9, 0.5)];
        let c = lookalike_confusion(&truth, &lookalikes, &detections);
        assert_eq!(c.on_lookalikes, 0);
        assert_eq!((c.top_true, c.top_lookalikes, c.top_other), (1, 0, 0));
        assert_eq!(c.ap_without_lookalikes, 1.0);
    }
}
