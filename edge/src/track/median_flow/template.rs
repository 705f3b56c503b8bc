//! Drift correction: the box moved towards the best match of a template of
//! the target's look, which follows that look slowly
//! ([`MedianFlowParams::reanchor`], [`MedianFlowParams::template_update`]).

use super::stats::ncc;
#[cfg(doc)]
use super::MedianFlowParams;
use super::{MedianFlow, REANCHOR_MIN_NCC, TEMPLATE_SIDE};
use crate::geometry::BBox;
use crate::track::pyramid::Pyramid;

impl MedianFlow {
    /// `bbox`'s content on `pyramid`'s frame, [`TEMPLATE_SIDE`] samples per
    /// side at the centres of equal cells, into `out`; `offset` moves the
    /// samples by that many cells.
    pub(super) fn sample_box(pyramid: &Pyramid, bbox: &BBox, offset: (i32, i32), out: &mut [f32]) {
        let n = TEMPLATE_SIDE as f32;
        let step = (bbox.w as f32 / n, bbox.h as f32 / n);
        let (ox, oy) = pyramid.origin();
        let x = bbox.x as f32 + (offset.0 as f32 + 0.5) * step.0 - 0.5 - ox;
        let y = bbox.y as f32 + (offset.1 as f32 + 0.5) * step.1 - 0.5 - oy;
        pyramid.levels()[0].sample_spaced(x, y, step, TEMPLATE_SIDE, TEMPLATE_SIDE, out);
    }

    /// The offset, in template cells, of `found` on `self.next` within
    /// `reach` box sides whose content best matches the template, and that
    /// match's NCC. Ties keep the smaller move.
    pub(super) fn best_match(&mut self, found: &BBox, reach: f64) -> (f32, (i32, i32)) {
        let steps = (reach * TEMPLATE_SIDE as f64).ceil() as i32;
        let mut best: (f32, (i32, i32)) = (f32::NEG_INFINITY, (0, 0));
        for dy in -steps..=steps {
            for dx in -steps..=steps {
                Self::sample_box(&self.next, found, (dx, dy), &mut self.candidate);
                let score = ncc(&self.template, &self.candidate);
                let closer = dx.abs() + dy.abs() < best.1 .0.abs() + best.1 .1.abs();
                if score > best.0 || (score == best.0 && closer) {
                    best = (score, (dx, dy));
                }
            }
        }
        best
    }

    /// `found` moved by `cells` template cells.
    pub(super) fn moved_by_cells(found: &BBox, cells: (i32, i32)) -> BBox {
        let n = TEMPLATE_SIDE as f64;
        BBox::new(
            found.x + cells.0 as f64 * found.w / n,
            found.y + cells.1 as f64 * found.h / n,
            found.w,
            found.h,
        )
    }

    /// [`MedianFlowParams::reanchor`]'s correction of `found`, the box on
    /// `self.next`.
    pub(super) fn reanchor(&mut self, found: BBox) -> BBox {
        let Some(reach) = self.params.reanchor else {
            return found;
        };
        match self.best_match(&found, reach) {
            (score, cells) if score >= REANCHOR_MIN_NCC => Self::moved_by_cells(&found, cells),
            _ => found,
        }
    }

    /// Blends `found`'s content on `self.next` into the template (see
    /// [`MedianFlowParams::template_update`]).
    pub(super) fn update_template(&mut self, found: &BBox) {
        let (Some(_), Some(share)) = (self.params.reanchor, self.params.template_update) else {
            return;
        };
        Self::sample_box(&self.next, found, (0, 0), &mut self.candidate);
        for (kept, new) in self.template.iter_mut().zip(&self.candidate) {
            *kept += share * (new - *kept);
        }
    }
}
