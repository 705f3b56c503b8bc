//! Median Flow (Kalal, Mikolajczyk, Matas 2010, "Forward-Backward Error:
//! Automatic Detection of Tracking Failures").
//!
//! Each update tracks a grid of points from the last frame to the new one
//! with pyramidal Lucas-Kanade, tracks the results back, and keeps the points
//! whose forward-backward error is at most the median and whose patch
//! correlation (NCC) is at least the median. The box moves by the median
//! displacement of those points and scales by the median ratio of their
//! pairwise distances. [`MedianFlowParams::opencv`] reproduces OpenCV's
//! `legacy::TrackerMedianFlow`; the default adds what measured better on the
//! rendered scenarios (see [`MedianFlowParams::default`]).
//!
//! - `params`: the settings and their defaults;
//! - this module: the tracker, its grid points and one step;
//! - `template`: the drift correction towards the target's template;
//! - `redetect`: re-detection by that template when every search fails;
//! - `stats`: the medians, filters and correlation a step is made of.

mod params;
mod redetect;
mod stats;
mod template;
#[cfg(test)]
mod tests;

pub use params::{
    MedianFlowParams, COARSE_CELL, MIN_FOUND, MIN_NCC_WINDOW, NCC_MIN_SAMPLES, REANCHOR_MIN_NCC,
    REANCHOR_REACH, REDETECT_MIN_NCC, REDETECT_REACH, TEMPLATE_SIDE, TEMPLATE_UPDATE,
};

use super::lucas_kanade::{CoarseMemo, LucasKanade, Point};
use super::pyramid::{Pyramid, Region};
use super::{TrackFailure, Tracker};
use crate::geometry::BBox;
use image::RgbImage;
use stats::{keep_consistent, median_of, median_scale, ncc};

/// Most threads [`MedianFlow::new`] shares an update's points over. An
/// update is about a millisecond of work, so starting more threads soon
/// costs more than they save (two were measured, on two cores).
pub const MAX_THREADS: usize = 4;

/// The Median Flow tracker. Holds the last frame's pyramid and every
/// per-point buffer, so an update allocates nothing once the first frames
/// have sized them.
///
/// Each point is followed forwards, back and correlated on its own, so an
/// update shares the points out to a few threads; the result does not
/// depend on how many.
#[derive(Clone, Debug)]
pub struct MedianFlow {
    params: MedianFlowParams,
    /// The last frame tracked from, and the new one being tracked into.
    prev: Pyramid,
    next: Pyramid,
    target: Option<BBox>,
    /// The grid points of the current update, in grid order.
    points: Vec<Tracked>,
    /// One per thread.
    followers: Vec<Follower>,
    /// Indices of the points that passed both filters.
    kept: Vec<usize>,
    /// Values whose median is taken; reused for each median in turn.
    values: Vec<f32>,
    /// The target's template and a candidate's content, for
    /// [`MedianFlowParams::reanchor`].
    template: Vec<f32>,
    candidate: Vec<f32>,
}

/// One grid point through an update.
#[derive(Clone, Copy, Debug, Default)]
struct Tracked {
    start: Point,
    forward: Point,
    found_forward: bool,
    /// Where the forward flow belongs (see [`LucasKanade::track`]).
    anchor: Point,
    fb_error: f32,
    ncc: f32,
}

/// What one thread needs to follow its share of the points. Aligned so
/// that no two followers share a cache line: their solvers write their
/// state for every window.
#[derive(Clone, Debug)]
#[repr(align(128))]
struct Follower {
    flow: LucasKanade,
    /// The coarse levels' shared searches forwards and backwards.
    memo_forward: CoarseMemo,
    memo_backward: CoarseMemo,
    patch_prev: Vec<f32>,
    patch_next: Vec<f32>,
}

/// Where the NCC patches of an update are sampled: `side` samples across on
/// pyramid `level`.
#[derive(Clone, Copy, Debug)]
struct NccPatch {
    level: usize,
    side: usize,
}

impl Follower {
    /// Tracks `point` forwards from `prev` to `next` and back, and
    /// correlates its patches.
    fn follow(&mut self, prev: &Pyramid, next: &Pyramid, patch: NccPatch, point: &mut Tracked) {
        let forward = self.flow.track(prev, next, point.start, &mut self.memo_forward);
        point.forward = forward.to;
        point.found_forward = forward.found;
        point.anchor = forward.anchor;
        let back = self.flow.track(next, prev, forward.to, &mut self.memo_backward);
        let error = point.start.distance(back.to);
        point.fb_error = if error.is_finite() { error } else { f32::INFINITY };
        let n = patch.side * patch.side;
        sample_patch(prev, patch, point.start, &mut self.patch_prev[..n]);
        sample_patch(next, patch, point.forward, &mut self.patch_next[..n]);
        point.ncc = ncc(&self.patch_prev[..n], &self.patch_next[..n]);
    }
}

/// The `patch` of `pyramid` centred on frame point `at`, into `out`.
fn sample_patch(pyramid: &Pyramid, patch: NccPatch, at: Point, out: &mut [f32]) {
    let scale = (1u32 << patch.level) as f32;
    let half = (patch.side as f32 - 1.0) / 2.0;
    let (x, y) = pyramid.origin();
    pyramid.levels()[patch.level].sample_grid(
        (at.x - x) / scale - half,
        (at.y - y) / scale - half,
        patch.side,
        patch.side,
        out,
    );
}

impl MedianFlow {
    /// A tracker with `params`, sharing its updates over as many threads as
    /// the machine has cores, at most [`MAX_THREADS`]; it tracks nothing
    /// until [`Tracker::init`].
    pub fn new(params: MedianFlowParams) -> Self {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        Self::with_threads(params, cores.min(MAX_THREADS))
    }

    /// A tracker with `params` whose updates use `threads` threads (at
    /// least one).
    pub fn with_threads(params: MedianFlowParams, threads: usize) -> Self {
        let side = params.ncc_window.max(MIN_NCC_WINDOW);
        let follower = Follower {
            flow: LucasKanade::new(params.flow),
            memo_forward: CoarseMemo::default(),
            memo_backward: CoarseMemo::default(),
            patch_prev: vec![0.0; side * side],
            patch_next: vec![0.0; side * side],
        };
        Self {
            params,
            prev: Pyramid::default(),
            next: Pyramid::default(),
            target: None,
            points: Vec::with_capacity(params.grid * params.grid),
            followers: vec![follower; threads.max(1)],
            kept: Vec::new(),
            values: Vec::new(),
            template: vec![0.0; TEMPLATE_SIDE * TEMPLATE_SIDE],
            candidate: vec![0.0; TEMPLATE_SIDE * TEMPLATE_SIDE],
        }
    }

    /// Threads an update uses.
    pub fn threads(&self) -> usize {
        self.followers.len()
    }

    /// Its settings.
    pub fn params(&self) -> &MedianFlowParams {
        &self.params
    }

    /// The part of a `frame`-sized frame whose pyramid tracking from or to
    /// `around` needs (see [`MedianFlowParams::search_margin`]).
    fn search_region(&self, frame: &RgbImage, around: &BBox) -> Region {
        let (width, height) = (frame.width() as usize, frame.height() as usize);
        let Some(margin) = self.params.search_margin else {
            return Region::whole(width, height);
        };
        let flow = &self.params.flow;
        let scale = |levels: usize| 1usize << levels.saturating_sub(1).min(16);
        let grow = margin * around.w.max(around.h) + (scale(flow.levels) * (flow.window_radius + 1)) as f64;
        // A region shorter than the coarsest level needs would lose levels
        // and with them the reach for fast motion (a target entering at the
        // frame's edge, where the region is cut). The fallback search's
        // reach is its extra level's, within a region grown for the usual
        // one: wider would cost every step for the rare retry.
        let need = scale(self.params.pyramid_levels()) * flow.min_level_side();
        let (x, w) = span(around.x - grow, around.right() + grow, need, width);
        let (y, h) = span(around.y - grow, around.bottom() + grow, need, height);
        Region { x, y, w, h }
    }

    /// Why `bbox` cannot be tracked in a `width x height` frame, if it cannot.
    fn check_box(&self, bbox: &BBox, width: f64, height: f64) -> Result<(), TrackFailure> {
        if !bbox.is_valid() || bbox.w.min(bbox.h) < self.params.min_side {
            return Err(TrackFailure::Degenerate);
        }
        let inside = bbox.clip(width, height).map_or(0.0, |b| b.area());
        if inside < self.params.min_inside * bbox.area() {
            return Err(TrackFailure::LeftFrame);
        }
        Ok(())
    }

    /// Lays the grid over `target`, `grid` points per side at the centres of
    /// equal cells (OpenCV's layout), into `self.points`.
    fn lay_grid(&mut self, target: &BBox) {
        let n = self.params.grid;
        let (cell_w, cell_h) = (target.w / n as f64, target.h / n as f64);
        self.points.clear();
        for row in 0..n {
            for col in 0..n {
                // Continuous coordinates to sample coordinates: -0.5.
                let x = target.x + cell_w * (col as f64 + 0.5) - 0.5;
                let y = target.y + cell_h * (row as f64 + 0.5) - 0.5;
                self.points.push(Tracked {
                    start: Point::new(x as f32, y as f32),
                    ..Tracked::default()
                });
            }
        }
    }

    /// Where NCC compares patches of `side` frame pixels: on the coarsest
    /// level that keeps [`MedianFlowParams::ncc_min_samples`] across.
    fn ncc_patch(&self, side: usize) -> NccPatch {
        let level = self.params.ncc_min_samples.map_or(0, |least| {
            let coarser = (side / least.max(1)).max(1).ilog2() as usize;
            coarser.min(self.prev.levels().len().min(self.next.levels().len()) - 1)
        });
        NccPatch {
            level,
            side: side.div_ceil(1 << level),
        }
    }

    /// Follows every grid point from `self.prev` to `self.next` (see
    /// [`Follower::follow`]), a share of consecutive points per follower,
    /// each on its own thread.
    fn follow_points(&mut self, patch: NccPatch) {
        let (prev, next) = (&self.prev, &self.next);
        let share = self.points.len().div_ceil(self.followers.len()).max(1);
        let mut shares = self.points.chunks_mut(share).zip(&mut self.followers);
        let follow_share = move |(points, follower): (&mut [Tracked], &mut Follower)| {
            // New pyramids or new search settings.
            follower.memo_forward.clear();
            follower.memo_backward.clear();
            for point in points {
                follower.follow(prev, next, patch, point);
            }
        };
        // The calling thread takes the first share itself.
        let Some(first) = shares.next() else {
            return;
        };
        std::thread::scope(|scope| {
            for rest in shares {
                scope.spawn(move || follow_share(rest));
            }
            follow_share(first);
        });
    }

    /// Whether the last step's flow found less than
    /// [`MedianFlowParams::min_found`] of its points.
    fn found_too_few(&self) -> bool {
        self.params.min_found.is_some_and(|share| {
            let found = self.points.iter().filter(|p| p.found_forward).count();
            (found as f32) < share * self.points.len() as f32
        })
    }

    /// The searches after a failed (or [sparse](MedianFlowParams::min_found))
    /// step: over
    /// [`MedianFlowParams::fallback_levels`] if that reaches further than
    /// the first search (otherwise it would repeat it), then, if that fails
    /// too, with [`MedianFlowParams::fallback_window_radius`]'s windows if
    /// they are narrower. The first that succeeds.
    fn fallback_step(&mut self, target: BBox) -> Option<BBox> {
        let flow = self.params.flow;
        let levels = self.params.fallback_levels.filter(|&l| l > flow.levels);
        let narrow = self
            .params
            .fallback_window_radius
            .filter(|&r| r < flow.window_radius);
        self.set_levels(levels.unwrap_or(flow.levels));
        let mut moved = levels.and_then(|_| self.step(target, None).ok());
        if moved.is_none() && narrow.is_some() {
            moved = self.step(target, narrow).ok();
        }
        self.set_levels(flow.levels);
        moved
    }

    fn set_levels(&mut self, levels: usize) {
        for follower in &mut self.followers {
            follower.flow.set_levels(levels);
        }
    }

    /// One Median Flow step from `self.prev` to `self.next`: the new box.
    /// `window`: the flow windows' half side on every level, instead of the
    /// configured ones.
    fn step(&mut self, target: BBox, window: Option<usize>) -> Result<BBox, TrackFailure> {
        self.lay_grid(&target);
        let radius = if let Some(radius) = window {
            radius
        } else if self.params.window_fits_box {
            (target.w.min(target.h) / 4.0) as usize
        } else {
            self.params.flow.window_radius
        };
        for follower in &mut self.followers {
            follower.flow.set_window_radius(radius);
        }
        let ncc_side = if self.params.ncc_fits_box {
            (target.w.min(target.h) as usize)
                .clamp(MIN_NCC_WINDOW, self.params.ncc_window.max(MIN_NCC_WINDOW))
        } else {
            self.params.ncc_window
        };
        self.follow_points(self.ncc_patch(ncc_side));

        let (points, values) = (&self.points, &mut self.values);
        let fb_median = keep_consistent(points, values, &mut self.kept);
        if let Some(limit) = self.params.max_fb_median {
            if fb_median.is_nan() || fb_median > limit {
                return Err(TrackFailure::Unreliable { fb_median });
            }
        }
        let kept = &self.kept;
        if kept.is_empty() {
            return Err(TrackFailure::NoPoints);
        }

        let moved = |p: &Tracked| Point::new(p.forward.x - p.start.x, p.forward.y - p.start.y);
        let shift = Point::new(
            median_of(values, kept.iter().map(|&i| moved(&points[i]).x)),
            median_of(values, kept.iter().map(|&i| moved(&points[i]).y)),
        );
        let scale = if kept.len() == 1 {
            1.0
        } else {
            median_scale(points, kept, values, self.params.anchored_scale)
        };
        if let Some(limit) = self.params.max_zoom {
            if !(1.0 / limit..=limit).contains(&scale) {
                return Err(TrackFailure::Zoom { ratio: scale });
            }
        }

        // Kept points that disagree with the box's motion: the target is not
        // moving as one rigid patch any more.
        let residual_of = |p: &Tracked| (moved(p).x - shift.x).hypot(moved(p).y - shift.y);
        let residual = median_of(values, kept.iter().map(|&i| residual_of(&points[i])));
        if residual > self.params.max_residual {
            return Err(TrackFailure::Residual { median_px: residual });
        }

        let (cx, cy) = target.center();
        let moved = BBox::from_center(
            cx + shift.x as f64,
            cy + shift.y as f64,
            target.w * scale as f64,
            target.h * scale as f64,
        );
        let (width, height) = self.next.frame_size();
        self.check_box(&moved, width as f64, height as f64)?;
        Ok(moved)
    }
}

impl Tracker for MedianFlow {
    fn init(&mut self, frame: &RgbImage, target: BBox) -> Result<(), TrackFailure> {
        self.target = None;
        self.check_box(&target, frame.width() as f64, frame.height() as f64)?;
        let region = self.search_region(frame, &target);
        let (levels, min_side) = (self.params.pyramid_levels(), self.params.flow.min_level_side());
        self.prev.build(frame, region, levels, min_side);
        if self.params.reanchor.is_some() {
            Self::sample_box(&self.prev, &target, (0, 0), &mut self.template);
        }
        self.target = Some(target);
        Ok(())
    }

    fn update(&mut self, frame: &RgbImage) -> Result<BBox, TrackFailure> {
        let target = self.target.ok_or(TrackFailure::NotInitialised)?;
        let expected = self.prev.frame_size();
        let got = (frame.width() as usize, frame.height() as usize);
        if got != expected {
            return Err(TrackFailure::FrameSize { expected, got });
        }
        let region = self.search_region(frame, &target);
        let (levels, min_side) = (self.params.pyramid_levels(), self.params.flow.min_level_side());
        self.next.build(frame, region, levels, min_side);
        let first = self.step(target, None);
        let sparse = first.is_ok() && self.found_too_few();
        let moved = match first {
            Ok(moved) if !sparse => moved,
            // The first failure says why the usual search lost the target.
            first => match (self.fallback_step(target), first) {
                (Some(moved), _) | (None, Ok(moved)) => moved,
                (None, Err(failure)) if failure.is_flow() => self.redetect(&target).ok_or(failure)?,
                (None, Err(failure)) => return Err(failure),
            },
        };
        let moved = self.reanchor(moved);
        self.update_template(&moved);
        // Only a success moves the tracker on; after a failure it still holds
        // the last good frame and box.
        std::mem::swap(&mut self.prev, &mut self.next);
        self.target = Some(moved);
        Ok(moved)
    }
}

/// The interval `lo..hi` in whole pixels, widened to at least `need` (where
/// `limit` allows) and moved inside `0..limit`: its start and length.
fn span(lo: f64, hi: f64, need: usize, limit: usize) -> (usize, usize) {
    let clamp = |v: f64| (v.max(0.0) as usize).min(limit);
    let (lo, hi) = (clamp(lo.floor()), clamp(hi.ceil()));
    let hi = hi.max(lo);
    let len = (hi - lo).max(need.min(limit));
    let start = lo.saturating_sub((len - (hi - lo)) / 2).min(limit - len);
    (start, len)
}
