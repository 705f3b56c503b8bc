//! Median Flow's settings: OpenCV's, and this project's additions with the
//! defaults measured on the rendered scenarios.

#[cfg(doc)]
use super::super::lucas_kanade::LucasKanade;
use super::super::lucas_kanade::LucasKanadeParams;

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
    /// OpenCV's settings changed where that cut the scripted user's clicks
    /// on the rendered scenarios, each measured taken out alone (the
    /// figures are in `docs/decisions/tracker.md`): wider flow windows,
    /// since OpenCV's 3x3 drifts on low texture, narrowed on the finest
    /// level where a wide window averages the target with its background;
    /// NCC patches fitted to small boxes and compared at half resolution;
    /// a search area around the box rather than the whole frame, which
    /// costs the same for a small target as for a large one; the scale
    /// measured between the flows' anchors, so small targets keep their
    /// size through zooms; a failure on an implausible zoom, so that no
    /// absurd box reaches training; a drift correction towards a template
    /// that follows the target's look; a second search over six levels and
    /// a last one with narrow windows for the sudden jumps five levels
    /// cannot follow; a re-detection by the template when every search
    /// fails; coarse levels searched once per cell, since a small target's
    /// points solve nearly the same problem there; and a step on too few
    /// points deferred to the fallback searches, since a few survivors'
    /// medians are those of whatever they landed on.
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
    pub(super) fn pyramid_levels(&self) -> usize {
        self.flow.levels.max(self.fallback_levels.unwrap_or(0))
    }
}
