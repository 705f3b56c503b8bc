//! Matching ground truth to default boxes and the SSD box encoding.
//!
//! Boxes here are in input-relative units (`[0, 1]` of the input side), as
//! [`BBox`]es or, for priors, centre-form [`Prior`]s.

use super::priors::Prior;
use crate::geometry::BBox;

/// SSD's variances of the centre offsets and of the log sizes: they scale the
/// regression targets to roughly unit spread.
pub const VARIANCES: [f64; 2] = [0.1, 0.2];

/// A prior is matched to a ground truth box from this IoU on.
pub const MATCH_IOU: f64 = 0.5;

/// The training targets of one image, one entry per prior.
#[derive(Clone, Debug, PartialEq)]
pub struct Targets {
    /// Class per prior: 0 background, 1 object.
    pub labels: Vec<u32>,
    /// Encoded offsets of the matched box ([`encode`]); zero for background.
    pub offsets: Vec<[f32; 4]>,
    /// Background priors the confidence loss always counts, beyond the
    /// mined hard negatives: where the user said a detection is wrong
    /// ([`Targets::force_background`]).
    pub forced: Vec<usize>,
}

impl Targets {
    /// Number of priors matched to an object.
    pub fn positives(&self) -> usize {
        self.labels.iter().filter(|&&l| l > 0).count()
    }

    /// Makes every background prior that overlaps `region` (input-relative)
    /// by at least `threshold` a forced negative: the boxes the detector
    /// would find there are trained towards background.
    pub fn force_background(&mut self, priors: &[Prior], region: &BBox, threshold: f64) {
        let labels = &self.labels;
        self.forced.extend(
            priors
                .iter()
                .enumerate()
                .filter(|&(i, p)| labels[i] == 0 && prior_box(p).iou(region) >= threshold)
                .map(|(i, _)| i),
        );
    }
}

/// The prior as a corner box.
pub fn prior_box(p: &Prior) -> BBox {
    BBox::from_center(p[0] as f64, p[1] as f64, p[2] as f64, p[3] as f64)
}

/// SSD matching: every ground truth takes its best-overlapping prior (so none
/// is left unmatched, however small), then every other prior takes the ground
/// truth it overlaps most if that IoU is at least `threshold`. Invalid boxes
/// (empty, non-finite) are ignored.
pub fn match_priors(priors: &[Prior], truths: &[BBox], threshold: f64) -> Targets {
    let truths: Vec<BBox> = truths.iter().copied().filter(BBox::is_valid).collect();
    let boxes: Vec<BBox> = priors.iter().map(prior_box).collect();
    // Per prior: the best truth and its IoU.
    let mut best: Vec<(usize, f64)> = boxes
        .iter()
        .map(|p| {
            truths
                .iter()
                .enumerate()
                .map(|(t, g)| (t, g.iou(p)))
                .fold((0, 0.0), |a, b| if b.1 > a.1 { b } else { a })
        })
        .collect();
    for (t, g) in truths.iter().enumerate() {
        let forced = boxes
            .iter()
            .enumerate()
            .map(|(i, p)| (i, g.iou(p)))
            .fold((0, f64::NEG_INFINITY), |a, b| if b.1 > a.1 { b } else { a })
            .0;
        // Above any real IoU: a forced match survives the threshold.
        best[forced] = (t, 2.0);
    }
    let (labels, offsets) = best
        .iter()
        .zip(priors)
        .map(|(&(t, iou), p)| {
            if !truths.is_empty() && iou >= threshold {
                (1, encode(p, &truths[t]))
            } else {
                (0, [0.0; 4])
            }
        })
        .unzip();
    Targets {
        labels,
        offsets,
        forced: Vec::new(),
    }
}

/// The share of `truths` that some prior overlaps by at least [`MATCH_IOU`].
/// Only those are matched beyond SSD's forced best match, so a target no
/// prior covers is learnt only by regressing a poorly fitting box: this
/// bounds the recall training readily reaches. `None` without a valid truth.
pub fn coverage(priors: &[Prior], truths: &[BBox]) -> Option<f64> {
    let boxes: Vec<BBox> = priors.iter().map(prior_box).collect();
    let valid: Vec<&BBox> = truths.iter().filter(|t| t.is_valid()).collect();
    let covered = valid
        .iter()
        .filter(|t| boxes.iter().any(|p| t.iou(p) >= MATCH_IOU))
        .count();
    (!valid.is_empty()).then(|| covered as f64 / valid.len() as f64)
}

/// The regression target of box `b` relative to prior `p`: centre offset in
/// prior sizes and log size ratio, each divided by its variance.
pub fn encode(p: &Prior, b: &BBox) -> [f32; 4] {
    let (cx, cy) = b.center();
    let [pcx, pcy, pw, ph] = p.map(f64::from);
    [
        (cx - pcx) / (VARIANCES[0] * pw),
        (cy - pcy) / (VARIANCES[0] * ph),
        (b.w / pw).ln() / VARIANCES[1],
        (b.h / ph).ln() / VARIANCES[1],
    ]
    .map(|v| v as f32)
}

/// The inverse of [`encode`]: the box that offsets `o` describe relative to `p`.
pub fn decode(p: &Prior, o: &[f32; 4]) -> BBox {
    let [pcx, pcy, pw, ph] = p.map(f64::from);
    let [ox, oy, ow, oh] = o.map(f64::from);
    BBox::from_center(
        pcx + ox * VARIANCES[0] * pw,
        pcy + oy * VARIANCES[0] * ph,
        pw * (ow * VARIANCES[1]).exp(),
        ph * (oh * VARIANCES[1]).exp(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::detect::priors::PriorConfig;

    #[test]
    fn coverage_counts_the_truths_a_prior_fits() {
        let priors = PriorConfig::ssd300().generate();
        let truths = [
            BBox::new(0.4, 0.4, 0.2, 0.2),   // SSD300's 60 px boxes fit it
            BBox::new(0.5, 0.5, 0.02, 0.02), // 6 px of 300: far under 30 px
            BBox::new(0.1, 0.1, 0.1, 0.1),   // 30 px boxes fit it
            BBox::new(0.0, 0.0, 0.0, 0.0),   // invalid: not counted
        ];
        assert_eq!(coverage(&priors, &truths), Some(2.0 / 3.0));
        assert_eq!(coverage(&priors, &truths[1..2]), Some(0.0));
        assert_eq!(coverage(&priors, &[]), None);
    }

    #[test]
    fn encode_decode_round_trip() {
        let priors = PriorConfig::ssd300().generate();
        let b = BBox::new(0.31, 0.12, 0.07, 0.22);
        for p in priors.iter().step_by(97) {
            assert!(decode(p, &encode(p, &b)).is_close(&b, 1e-5));
        }
        // A box equal to its prior encodes to zero.
        let p = [0.4f32, 0.6, 0.2, 0.1];
        assert_eq!(encode(&p, &prior_box(&p)).map(|v| v.abs() < 1e-6), [true; 4]);
    }

    #[test]
    fn offsets_are_scaled_by_the_variances() {
        let p = [0.5f32, 0.5, 0.2, 0.2];
        // Centre 0.02 right of the prior = 0.1 prior widths = 1 / 0.1 * 0.1.
        let o = encode(&p, &BBox::from_center(0.52, 0.5, 0.2 * 1f64.exp(), 0.2));
        assert!((o[0] - 1.0).abs() < 1e-5 && o[1].abs() < 1e-6);
        assert!((o[2] - 5.0).abs() < 1e-5 && o[3].abs() < 1e-6);
    }

    #[test]
    fn matching_thresholds_and_forces_the_best_prior() {
        let priors = [
            [0.5f32, 0.5, 0.4, 0.4], // IoU 1 with the big truth
            [0.55, 0.5, 0.4, 0.4],   // IoU 0.78: matched by threshold
            [0.9, 0.9, 0.2, 0.2],    // overlaps nothing
            [0.1, 0.1, 0.3, 0.3],    // best (but poor) prior of the tiny truth
        ];
        let big = BBox::from_center(0.5, 0.5, 0.4, 0.4);
        let tiny = BBox::from_center(0.05, 0.05, 0.04, 0.04);
        let targets = match_priors(&priors, &[big, tiny, BBox::new(0.0, 0.0, 0.0, 0.0)], MATCH_IOU);
        assert_eq!(targets.labels, [1, 1, 0, 1]);
        assert_eq!(targets.positives(), 3);
        assert!(decode(&priors[1], &targets.offsets[1]).is_close(&big, 1e-5));
        assert!(decode(&priors[3], &targets.offsets[3]).is_close(&tiny, 1e-5));
        assert_eq!(targets.offsets[2], [0.0; 4]);
        assert_eq!(match_priors(&priors, &[], MATCH_IOU).positives(), 0);
    }
}
