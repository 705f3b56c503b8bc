//! The statistics a step is made of: medians, the points' consistency
//! filter, the scale change and patch correlation.

use super::super::lucas_kanade::Point;
use super::Tracked;

/// Keeps, into `kept`, the points Lucas-Kanade found whose forward-backward
/// error is at most the found points' median and whose NCC is at least
/// theirs. As in OpenCV, the points it did not find (flat windows, flows out
/// of the frame) take no part in either median. Returns the median
/// forward-backward error (NaN when no point was found).
pub(super) fn keep_consistent(points: &[Tracked], values: &mut Vec<f32>, kept: &mut Vec<usize>) -> f32 {
    let found = || points.iter().filter(|p| p.found_forward);
    let fb_median = median_of(values, found().map(|p| p.fb_error));
    let ncc_median = median_of(values, found().map(|p| p.ncc));
    kept.clear();
    kept.extend((0..points.len()).filter(|&i| {
        let p = &points[i];
        p.found_forward && p.fb_error <= fb_median && p.ncc >= ncc_median
    }));
    fb_median
}

/// The median ratio of pairwise distances between the `kept` points after
/// and before the step: the box's scale change. With `anchored`, distances
/// are between the points' anchors, each moved by its point's flow.
pub(super) fn median_scale(points: &[Tracked], kept: &[usize], values: &mut Vec<f32>, anchored: bool) -> f32 {
    let from = |p: &Tracked| if anchored { p.anchor } else { p.start };
    let to = |p: &Tracked| {
        if anchored {
            Point::new(
                p.anchor.x + p.forward.x - p.start.x,
                p.anchor.y + p.forward.y - p.start.y,
            )
        } else {
            p.forward
        }
    };
    values.clear();
    for (k, &i) in kept.iter().enumerate() {
        for &j in &kept[..k] {
            let (a, b) = (&points[i], &points[j]);
            let before = from(a).distance(from(b));
            if before > 0.0 {
                values.push(to(a).distance(to(b)) / before);
            }
        }
    }
    if values.is_empty() {
        1.0
    } else {
        median(values)
    }
}

/// Collects `values` into `buf` and returns their median (NaN when empty).
pub(super) fn median_of(buf: &mut Vec<f32>, values: impl Iterator<Item = f32>) -> f32 {
    buf.clear();
    buf.extend(values);
    if buf.is_empty() {
        f32::NAN
    } else {
        median(buf)
    }
}

/// The median of non-empty `values`, the mean of the two middle ones for an
/// even count (as OpenCV). Reorders `values`.
pub(super) fn median(values: &mut [f32]) -> f32 {
    let n = values.len();
    let (lower, &mut upper, _) = values.select_nth_unstable_by(n / 2, f32::total_cmp);
    if n % 2 == 1 {
        upper
    } else {
        let below = lower.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        (below + upper) / 2.0
    }
}

/// Normalised cross-correlation of two equal-size patches, in `[-1, 1]`; -1
/// when either is flat, as a flat patch supports no match.
pub(super) fn ncc(a: &[f32], b: &[f32]) -> f32 {
    let n = a.len() as f32;
    let mean_a = a.iter().sum::<f32>() / n;
    let mean_b = b.iter().sum::<f32>() / n;
    let (mut ab, mut aa, mut bb) = (0.0f32, 0.0f32, 0.0f32);
    for (&x, &y) in a.iter().zip(b) {
        let (x, y) = (x - mean_a, y - mean_b);
        ab += x * y;
        aa += x * x;
        bb += y * y;
    }
    let denominator = (aa * bb).sqrt();
    if denominator > 1e-6 {
        ab / denominator
    } else {
        -1.0
    }
}
