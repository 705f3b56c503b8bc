//! VOC2007 11-point interpolated average precision of single-target
//! detections, computed exactly as the classic `voc_eval` of the PASCAL VOC
//! devkit (py-faster-rcnn's `voc_eval` with `use_07_metric=True`).
//!
//! Box convention: VOC's, not the rest of the project's. VOC boxes are
//! inclusive pixel indices, so a box `x, y, w, h` becomes the corners
//! `(x, y, x + w - 1, y + h - 1)` and every width and height in the overlap is
//! `x1 - x0 + 1`. The `- 1` and the `+ 1` cancel, so for our boxes the
//! overlap equals the continuous [`BBox::iou`] up to rounding; the
//! conversion is kept so that the arithmetic is `voc_eval`'s, operation for
//! operation, and rounds as it does.
//!
//! Matching: detections are taken in descending score order; each is compared
//! with the ground truth of its frame (at most one target per frame). It is a
//! true positive when that overlap is `> 0.5` and the target is not yet taken
//! by a higher-scored detection; otherwise (no target in the frame, overlap
//! `<= 0.5`, or a duplicate) it is a false positive. Equal scores keep their
//! input order; `voc_eval`'s unstable `argsort` does not promise any, so the
//! two agree only without ties.
//!
//! Interpolation: precision `tp / (tp + fp)` and recall `tp / positives` after
//! each detection; for `k = 0..=10` the recall point is computed as `k / 10`
//! (not accumulated by steps of 0.1 as `np.arange` does, so a recall of exactly
//! 0.3 reaches the 0.3 point), its precision is the highest precision at any
//! recall `>=` the point (0 when none reaches it), and AP is the mean of the
//! 11 precisions (summed, then divided by 11, so that a perfect detector
//! scores exactly 1; `voc_eval` adds up `p / 11` and may differ in the last
//! bit). With no positives at all AP is 0, as `voc_eval` yields.

use super::Detection;
use crate::geometry::BBox;
use serde::Serialize;

/// The overlap a detection needs (strictly more) to match its target.
pub const IOU_THRESHOLD: f64 = 0.5;

/// The result of [`voc07_ap`]; serialises to the `ap` command's JSON.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct AveragePrecision {
    /// VOC2007 11-point interpolated AP, in `[0, 1]`.
    pub ap: f64,
    /// Frames with the target (the positives recall is counted against).
    pub positives: usize,
    /// Detections evaluated.
    pub detections: usize,
}

/// VOC2007 AP of `detections` against `groundtruth` (one entry per frame,
/// `None` where the target is absent), as described in the
/// [module docs](self). A detection whose frame index is past the end of
/// `groundtruth` has no target to match and counts as a false positive.
pub fn voc07_ap(groundtruth: &[Option<BBox>], detections: &[Detection]) -> AveragePrecision {
    let positives = groundtruth.iter().flatten().count();
    let mut true_positives = 0usize;
    // (recall, precision) after each detection, in score order.
    let curve: Vec<(f64, f64)> = ranked_matches(groundtruth, detections)
        .iter()
        .enumerate()
        .map(|(rank, &(_, hit))| {
            true_positives += hit as usize;
            let tp = true_positives as f64;
            (tp / positives as f64, tp / (rank + 1) as f64)
        })
        .collect();

    let ap = if positives == 0 {
        0.0
    } else {
        let interpolated = (0..=10).map(|k| {
            let point = k as f64 / 10.0;
            curve
                .iter()
                .filter(|&&(recall, _)| recall >= point)
                .map(|&(_, precision)| precision)
                .fold(0.0, f64::max)
        });
        interpolated.sum::<f64>() / 11.0
    };
    AveragePrecision {
        ap,
        positives,
        detections: detections.len(),
    }
}

/// The positions in `detections` in descending score order (ties in input
/// order), each with whether that detection is a true positive under
/// `voc_eval`'s greedy matching (see the [module docs](self)).
pub fn ranked_matches(groundtruth: &[Option<BBox>], detections: &[Detection]) -> Vec<(usize, bool)> {
    let mut by_score: Vec<usize> = (0..detections.len()).collect();
    by_score.sort_by(|&a, &b| detections[b].score.total_cmp(&detections[a].score));
    let mut taken = vec![false; groundtruth.len()];
    by_score
        .into_iter()
        .map(|k| {
            let d = &detections[k];
            let truth = groundtruth.get(d.index).copied().flatten();
            let hit = truth.is_some_and(|t| voc_overlap(&d.bbox, &t) > IOU_THRESHOLD) && !taken[d.index];
            if hit {
                taken[d.index] = true;
            }
            (k, hit)
        })
        .collect()
}

/// IoU of the detection `a` and the ground truth `b` in VOC's
/// inclusive-pixel convention (see the [module docs](self)), with
/// `voc_eval`'s operations in `voc_eval`'s order.
pub fn voc_overlap(a: &BBox, b: &BBox) -> f64 {
    let corners = |r: &BBox| (r.x, r.y, r.x + r.w - 1.0, r.y + r.h - 1.0);
    let (ax0, ay0, ax1, ay1) = corners(a);
    let (bx0, by0, bx1, by1) = corners(b);
    let iw = (ax1.min(bx1) - ax0.max(bx0) + 1.0).max(0.0);
    let ih = (ay1.min(by1) - ay0.max(by0) + 1.0).max(0.0);
    let intersection = iw * ih;
    let union = (ax1 - ax0 + 1.0) * (ay1 - ay0 + 1.0) + (bx1 - bx0 + 1.0) * (by1 - by0 + 1.0) - intersection;
    intersection / union
}

#[cfg(test)]
mod tests {
    use super::*;

    fn boxed(x: f64) -> Option<BBox> {
        Some(BBox::new(x, 10.0, 10.0, 10.0))
    }

    fn det(index: usize, score: f64, bbox: Option<BBox>) -> Detection {
        Detection {
            index,
            score,
            bbox: bbox.unwrap(),
        }
    }

    fn assert_close(a: f64, b: f64) {
        assert!((a - b).abs() < 1e-12, "{a} != {b}");
    }

    #[test]
    fn overlap_uses_inclusive_pixels() {
        let a = BBox::new(0.0, 0.0, 10.0, 10.0);
        assert_eq!(voc_overlap(&a, &a), 1.0);
        // Shifted by 5: inclusive columns 5..=9 overlap, 5 x 10 = 50 of 150.
        let shifted = BBox::new(5.0, 0.0, 10.0, 10.0);
        assert_close(voc_overlap(&a, &shifted), 50.0 / 150.0);
        // The -1 of the corners and the +1 of the widths cancel.
        let odd = BBox::new(3.25, -1.5, 7.5, 12.0);
        assert_close(voc_overlap(&odd, &shifted), odd.iou(&shifted));
        // Touching: a covers the pixel columns 0..=9, the other starts at 10.
        assert_eq!(voc_overlap(&a, &BBox::new(10.0, 0.0, 10.0, 10.0)), 0.0);
        // Corners 0..=9 and 9.5..=18.5: an overlap 9 - 9.5 + 1 = 0.5 wide.
        assert_close(voc_overlap(&a, &BBox::new(9.5, 0.0, 10.0, 10.0)), 5.0 / 195.0);
    }

    #[test]
    fn perfect_detector_scores_one() {
        let gt = vec![boxed(0.0), None, boxed(20.0)];
        let dets = vec![det(0, 0.9, gt[0]), det(2, 0.8, gt[2])];
        let ap = voc07_ap(&gt, &dets);
        assert_eq!(
            ap,
            AveragePrecision {
                ap: 1.0,
                positives: 2,
                detections: 2
            }
        );
    }

    #[test]
    fn no_detections_or_no_positives_score_zero() {
        let gt = vec![boxed(0.0), None];
        assert_eq!(voc07_ap(&gt, &[]).ap, 0.0);
        let ap = voc07_ap(&[None, None], &[det(0, 0.5, boxed(0.0))]);
        assert_eq!((ap.ap, ap.positives, ap.detections), (0.0, 0, 1));
    }

    #[test]
    fn a_duplicate_is_a_false_positive() {
        // Two positives; ranks TP, duplicate of the same target, TP.
        // (recall, precision) after each: (1/2, 1), (1/2, 1/2), (1, 2/3), so
        // the points 0..=0.5 score 1 and 0.6..=1 score 2/3.
        let gt = vec![boxed(0.0), boxed(20.0)];
        let dets = vec![det(0, 0.9, gt[0]), det(0, 0.8, gt[0]), det(1, 0.7, gt[1])];
        assert_close(voc07_ap(&gt, &dets).ap, (6.0 + 5.0 * 2.0 / 3.0) / 11.0);
    }

    #[test]
    fn half_recall() {
        // Two positives, one found at rank 1: precision 1 at recall 0.5, so the
        // six points 0, 0.1, ..., 0.5 score 1 and the other five 0.
        let gt = vec![boxed(0.0), boxed(0.0)];
        let ap = voc07_ap(&gt, &[det(0, 0.7, gt[0])]);
        assert_close(ap.ap, 6.0 / 11.0);
    }

    #[test]
    fn frames_without_target_and_weak_overlaps_are_false_positives() {
        // Ranks: FP (no target), TP, FP (overlap 1/3 <= 0.5), TP. (recall,
        // precision) after each: (0, 0), (1/2, 1/2), (1/2, 1/3), (1, 1/2), so
        // every point scores 1/2.
        let gt = vec![boxed(0.0), None, boxed(0.0)];
        let dets = vec![
            det(1, 0.9, boxed(0.0)),
            det(0, 0.8, gt[0]),
            det(2, 0.7, boxed(5.0)),
            det(2, 0.6, gt[2]),
        ];
        assert_close(voc07_ap(&gt, &dets).ap, 0.5);
        // An overlap of exactly 0.5 is not enough.
        let half = BBox::new(0.0, 10.0, 20.0, 10.0);
        assert_eq!(voc_overlap(&half, &gt[0].unwrap()), 0.5);
        assert_eq!(voc07_ap(&gt[..1], &[det(0, 1.0, Some(half))]).ap, 0.0);
        // A detection past the end of the ground truth is a FP, not a panic.
        assert_close(
            voc07_ap(&gt, &[det(0, 0.9, gt[0]), det(7, 0.8, gt[0])]).ap,
            6.0 / 11.0,
        );
    }

    #[test]
    fn a_recall_of_exactly_three_tenths_reaches_the_point() {
        // Ten positives, three found first: recall 3/10 == 0.3 exactly, which
        // np.arange's 0.30000000000000004 would miss. Points 0, 0.1, 0.2, 0.3
        // score 1; the rest 0.
        let gt: Vec<_> = (0..10).map(|_| boxed(0.0)).collect();
        let dets: Vec<_> = (0..3).map(|i| det(i, 1.0 - i as f64 / 10.0, gt[i])).collect();
        assert_close(voc07_ap(&gt, &dets).ap, 4.0 / 11.0);
    }
}
