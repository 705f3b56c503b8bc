//! Axis-aligned boxes in pixel coordinates.
//!
//! Convention used everywhere except the VOC07 AP (see [`crate::metrics::ap`]):
//! continuous coordinates, origin at the top-left corner of the top-left pixel,
//! `x, y` the top-left corner and `w, h` the extent. A box covering exactly
//! pixel columns 10..=19 has `x = 10, w = 10`. IoU uses these coordinates as
//! they are, with no `+1`.

use serde::{Deserialize, Serialize};

/// An axis-aligned box `x, y, w, h` in pixels (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct BBox {
    /// Left edge.
    pub x: f64,
    /// Top edge.
    pub y: f64,
    /// Width (>= 0).
    pub w: f64,
    /// Height (>= 0).
    pub h: f64,
}

impl BBox {
    /// A box from its top-left corner and size.
    pub const fn new(x: f64, y: f64, w: f64, h: f64) -> Self {
        Self { x, y, w, h }
    }

    /// A box of size `w, h` centred on `cx, cy`.
    pub fn from_center(cx: f64, cy: f64, w: f64, h: f64) -> Self {
        Self::new(cx - w / 2.0, cy - h / 2.0, w, h)
    }

    /// The smallest box holding the corners `x0, y0` and `x1, y1` (`x1 >= x0`).
    pub fn from_corners(x0: f64, y0: f64, x1: f64, y1: f64) -> Self {
        Self::new(x0, y0, x1 - x0, y1 - y0)
    }

    /// The box with its x coordinates times `sx` and y coordinates times `sy`.
    pub fn scaled(&self, sx: f64, sy: f64) -> Self {
        Self::new(self.x * sx, self.y * sy, self.w * sx, self.h * sy)
    }

    /// The box with both sides times `factor`, about the same centre.
    pub fn grown(&self, factor: f64) -> Self {
        let (cx, cy) = self.center();
        Self::from_center(cx, cy, self.w * factor, self.h * factor)
    }

    /// The box in units of a `width x height` frame (the frame is `1 x 1`).
    pub fn relative_to(&self, width: f64, height: f64) -> Self {
        Self::new(self.x / width, self.y / height, self.w / width, self.h / height)
    }

    /// Right edge.
    pub fn right(&self) -> f64 {
        self.x + self.w
    }

    /// Bottom edge.
    pub fn bottom(&self) -> f64 {
        self.y + self.h
    }

    /// Centre point.
    pub fn center(&self) -> (f64, f64) {
        (self.x + self.w / 2.0, self.y + self.h / 2.0)
    }

    /// Area (0 for a degenerate box).
    pub fn area(&self) -> f64 {
        self.w.max(0.0) * self.h.max(0.0)
    }

    /// The overlap of two boxes, or `None` when they do not overlap.
    pub fn intersection(&self, other: &BBox) -> Option<BBox> {
        let x0 = self.x.max(other.x);
        let y0 = self.y.max(other.y);
        let x1 = self.right().min(other.right());
        let y1 = self.bottom().min(other.bottom());
        (x1 > x0 && y1 > y0).then(|| BBox::from_corners(x0, y0, x1, y1))
    }

    /// Intersection over union, in `[0, 1]`; 0 when either box is empty.
    pub fn iou(&self, other: &BBox) -> f64 {
        let inter = self.intersection(other).map_or(0.0, |b| b.area());
        let union = self.area() + other.area() - inter;
        if union > 0.0 {
            inter / union
        } else {
            0.0
        }
    }

    /// The part of the box inside a `width x height` frame, or `None` when
    /// nothing of it is inside.
    pub fn clip(&self, width: f64, height: f64) -> Option<BBox> {
        self.intersection(&BBox::new(0.0, 0.0, width, height))
    }

    /// True when all four fields are finite and the size is positive.
    pub fn is_valid(&self) -> bool {
        [self.x, self.y, self.w, self.h].iter().all(|v| v.is_finite()) && self.w > 0.0 && self.h > 0.0
    }

    /// True when every field is within `tolerance` of `other`'s (tests
    /// compare computed boxes this way).
    #[cfg(test)]
    pub(crate) fn is_close(&self, other: &BBox, tolerance: f64) -> bool {
        [
            self.x - other.x,
            self.y - other.y,
            self.w - other.w,
            self.h - other.h,
        ]
        .iter()
        .all(|d| d.abs() < tolerance)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iou_of_hand_computed_cases() {
        let a = BBox::new(0.0, 0.0, 10.0, 10.0);
        assert_eq!(a.iou(&a), 1.0);
        // Half overlap: intersection 50, union 150.
        let b = BBox::new(5.0, 0.0, 10.0, 10.0);
        assert!((a.iou(&b) - 50.0 / 150.0).abs() < 1e-12);
        // Touching edges do not overlap.
        assert_eq!(a.iou(&BBox::new(10.0, 0.0, 5.0, 5.0)), 0.0);
        assert_eq!(a.iou(&BBox::new(0.0, 0.0, 0.0, 0.0)), 0.0);
    }

    #[test]
    fn clip_keeps_the_inside_part() {
        let b = BBox::new(-5.0, 90.0, 20.0, 20.0);
        assert_eq!(b.clip(100.0, 100.0), Some(BBox::new(0.0, 90.0, 15.0, 10.0)));
        assert_eq!(BBox::new(200.0, 0.0, 5.0, 5.0).clip(100.0, 100.0), None);
    }
}
