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

use super::lucas_kanade::{CoarseMemo, LucasKanade, LucasKanadeParams, Point};
use super::pyramid::{Pyramid, Region};
use super::{TrackFailure, Tracker};
use crate::geometry::BBox;
use image::RgbImage;

/// Median Flow's settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MedianFlowParams {
    /// Points per side of the grid laid over the box (OpenCV: 10).
    pub grid: usize,
    /// The optical flow search.
    pub flow: LucasKanadeParams,
    /// Side of the square patches compared by NCC (OpenCV: 30).
    pub ncc_window: usize,
    /// Failure when the median distance between a point's displacement and
    /// the box's displacement exceeds this many pixels (OpenCV: 10).
    pub max_residual: f32,
    /// Failure when the box's shorter side falls below this many pixels.
    pub min_side: f64,
    /// Failure when less than this share of the box's area is in the frame.
    pub min_inside: f64,
    /// Shrink the NCC patches to the box's shorter side (at least
    /// [`MIN_NCC_WINDOW`]), so a small target's patches hold the target
    /// rather than the background around it.
    pub ncc_fits_box: bool,
    /// Shrink the flow window to a quarter of the box's shorter side (at
    /// least 3x3), so the windows of a tiny target do not follow the
    /// background around it.
    pub window_fits_box: bool,
    /// Failure predictor: fail when the median forward-backward error of the
    /// candidate points exceeds this many pixels (Kalal's TLD uses 10).
    pub max_fb_median: Option<f32>,
    /// Failure predictor: fail when the box grows or shrinks by more than
    /// this factor in one frame (OpenCV follows any scale).
    pub max_zoom: Option<f32>,
    /// Convert and filter only the search area of each frame: the box grown
    /// on every side by this many times its longer side plus the flow's
    /// reach on its coarsest level. `None` processes the whole frame
    /// (OpenCV), which costs the same for a small target as for a large one.
    pub search_margin: Option<f64>,
    /// Measure the scale between the points' anchors, where their flows
    /// belong (see [`LucasKanade::track`]), rather than between the grid
    /// points (OpenCV). A window's flow is that of its texture: on a small
    /// target over a flat background the windows of the outer points see
    /// mostly the target's inner texture, so grid distances overstate how
    /// far apart the measured flows are and zooms come out too small.
    pub anchored_scale: bool,
    /// Compare NCC patches on the coarsest pyramid level where they are
    /// still at least this many samples across (`None`: always on the frame
    /// itself, as OpenCV). A 30x30 patch is 900 samples per point and frame
    /// twice; its half-resolution copy on level 1 tells as well whether the
    /// texture around a point is the same.
    pub ncc_min_samples: Option<usize>,
    /// Drift correction: after each step, search around the new box, up to
    /// this share of its sides away, for the position whose content best
    /// matches (NCC) the target's template, and move the box there when
    /// that match is at least [`REANCHOR_MIN_NCC`]. The template starts as
    /// the box's content on the frame the tracker was started from.
    /// `None`: Median Flow alone (OpenCV).
    pub reanchor: Option<f64>,
    /// With [`MedianFlowParams::reanchor`]: after each step the template
    /// takes this share of the final box's content (an exponential moving
    /// average), so it follows the target's slowly changing look while one
    /// frame's error cannot take it over. `None`: the start frame's content
    /// throughout.
    pub template_update: Option<f32>,
    /// When a step fails, search again over this many pyramid levels (more
    /// than `flow.levels`): the reach for a sudden jump, such as a camera's
    /// jolt, that the usual levels cannot follow, without the cost of the
    /// extra level's search on every step. The pyramids are built with this
    /// many levels, so the second search reuses them. `None`: one search.
    pub fallback_levels: Option<usize>,
    /// When the searches above fail, search once more over as many levels
    /// with windows of this half side on every level (1: OpenCV's 3x3).
    /// Narrow windows still find a few points where the wide ones all run
    /// off, such as a target at the frame's edge when the camera jumps.
    /// `None`: no such search.
    pub fallback_window_radius: Option<usize>,
    /// Re-detection: when every search fails (the points lost or
    /// incoherent, not the box leaving the frame), look for the drift
    /// correction's template within [`REDETECT_REACH`] of the box's sides
    /// around the last box, at its size, and take the best match if its NCC
    /// is at least this. A step the flow cannot follow (a blurred or
    /// jolted frame) then need not end the track. `None`: a failed step
    /// fails (OpenCV). Needs [`MedianFlowParams::reanchor`]'s template.
    pub redetect: Option<f32>,
    /// A step whose flow finds less than this share of the grid's points
    /// is taken only when the fallback searches all fail: a few survivors'
    /// medians are those of whatever they happened to land on, such as a
    /// fast target's background when most windows ran off the search area.
    /// `None`: any number of points makes a step (OpenCV).
    pub min_found: Option<f32>,
}

/// The default of [`MedianFlowParams::reanchor`]: one template cell.
pub const REANCHOR_REACH: f64 = 0.05;

/// The default of [`LucasKanadeParams::coarse_cell`]: points within 0.75
/// samples of a coarse level share its search, so a point starts at most
/// 0.53 samples (half the cell's diagonal) from its own position there, which
/// the next finer level's search absorbs.
pub const COARSE_CELL: f32 = 0.75;

/// The default of [`MedianFlowParams::min_found`]: a tenth of the points.
pub const MIN_FOUND: f32 = 0.1;

/// Samples per side of the template [`MedianFlowParams::reanchor`] compares.
pub const TEMPLATE_SIDE: usize = 16;

/// The least NCC with the template at which [`MedianFlowParams::reanchor`]
/// moves the box.
pub const REANCHOR_MIN_NCC: f32 = 0.5;

/// How far [`MedianFlowParams::redetect`] looks, in box sides.
pub const REDETECT_REACH: f64 = 0.5;

/// The default of [`MedianFlowParams::redetect`].
pub const REDETECT_MIN_NCC: f32 = 0.6;

/// The default of [`MedianFlowParams::template_update`]: about the last 20
/// frames' look.
pub const TEMPLATE_UPDATE: f32 = 0.05;

/// The smallest NCC patch side [`MedianFlowParams::ncc_fits_box`] shrinks to.
pub const MIN_NCC_WINDOW: usize = 7;

/// The default of [`MedianFlowParams::ncc_min_samples`].
pub const NCC_MIN_SAMPLES: usize = 15;

impl Default for MedianFlowParams {
    /// OpenCV's settings changed where that cut clicks on the rendered
    /// scenarios (issue 3 holds the measurements): a 9x9 flow window (3x3
    /// drifts on low texture) narrowed to 5x5 on the finest level (closer
    /// boxes than 9x9; against OpenCV's 3x3 there, 345 -> 333 clicks on 20
    /// rendered folders and 173 -> 158 on 12 held-out ones, at the same
    /// speed), NCC patches fitted to small boxes, five pyramid levels over a
    /// search area of half a box side around the box (about 2x faster at
    /// equal clicks), the scale measured between the flows' anchors (small
    /// targets keep their size through zooms), a failure where the box's
    /// size changes more than 1.5x in one frame (no click saved, but no
    /// absurd box handed to training: 12 on the four rendered phases), and
    /// 30 px NCC patches
    /// compared at half resolution (213 -> 208 clicks on 12 rendered
    /// sequences, +13-21 % updates per second), and a drift correction of
    /// at most a sixteenth of the box's sides per frame towards the start
    /// frame's template (208 -> 201 clicks on the same 12; reaching 0.07,
    /// 0.15 or 0.3 of the sides: 202, 206, 212), and a second search over
    /// six levels when a five-level step fails (a sudden jump that five
    /// cannot follow: 491 -> 479 clicks on 32 rendered folders, 185 -> 179
    /// on 12 held-out ones; with the pyramid's AVX2 code, at the same
    /// speed), and a drift-correction template that takes a twentieth of
    /// each step's look (479 -> 466 clicks on the 32 and 179 -> 172 on the
    /// 12; folders below OpenCV's mean IoU 14 -> 11 and 2 -> 1), and a
    /// last search with OpenCV's 3x3 windows when both fail (739 -> 735
    /// clicks on 52 rendered folders, one fewer on four, more on none), and
    /// a re-detection by the template when all three fail (867 -> 857 on
    /// the 60 folders of seeds 1-15, fewer on seven, more on none; the
    /// least NCC 0.5, 0.6 and 0.8 gave 722, 724 and 731 on the 52 of seeds
    /// 1-13 as rendered before, where it started from 735); and coarse
    /// levels searched once per cell of 0.75 samples (857 -> 845 clicks on
    /// the 60, none above OpenCV's; cells of 0.5 / 1 / 1.5 samples gave
    /// 864 / 857 / 845, each above OpenCV's on one or two folders; 0.97-2.02x
    /// the updates per second, median 1.26x); and a step on less than a
    /// tenth of the points taken only when the fallbacks fail (845 -> 844
    /// clicks on the 60, 131 on 8 held-out ones either way; restarted every
    /// 20 frames, pooled mean IoU 0.7180 -> 0.7188 over the 68, folders
    /// below OpenCV's 3 -> 2; a twentieth, a fifth or three tenths: 844,
    /// 845, 845).
    fn default() -> Self {
        Self {
            flow: LucasKanadeParams {
                window_radius: 4,
                levels: 5,
                finest_window_radius: Some(2),
                coarse_cell: Some(COARSE_CELL),
                ..LucasKanadeParams::default()
            },
            ncc_fits_box: true,
            search_margin: Some(0.5),
            anchored_scale: true,
            max_zoom: Some(1.5),
            ncc_min_samples: Some(NCC_MIN_SAMPLES),
            reanchor: Some(REANCHOR_REACH),
            fallback_levels: Some(6),
            fallback_window_radius: Some(1),
            redetect: Some(REDETECT_MIN_NCC),
            template_update: Some(TEMPLATE_UPDATE),
            min_found: Some(MIN_FOUND),
            ..Self::opencv()
        }
    }
}

impl MedianFlowParams {
    /// OpenCV's `TrackerMedianFlow::Params` defaults, with this project's
    /// box checks (which OpenCV lacks) and none of its additions.
    pub fn opencv() -> Self {
        Self {
            grid: 10,
            flow: LucasKanadeParams::default(),
            ncc_window: 30,
            max_residual: 10.0,
            min_side: 2.0,
            min_inside: 0.5,
            ncc_fits_box: false,
            window_fits_box: false,
            max_fb_median: None,
            max_zoom: None,
            search_margin: None,
            anchored_scale: false,
            ncc_min_samples: None,
            reanchor: None,
            fallback_levels: None,
            fallback_window_radius: None,
            redetect: None,
            template_update: None,
            min_found: None,
        }
    }

    /// Levels of the pyramids built for each frame: enough for the fallback
    /// search.
    fn pyramid_levels(&self) -> usize {
        self.flow.levels.max(self.fallback_levels.unwrap_or(0))
    }
}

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

    /// `bbox`'s content on `pyramid`'s frame, [`TEMPLATE_SIDE`] samples per
    /// side at the centres of equal cells, into `out`; `offset` moves the
    /// samples by that many cells.
    fn sample_box(pyramid: &Pyramid, bbox: &BBox, offset: (i32, i32), out: &mut [f32]) {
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
    fn best_match(&mut self, found: &BBox, reach: f64) -> (f32, (i32, i32)) {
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
    fn moved_by_cells(found: &BBox, cells: (i32, i32)) -> BBox {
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
    fn reanchor(&mut self, found: BBox) -> BBox {
        let Some(reach) = self.params.reanchor else {
            return found;
        };
        match self.best_match(&found, reach) {
            (score, cells) if score >= REANCHOR_MIN_NCC => Self::moved_by_cells(&found, cells),
            _ => found,
        }
    }

    /// [`MedianFlowParams::redetect`]: the template's best match around
    /// `last`, the box on `self.prev`, if it is good enough and inside the
    /// frame.
    fn redetect(&mut self, last: &BBox) -> Option<BBox> {
        let least = self.params.redetect.filter(|_| self.params.reanchor.is_some())?;
        let (score, cells) = self.best_match(last, REDETECT_REACH);
        if score < least {
            return None;
        }
        let found = Self::moved_by_cells(last, cells);
        let (width, height) = self.next.frame_size();
        self.check_box(&found, width as f64, height as f64).ok()?;
        Some(found)
    }

    /// Blends `found`'s content on `self.next` into the template (see
    /// [`MedianFlowParams::template_update`]).
    fn update_template(&mut self, found: &BBox) {
        let (Some(_), Some(share)) = (self.params.reanchor, self.params.template_update) else {
            return;
        };
        Self::sample_box(&self.next, found, (0, 0), &mut self.candidate);
        for (kept, new) in self.template.iter_mut().zip(&self.candidate) {
            *kept += share * (new - *kept);
        }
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

/// Keeps, into `kept`, the points Lucas-Kanade found whose forward-backward
/// error is at most the found points' median and whose NCC is at least
/// theirs. As in OpenCV, the points it did not find (flat windows, flows out
/// of the frame) take no part in either median. Returns the median
/// forward-backward error (NaN when no point was found).
fn keep_consistent(points: &[Tracked], values: &mut Vec<f32>, kept: &mut Vec<usize>) -> f32 {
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

/// The median ratio of pairwise distances between the `kept` points after
/// and before the step: the box's scale change. With `anchored`, distances
/// are between the points' anchors, each moved by its point's flow.
fn median_scale(points: &[Tracked], kept: &[usize], values: &mut Vec<f32>, anchored: bool) -> f32 {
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
fn median_of(buf: &mut Vec<f32>, values: impl Iterator<Item = f32>) -> f32 {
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
fn median(values: &mut [f32]) -> f32 {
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
fn ncc(a: &[f32], b: &[f32]) -> f32 {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::track::test_frames::{patch_by_edge, textured, textured_disc};
    use image::Rgb;

    const W: u32 = 200;
    const H: u32 = 150;

    fn start(params: MedianFlowParams, target: BBox) -> MedianFlow {
        let mut tracker = MedianFlow::new(params);
        tracker.init(&textured(W, H, 0.0, 0.0, 1.0), target).unwrap();
        tracker
    }

    #[test]
    fn search_spans_are_widened_to_what_the_pyramid_needs() {
        // Wide enough: unchanged, whole pixels.
        assert_eq!(span(10.4, 200.2, 100, 720), (10, 191));
        // Cut by the frame's top edge and too short: widened downwards.
        assert_eq!(span(-80.0, 141.0, 176, 720), (0, 176));
        // Too short in the middle: widened on both sides.
        assert_eq!(span(300.0, 340.0, 100, 720), (270, 100));
        // At the far edge: moved inside; never more than the frame.
        assert_eq!(span(700.0, 800.0, 100, 720), (620, 100));
        assert_eq!(span(10.0, 20.0, 1000, 720), (0, 720));
    }

    #[test]
    fn follows_a_translation() {
        let target = BBox::new(70.0, 50.0, 40.0, 30.0);
        let mut tracker = start(MedianFlowParams::default(), target);
        for step in 1..=4 {
            let (dx, dy) = (2.5 * step as f64, -1.5 * step as f64);
            let got = tracker.update(&textured(W, H, dx, dy, 1.0)).unwrap();
            let want = BBox::new(target.x + dx, target.y + dy, target.w, target.h);
            assert!(got.is_close(&want, 0.3), "step {step}: {got:?} vs {want:?}");
        }
    }

    #[test]
    fn drift_correction_moves_a_box_back_onto_its_template() {
        // A box one template cell off the target on an unchanged frame comes
        // back; with the correction off, or against a flat frame, it stays.
        let target = BBox::new(60.0, 40.0, 48.0, 32.0);
        let frame = textured(W, H, 0.0, 0.0, 1.0);
        let cell = (target.w / TEMPLATE_SIDE as f64, target.h / TEMPLATE_SIDE as f64);
        let drifted = BBox::new(target.x + cell.0, target.y - cell.1, target.w, target.h);
        let corrected = |params: MedianFlowParams, next: &RgbImage| {
            let mut tracker = start(params, target);
            let region = tracker.search_region(next, &drifted);
            tracker
                .next
                .build(next, region, params.flow.levels, params.flow.min_level_side());
            tracker.reanchor(drifted)
        };
        let on = MedianFlowParams::default();
        assert!(corrected(on, &frame).is_close(&target, 1e-6));
        let off = MedianFlowParams { reanchor: None, ..on };
        assert_eq!(corrected(off, &frame), drifted);
        let flat = RgbImage::from_pixel(W, H, Rgb([128; 3]));
        assert_eq!(corrected(on, &flat), drifted);
    }

    #[test]
    fn the_template_takes_its_share_of_each_new_look() {
        // Blending a flat grey look into the start template moves each
        // sample that share of the way to grey; without updates it stays.
        let target = BBox::new(60.0, 40.0, 48.0, 32.0);
        let flat = RgbImage::from_pixel(W, H, Rgb([128; 3]));
        let blended = |template_update| {
            let params = MedianFlowParams {
                template_update,
                ..MedianFlowParams::default()
            };
            let mut tracker = start(params, target);
            let start_template = tracker.template.clone();
            let region = tracker.search_region(&flat, &target);
            tracker
                .next
                .build(&flat, region, params.flow.levels, params.flow.min_level_side());
            tracker.update_template(&target);
            (start_template, tracker.template)
        };
        let (start_template, half) = blended(Some(0.5));
        assert!(start_template.iter().any(|&t| (t - 128.0).abs() > 10.0));
        for (t, h) in start_template.iter().zip(&half) {
            assert!((h - (t + 128.0) / 2.0).abs() < 1e-3, "{t} -> {h}");
        }
        let (start_template, kept) = blended(None);
        assert_eq!(kept, start_template);
    }

    #[test]
    fn follows_a_scale_change() {
        let target = BBox::from_center(100.0, 75.0, 50.0, 40.0);
        let mut tracker = start(MedianFlowParams::default(), target);
        let got = tracker.update(&textured(W, H, 0.0, 0.0, 1.1)).unwrap();
        let want = BBox::from_center(100.0, 75.0, 55.0, 44.0);
        assert!(
            (got.w - want.w).abs() < 0.25 && (got.h - want.h).abs() < 0.25,
            "{got:?} vs {want:?}"
        );
        // Under a zoom the points' shifts spread over +-2.2 px here; the
        // median of those the filters keep may sit a fraction of that off.
        let ((x, y), (wx, wy)) = (got.center(), want.center());
        assert!((x - wx).hypot(y - wy) < 1.0, "{got:?} vs {want:?}");
    }

    #[test]
    fn a_zoom_beyond_the_limit_is_a_failure() {
        let target = BBox::from_center(100.0, 75.0, 50.0, 40.0);
        let params = MedianFlowParams {
            max_zoom: Some(1.05),
            redetect: None,
            ..MedianFlowParams::default()
        };
        let mut tracker = start(params, target);
        match tracker.update(&textured(W, H, 0.0, 0.0, 1.1)) {
            Err(TrackFailure::Zoom { ratio }) => assert!((ratio - 1.1).abs() < 0.02, "{ratio}"),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn anchors_keep_a_small_target_s_scale() {
        // A 20 px textured disc on a flat background grows by 6%: the outer
        // grid points' windows see only the disc's inside.
        let target = BBox::from_center(100.0, 75.0, 20.0, 20.0);
        let scale_error = |anchored_scale| {
            let mut tracker = MedianFlow::new(MedianFlowParams {
                anchored_scale,
                flow: LucasKanadeParams {
                    // The wide window everywhere: its flows lean furthest.
                    finest_window_radius: None,
                    ..MedianFlowParams::default().flow
                },
                ..MedianFlowParams::default()
            });
            tracker.init(&textured_disc(W, H, 10.0, 1.0), target).unwrap();
            let got = tracker.update(&textured_disc(W, H, 10.0, 1.06)).unwrap();
            (got.w / target.w / 1.06 - 1.0).abs()
        };
        let (anchored, grid) = (scale_error(true), scale_error(false));
        assert!(
            anchored < 0.015 && anchored < grid / 2.0,
            "anchored {anchored}, grid {grid}"
        );
    }

    #[test]
    fn fails_on_a_blank_frame_and_keeps_the_last_good_state() {
        let target = BBox::new(70.0, 50.0, 40.0, 30.0);
        let mut tracker = start(MedianFlowParams::default(), target);
        let blank = RgbImage::from_pixel(W, H, Rgb([128; 3]));
        // Flow into a flat frame goes nowhere coherent.
        let failure = tracker.update(&blank);
        assert!(
            matches!(
                failure,
                Err(TrackFailure::Residual { .. } | TrackFailure::NoPoints | TrackFailure::Zoom { .. })
            ),
            "{failure:?}"
        );
        let got = tracker.update(&textured(W, H, 1.0, 0.0, 1.0)).unwrap();
        assert!(got.is_close(&BBox::new(71.0, 50.0, 40.0, 30.0), 0.3), "{got:?}");
    }

    #[test]
    fn fails_on_a_jump_to_unrelated_content() {
        let target = BBox::new(70.0, 50.0, 40.0, 30.0);
        let mut tracker = start(MedianFlowParams::default(), target);
        // The same texture, scrambled: every point finds some match, none agree.
        let jumped = textured(W, H, 0.0, 0.0, 1.0);
        let jumped = RgbImage::from_fn(W, H, |x, y| {
            *jumped.get_pixel((x * 7 + y * 13) % W, (y * 11 + x * 3) % H)
        });
        assert!(matches!(
            tracker.update(&jumped),
            Err(TrackFailure::Residual { .. }
                | TrackFailure::NoPoints
                | TrackFailure::LeftFrame
                | TrackFailure::Zoom { .. })
        ));
    }

    #[test]
    fn the_fallback_search_follows_a_jump_beyond_the_usual_reach() {
        // One level reaches a few pixels; a jump of 24-28 px scatters its
        // points (a failure, here a zoom beyond a tight limit), and the
        // four-level second search follows.
        let target = BBox::new(70.0, 50.0, 40.0, 30.0);
        let mut params = MedianFlowParams {
            fallback_levels: None,
            max_zoom: Some(1.2),
            redetect: None,
            ..MedianFlowParams::default()
        };
        params.flow.levels = 1;
        for dx in [24.0, 28.0] {
            let jumped = textured(W, H, dx, -dx / 2.0, 1.0);
            let failure = start(params, target).update(&jumped);
            assert!(failure.is_err(), "{dx}: {failure:?}");
            let with_fallback = MedianFlowParams {
                fallback_levels: Some(4),
                ..params
            };
            let got = start(with_fallback, target).update(&jumped).unwrap();
            let want = BBox::new(target.x + dx, target.y - dx / 2.0, target.w, target.h);
            assert!(got.is_close(&want, 0.3), "{dx}: {got:?} vs {want:?}");
        }
    }

    #[test]
    fn a_sparse_step_waits_for_the_fallback_search() {
        // A textured patch on flat tones jumps 40 px: one level's windows
        // find 47 of the 100 points, on the wrong places (the box lands
        // 23 px off). Asking for half the points, that step waits for the
        // two-level search, which follows the jump; with no fallback it is
        // still taken rather than failing.
        let patch = [100.0, 60.0, 30.0, 20.0];
        let target = BBox::new(patch[0], patch[1], patch[2], patch[3]);
        let k = 40.0;
        let want = BBox::new(target.x - k, target.y + k / 2.0, target.w, target.h);
        let run = |min_found, fallback_levels| {
            let mut params = MedianFlowParams {
                fallback_levels,
                fallback_window_radius: None,
                redetect: None,
                min_found,
                ..MedianFlowParams::default()
            };
            params.flow.levels = 1;
            let mut tracker = MedianFlow::new(params);
            let frame = |dx, dy| patch_by_edge(W, H, patch, 150.0, dx, dy);
            tracker.init(&frame(0.0, 0.0), target).unwrap();
            tracker.update(&frame(-k, k / 2.0)).unwrap()
        };
        let sparse = run(None, Some(2));
        assert!(!sparse.is_close(&want, 10.0), "{sparse:?}");
        let waited = run(Some(0.5), Some(2));
        assert!(waited.is_close(&want, 0.5), "{waited:?} vs {want:?}");
        assert_eq!(run(Some(0.5), None), run(None, None));
    }

    #[test]
    fn a_lost_step_is_redetected_by_the_template() {
        // One level without fallbacks cannot follow a jump of 12 px: the
        // step fails, and the template's best match within half a box side
        // is the jumped box (6 and 4 of its 2 px cells away).
        let target = BBox::new(70.0, 50.0, 32.0, 32.0);
        let mut params = MedianFlowParams {
            fallback_levels: None,
            fallback_window_radius: None,
            max_zoom: Some(1.2),
            redetect: None,
            ..MedianFlowParams::default()
        };
        params.flow.levels = 1;
        let jumped = textured(W, H, 12.0, -8.0, 1.0);
        let lost = start(params, target).update(&jumped);
        assert!(lost.as_ref().is_err_and(TrackFailure::is_flow), "{lost:?}");
        let redetecting = MedianFlowParams {
            redetect: Some(REDETECT_MIN_NCC),
            ..params
        };
        let got = start(redetecting, target).update(&jumped).unwrap();
        let want = BBox::new(target.x + 12.0, target.y - 8.0, target.w, target.h);
        assert!(got.is_close(&want, 0.01), "{got:?} vs {want:?}");
        // A blank frame matches nothing.
        let blank = RgbImage::from_pixel(W, H, image::Rgb([90, 90, 90]));
        assert!(start(redetecting, target).update(&blank).is_err());
    }

    #[test]
    fn narrow_windows_follow_a_jump_the_wide_ones_lose() {
        // A textured target at the frame's right edge, on a scene of two
        // flat tones, and the camera jumps: the 9x9 windows' searches
        // scatter (a zoom or residual failure on five and six levels), the 3x3 windows
        // find the jump.
        let patch = [170.0, 60.0, 30.0, 14.0];
        let target = BBox::new(patch[0], patch[1], patch[2], patch[3]);
        let wide_only = MedianFlowParams {
            fallback_window_radius: None,
            redetect: None,
            ..MedianFlowParams::default()
        };
        for k in [10.0, 40.0] {
            let run = |params| {
                let mut tracker = MedianFlow::new(params);
                tracker
                    .init(&patch_by_edge(W, H, patch, 230.0, 0.0, 0.0), target)
                    .unwrap();
                tracker.update(&patch_by_edge(W, H, patch, 230.0, -k, k / 2.0))
            };
            let lost = run(wide_only);
            assert!(lost.as_ref().is_err_and(TrackFailure::is_flow), "{k}: {lost:?}");
            let got = run(MedianFlowParams::default()).unwrap();
            let want = BBox::new(target.x - k, target.y + k / 2.0, target.w, target.h);
            assert!(got.is_close(&want, 1.0), "{k}: {got:?} vs {want:?}");
        }
    }

    #[test]
    fn residual_threshold_decides_failure() {
        // A 1.25x zoom about the box's centre moves each point away from the
        // median (nearly zero) shift by a quarter of its distance from the
        // centre: a median residual of a few pixels, above a 2 px threshold
        // and below a 30 px one.
        let target = BBox::from_center(W as f64 / 2.0, H as f64 / 2.0, 80.0, 60.0);
        let zoomed = textured(W, H, 0.0, 0.0, 1.25);
        let with_limit = |max_residual| MedianFlowParams {
            max_residual,
            ..MedianFlowParams::opencv()
        };
        let strict = start(with_limit(2.0), target).update(&zoomed);
        assert!(
            matches!(strict, Err(TrackFailure::Residual { median_px }) if median_px > 2.0),
            "{strict:?}"
        );
        assert!(start(with_limit(30.0), target).update(&zoomed).is_ok());
    }

    #[test]
    fn box_checks_refuse_degenerate_and_outside_boxes() {
        let mut tracker = MedianFlow::new(MedianFlowParams::default());
        let frame = textured(W, H, 0.0, 0.0, 1.0);
        assert_eq!(
            tracker.init(&frame, BBox::new(10.0, 10.0, 1.0, 30.0)),
            Err(TrackFailure::Degenerate)
        );
        assert_eq!(
            tracker.init(&frame, BBox::new(190.0, 10.0, 40.0, 30.0)),
            Err(TrackFailure::LeftFrame)
        );
        assert_eq!(tracker.update(&frame), Err(TrackFailure::NotInitialised));
        tracker.init(&frame, BBox::new(10.0, 10.0, 40.0, 30.0)).unwrap();
        assert!(matches!(
            tracker.update(&RgbImage::new(10, 10)),
            Err(TrackFailure::FrameSize { .. })
        ));
    }

    #[test]
    fn forward_backward_predictor_fails_before_the_vote() {
        let target = BBox::new(70.0, 50.0, 40.0, 30.0);
        let params = MedianFlowParams {
            max_fb_median: Some(0.5),
            ..MedianFlowParams::default()
        };
        assert!(start(params, target)
            .update(&textured(W, H, 2.0, 1.0, 1.0))
            .is_ok());
        let frame = textured(W, H, 0.0, 0.0, 1.0);
        let scrambled = RgbImage::from_fn(W, H, |x, y| {
            *frame.get_pixel((x * 7 + y * 13) % W, (y * 11 + x * 3) % H)
        });
        let failure = start(params, target).update(&scrambled);
        assert!(
            matches!(failure, Err(TrackFailure::Unreliable { fb_median }) if fb_median > 0.5),
            "{failure:?}"
        );
    }

    #[test]
    fn a_search_region_tracks_like_the_whole_frame() {
        let (w, h) = (400, 300);
        let target = BBox::new(150.0, 120.0, 24.0, 20.0);
        let regional = MedianFlowParams {
            search_margin: Some(0.5),
            ..MedianFlowParams::default()
        };
        let frames: Vec<_> = (0..3)
            .map(|k| textured(w, h, 3.0 * k as f64, 2.0 * k as f64, 1.0))
            .collect();
        let whole = MedianFlowParams {
            search_margin: None,
            ..regional
        };
        let boxes: Vec<_> = [whole, regional]
            .into_iter()
            .map(|params| {
                let mut tracker = MedianFlow::new(params);
                tracker.init(&frames[0], target).unwrap();
                [
                    tracker.update(&frames[1]).unwrap(),
                    tracker.update(&frames[2]).unwrap(),
                ]
            })
            .collect();
        assert!(
            boxes[1].iter().zip(&boxes[0]).all(|(a, b)| a.is_close(b, 0.05)),
            "{boxes:?}"
        );
        assert!(
            boxes[1][1].is_close(&BBox::new(156.0, 124.0, 24.0, 20.0), 0.3),
            "{boxes:?}"
        );
    }

    #[test]
    fn the_thread_count_does_not_change_the_result() {
        // A zoom and a shift, then a frame the points cannot follow: the same
        // boxes and failure from one thread as from three.
        let target = BBox::new(60.0, 40.0, 50.0, 40.0);
        let frames = [
            textured(W, H, 2.0, -1.0, 1.05),
            textured(W, H, 4.5, -2.0, 1.1),
            RgbImage::from_pixel(W, H, Rgb([128; 3])),
        ];
        let run = |threads| {
            let mut tracker = MedianFlow::with_threads(MedianFlowParams::default(), threads);
            assert_eq!(tracker.threads(), threads);
            tracker.init(&textured(W, H, 0.0, 0.0, 1.0), target).unwrap();
            frames.iter().map(|f| tracker.update(f)).collect::<Vec<_>>()
        };
        let one = run(1);
        assert!(one[0].is_ok() && one[1].is_ok() && one[2].is_err(), "{one:?}");
        assert_eq!(run(3), one);
    }

    #[test]
    fn points_flow_did_not_find_take_no_part_in_the_filters() {
        // Three found points and two unfound ones with a perfect score: the
        // medians are the found points' (FB 0.5, NCC 0.8), so the unfound
        // ones would otherwise pull the FB median down to 0.1.
        let point = |found_forward, fb_error, ncc| Tracked {
            found_forward,
            fb_error,
            ncc,
            ..Tracked::default()
        };
        let points = [
            point(true, 0.1, 0.9),
            point(false, 0.0, 1.0),
            point(true, 0.5, 0.8),
            point(false, 0.0, 1.0),
            point(true, 0.9, 0.7),
        ];
        let (mut values, mut kept) = (Vec::new(), Vec::new());
        assert_eq!(keep_consistent(&points, &mut values, &mut kept), 0.5);
        assert_eq!(kept, [0, 2]);
        let unfound = [point(false, 0.0, 1.0)];
        assert!(keep_consistent(&unfound, &mut values, &mut kept).is_nan());
        assert!(kept.is_empty());
    }

    #[test]
    fn median_averages_the_middle_pair() {
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&mut [4.0, 1.0, 3.0, 2.0]), 2.5);
    }
}
