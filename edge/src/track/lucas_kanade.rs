//! Pyramidal Lucas-Kanade optical flow (Bouguet's formulation, as OpenCV's
//! `calcOpticalFlowPyrLK`) for a sparse set of points.

use super::pyramid::Pyramid;

/// A point in sample coordinates (see [`super::pyramid`]).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Point {
    /// Horizontal position.
    pub x: f32,
    /// Vertical position.
    pub y: f32,
}

impl Point {
    /// The point `(x, y)`.
    pub const fn new(x: f32, y: f32) -> Self {
        Self { x, y }
    }

    /// Euclidean distance to `other`.
    pub fn distance(self, other: Point) -> f32 {
        (self.x - other.x).hypot(self.y - other.y)
    }
}

/// Where [`LucasKanade::track`] took one point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Flow {
    /// The point's position in the next frame.
    pub to: Point,
    /// Whether the window was textured enough, the search never left the
    /// finest level's image, and `to` lies in the frame.
    pub found: bool,
    /// Where the point's flow belongs (the point itself when its window was
    /// flat; see [`LucasKanade::track`]).
    pub anchor: Point,
}

/// Settings of the flow search.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LucasKanadeParams {
    /// Half the side of the square integration window (1 is OpenCV Median
    /// Flow's 3x3 window).
    pub window_radius: usize,
    /// Pyramid levels searched, the finest included (6 is OpenCV's
    /// `maxLevel = 5`).
    pub levels: usize,
    /// Most Gauss-Newton steps per level.
    pub max_iterations: usize,
    /// A level stops once a step is shorter than this (pixels at that level).
    pub epsilon: f32,
    /// Smallest eigenvalue of the window's structure tensor, per pixel, in
    /// grey levels squared per pixel squared; below it the window has too
    /// little texture to track (OpenCV's `minEigThreshold = 1e-4` in its own
    /// fixed-point units is about 0.1 here).
    pub min_eigenvalue: f32,
    /// Half side of the window on the finest level, if smaller than
    /// `window_radius`: the wide window finds the basin on the coarse
    /// levels, the narrow one then places the point without averaging the
    /// flow over a wide neighbourhood.
    pub finest_window_radius: Option<usize>,
    /// Side, in samples of each level, of the cells in which points share
    /// their coarse levels' search: above the finest level every point of a
    /// cell takes the displacement found for the cell's centre (see
    /// [`CoarseMemo`]). On a coarse level the points of a small target lie
    /// a fraction of a sample apart, and their windows nearly coincide.
    /// Only with windows of `window_radius`: narrower ones (see
    /// [`LucasKanade::set_window_radius`]) search every point on its own.
    /// `None`: every point searches every level (OpenCV).
    pub coarse_cell: Option<f32>,
}

impl LucasKanadeParams {
    /// The smallest pyramid level side the solver can use.
    pub fn min_level_side(&self) -> usize {
        2 * self.window_radius + 3
    }
}

impl Default for LucasKanadeParams {
    fn default() -> Self {
        Self {
            window_radius: 1,
            levels: 6,
            max_iterations: 20,
            epsilon: 0.3,
            min_eigenvalue: 0.1,
            finest_window_radius: None,
            coarse_cell: None,
        }
    }
}

/// The coarse levels' displacements found last, one per level, for
/// [`LucasKanadeParams::coarse_cell`]. A cell's displacement depends on the
/// cell alone (cells nest from level to level, and each level's search
/// starts from the cell's centre with the coarser cell's displacement), so
/// which point filled an entry does not matter and the results do not
/// depend on the order points come in. Valid for one pair of pyramids and
/// one set of search settings: [`CoarseMemo::clear`] between them.
#[derive(Clone, Debug, Default)]
pub struct CoarseMemo {
    /// Per level, the last cell searched and its displacement.
    entries: Vec<Option<((i32, i32), Point)>>,
}

impl CoarseMemo {
    /// Forgets every displacement.
    pub fn clear(&mut self) {
        self.entries.clear();
    }

    fn get(&self, level: usize, cell: (i32, i32)) -> Option<Point> {
        match self.entries.get(level) {
            Some(&Some((at, shift))) if at == cell => Some(shift),
            _ => None,
        }
    }

    fn put(&mut self, level: usize, cell: (i32, i32), shift: Point) {
        if self.entries.len() <= level {
            self.entries.resize(level + 1, None);
        }
        self.entries[level] = Some((cell, shift));
    }
}

/// The flow solver with its scratch buffers (one window each), so tracking
/// allocates nothing per point.
#[derive(Clone, Debug)]
pub struct LucasKanade {
    params: LucasKanadeParams,
    /// The window radius in use, at most `params.window_radius`.
    radius: usize,
    /// The pyramid levels searched now (`params.levels` unless
    /// [`LucasKanade::set_levels`] changed it).
    levels: usize,
    /// The previous frame's window with a one-pixel rim for the gradients.
    rim: Vec<f32>,
    template: Vec<f32>,
    grad_x: Vec<f32>,
    grad_y: Vec<f32>,
    /// The next frame's window, then its difference to the template.
    warped: Vec<f32>,
    /// Per window radius, each window pixel's column and row offsets from
    /// the centre.
    offsets: Vec<(Vec<f32>, Vec<f32>)>,
    /// The last refined window's anchor relative to its centre.
    lean: Point,
}

impl LucasKanade {
    /// A solver with `params`.
    pub fn new(params: LucasKanadeParams) -> Self {
        let side = 2 * params.window_radius + 1;
        Self {
            params,
            radius: params.window_radius,
            levels: params.levels,
            rim: vec![0.0; (side + 2) * (side + 2)],
            template: vec![0.0; side * side],
            grad_x: vec![0.0; side * side],
            grad_y: vec![0.0; side * side],
            warped: vec![0.0; side * side],
            offsets: (0..=params.window_radius).map(offsets).collect(),
            lean: Point::default(),
        }
    }

    /// Uses a window of half side `radius` (at least 1, at most the
    /// configured one) from now on.
    pub fn set_window_radius(&mut self, radius: usize) {
        self.radius = radius.clamp(1, self.params.window_radius.max(1));
    }

    /// Searches up to `levels` pyramid levels (at least 1) from now on.
    pub fn set_levels(&mut self, levels: usize) {
        self.levels = levels.max(1);
    }

    /// Follows `p` (frame sample coordinates) from `prev` into `next`,
    /// starting the search at `p` itself. `memo` holds the coarse levels'
    /// shared searches of earlier points between the same two pyramids.
    ///
    /// A window's flow is that of its texture, which need not be centred on
    /// the point: [`Flow::anchor`] is where a linear motion field
    /// (translation plus scale) has the displacement the solver found. Scale
    /// is best measured between anchors, as the points of a small target on
    /// a flat background all lean towards the target's texture.
    pub fn track(&mut self, prev: &Pyramid, next: &Pyramid, p: Point, memo: &mut CoarseMemo) -> Flow {
        // Level 0 always exists once built, so at least one level runs.
        let levels = self
            .levels
            .min(prev.levels().len())
            .min(next.levels().len())
            .max(1);
        let (width, height) = next.frame_size();
        let (prev_x, prev_y) = prev.origin();
        let (next_x, next_y) = next.origin();
        let top = (1u32 << (levels - 1)) as f32;
        let mut flow = Flow {
            to: p,
            found: true,
            anchor: p,
        };
        // Narrower windows than configured (a last search's) each search on
        // their own: they are there to find the few points the wide ones miss.
        let shared = self
            .params
            .coarse_cell
            .filter(|_| self.radius == self.params.window_radius);
        // The search's start on the finest level, in `next`'s coordinates.
        let mut guess = if let Some(side) = shared {
            // Displacements rather than positions, so that a cell's search
            // depends on the cell alone, to the last bit.
            let mut shift = Point::new((prev_x - next_x) / top, (prev_y - next_y) / top);
            for level in (1..levels).rev() {
                let scale = (1u32 << level) as f32;
                let at = Point::new((p.x - prev_x) / scale, (p.y - prev_y) / scale);
                shift = self.search_cell(prev, next, level, side, at, shift, memo);
                shift = Point::new(shift.x * 2.0, shift.y * 2.0);
            }
            Point::new(p.x - prev_x + shift.x, p.y - prev_y + shift.y)
        } else {
            // Each pyramid in its own level coordinates.
            let mut guess = Point::new((p.x - next_x) / top, (p.y - next_y) / top);
            for level in (1..levels).rev() {
                let scale = (1u32 << level) as f32;
                let at = Point::new((p.x - prev_x) / scale, (p.y - prev_y) / scale);
                self.refine(prev, next, level, at, &mut guess);
                guess = Point::new(guess.x * 2.0, guess.y * 2.0);
            }
            guess
        };
        let radius = self.radius;
        if let Some(fine) = self.params.finest_window_radius {
            self.radius = fine.clamp(1, radius);
        }
        let at = Point::new(p.x - prev_x, p.y - prev_y);
        flow.found = self.refine(prev, next, 0, at, &mut guess) == Refined::Matched;
        self.radius = radius;
        if flow.found {
            flow.anchor = Point::new(p.x + self.lean.x, p.y + self.lean.y);
        }
        flow.to = Point::new(guess.x + next_x, guess.y + next_y);
        let inside = flow.to.x >= -0.5
            && flow.to.y >= -0.5
            && flow.to.x <= width as f32 - 0.5
            && flow.to.y <= height as f32 - 0.5;
        flow.found &= inside;
        flow
    }

    /// The displacement on `level` of a point at `at` (level coordinates)
    /// that arrives with the coarser levels' displacement `shift`: that of
    /// the search from its cell's centre, taken from `memo` when the last
    /// point on this level was in the same cell.
    #[allow(clippy::too_many_arguments)]
    fn search_cell(
        &mut self,
        prev: &Pyramid,
        next: &Pyramid,
        level: usize,
        side: f32,
        at: Point,
        shift: Point,
        memo: &mut CoarseMemo,
    ) -> Point {
        // `as` saturates, so NaN or huge coordinates make a cell of their own.
        let cell = ((at.x / side).floor() as i32, (at.y / side).floor() as i32);
        memo.get(level, cell).unwrap_or_else(|| {
            let centre = Point::new((cell.0 as f32 + 0.5) * side, (cell.1 as f32 + 0.5) * side);
            let mut moved = Point::new(centre.x + shift.x, centre.y + shift.y);
            self.refine(prev, next, level, centre, &mut moved);
            let found = Point::new(moved.x - centre.x, moved.y - centre.y);
            memo.put(level, cell, found);
            found
        })
    }

    /// Gauss-Newton iterations at one level: moves `guess` (in `next`) so its
    /// window matches the window around `at` (in `prev`). Leaves `guess`
    /// alone when the window is too flat to solve, and where it was when its
    /// window left the level's image.
    fn refine(
        &mut self,
        prev: &Pyramid,
        next: &Pyramid,
        level: usize,
        at: Point,
        guess: &mut Point,
    ) -> Refined {
        let r = self.radius as f32;
        let side = 2 * self.radius + 1;
        let wide = side + 2;
        let n = side * side;
        prev.levels()[level].sample_grid(at.x - r - 1.0, at.y - r - 1.0, wide, wide, &mut self.rim);
        for row in 0..side {
            let up = &self.rim[row * wide..][..wide];
            let mid = &self.rim[(row + 1) * wide..][..wide];
            let down = &self.rim[(row + 2) * wide..][..wide];
            let k = row * side;
            let rows = self.template[k..k + side]
                .iter_mut()
                .zip(&mut self.grad_x[k..k + side])
                .zip(&mut self.grad_y[k..k + side]);
            for (col, ((t, gx), gy)) in rows.enumerate() {
                // Scharr derivative, normalised to grey levels per pixel.
                *gx = (3.0 * (up[col + 2] - up[col])
                    + 10.0 * (mid[col + 2] - mid[col])
                    + 3.0 * (down[col + 2] - down[col]))
                    / 32.0;
                *gy = (3.0 * (down[col] - up[col])
                    + 10.0 * (down[col + 1] - up[col + 1])
                    + 3.0 * (down[col + 2] - up[col + 2]))
                    / 32.0;
                *t = mid[col + 1];
            }
        }
        let (gx, gy) = (&self.grad_x[..n], &self.grad_y[..n]);
        let (gxx, gxy, gyy) = (dot(gx, gx), dot(gx, gy), dot(gy, gy));
        // Structure tensor times offset from the centre, for the anchor.
        let (ox, oy) = &self.offsets[self.radius];
        let mx = dot3(gx, gx, ox) + dot3(gx, gy, oy);
        let my = dot3(gx, gy, ox) + dot3(gy, gy, oy);
        let area = (side * side) as f32;
        let min_eig = (gxx + gyy - ((gxx - gyy).powi(2) + 4.0 * gxy * gxy).sqrt()) / (2.0 * area);
        let det = gxx * gyy - gxy * gxy;
        // NaN (a window sampled from non-finite coordinates) counts as flat.
        if min_eig.is_nan() || min_eig < self.params.min_eigenvalue || det <= f32::EPSILON {
            return Refined::Flat;
        }
        // Under a flow u0 + s (x - centre), the solution is u0 + s * lean.
        self.lean = Point::new((gyy * mx - gxy * my) / det, (gxx * my - gxy * mx) / det);
        let mut last_step = Point::default();
        let target = &next.levels()[level];
        let (width, height) = (target.width() as f32, target.height() as f32);
        for iteration in 0..self.params.max_iterations {
            // A window wholly past the image's edge sees only the replicated
            // border, which can pull it anywhere. As in OpenCV, the search
            // stops there, and on the finest level the point is lost.
            let (left, top) = ((guess.x - r).floor(), (guess.y - r).floor());
            let reach = side as f32;
            if left < -reach || top < -reach || left >= width || top >= height {
                return Refined::Left;
            }
            target.sample_grid(guess.x - r, guess.y - r, side, side, &mut self.warped);
            for (w, t) in self.warped[..n].iter_mut().zip(&self.template[..n]) {
                *w = t - *w;
            }
            let (bx, by) = (
                dot(&self.warped[..n], &self.grad_x[..n]),
                dot(&self.warped[..n], &self.grad_y[..n]),
            );
            let step = Point::new((gyy * bx - gxy * by) / det, (gxx * by - gxy * bx) / det);
            if !(step.x.is_finite() && step.y.is_finite()) {
                return Refined::Flat;
            }
            // Two opposite steps in a row: the search oscillates around the
            // optimum, which lies half-way.
            if iteration > 0 && (step.x + last_step.x).abs() < 0.01 && (step.y + last_step.y).abs() < 0.01 {
                guess.x -= last_step.x * 0.5;
                guess.y -= last_step.y * 0.5;
                break;
            }
            guess.x += step.x;
            guess.y += step.y;
            if step.x.hypot(step.y) <= self.params.epsilon {
                break;
            }
            last_step = step;
        }
        Refined::Matched
    }
}

/// How [`LucasKanade::refine`] ended on one level.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Refined {
    /// The windows matched, or the search ran out of iterations.
    Matched,
    /// The window had too little texture to solve.
    Flat,
    /// The search window left the image.
    Left,
}

/// The column and row offsets from the centre of each pixel of a window of
/// half side `radius`, row by row.
fn offsets(radius: usize) -> (Vec<f32>, Vec<f32>) {
    let side = 2 * radius + 1;
    let r = radius as f32;
    (0..side * side)
        .map(|k| ((k % side) as f32 - r, (k / side) as f32 - r))
        .unzip()
}

/// Lanes of the sums below: independent partial sums the compiler can keep
/// in one SIMD register (a single running float sum cannot be vectorised).
const LANES: usize = 8;

/// The dot product of `a` and `b`.
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut lanes = [0.0f32; LANES];
    let (a_chunks, b_chunks) = (a.chunks_exact(LANES), b.chunks_exact(LANES));
    let tail: f32 = a_chunks
        .remainder()
        .iter()
        .zip(b_chunks.remainder())
        .map(|(x, y)| x * y)
        .sum();
    for (a, b) in a_chunks.zip(b_chunks) {
        for i in 0..LANES {
            lanes[i] += a[i] * b[i];
        }
    }
    lanes.iter().sum::<f32>() + tail
}

/// The sum of `a[i] b[i] c[i]`.
fn dot3(a: &[f32], b: &[f32], c: &[f32]) -> f32 {
    let mut lanes = [0.0f32; LANES];
    let chunks = a
        .chunks_exact(LANES)
        .zip(b.chunks_exact(LANES))
        .zip(c.chunks_exact(LANES));
    for ((a, b), c) in chunks {
        for i in 0..LANES {
            lanes[i] += a[i] * b[i] * c[i];
        }
    }
    let done = a.len() / LANES * LANES;
    let tail: f32 = (a[done..].iter().zip(&b[done..]).zip(&c[done..]))
        .map(|((x, y), z)| x * y * z)
        .sum();
    lanes.iter().sum::<f32>() + tail
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::track::pyramid::Region;
    use crate::track::test_frames::textured;

    fn pyramid(frame: &image::RgbImage) -> Pyramid {
        let mut p = Pyramid::default();
        let (w, h) = frame.dimensions();
        p.build(frame, Region::whole(w as usize, h as usize), 6, 5);
        p
    }

    #[test]
    fn finds_a_known_shift_in_both_directions() {
        let (dx, dy) = (3.4f32, -2.2f32);
        let prev = pyramid(&textured(160, 120, 0.0, 0.0, 1.0));
        let next = pyramid(&textured(160, 120, dx as f64, dy as f64, 1.0));
        let from = [Point::new(60.0, 50.0), Point::new(100.0, 70.0)];
        let settings = [
            (None, None),
            (Some(1), None),
            (Some(2), Some(0.5)),
            (Some(2), Some(1.0)),
        ];
        for (finest_window_radius, coarse_cell) in settings {
            let mut lk = LucasKanade::new(LucasKanadeParams {
                window_radius: 4,
                epsilon: 0.01,
                finest_window_radius,
                coarse_cell,
                ..Default::default()
            });
            let mut memo = CoarseMemo::default();
            for p in from {
                let flow = lk.track(&prev, &next, p, &mut memo);
                let q = flow.to;
                assert!(
                    flow.found && (q.x - p.x - dx).abs() < 0.15 && (q.y - p.y - dy).abs() < 0.15,
                    "{finest_window_radius:?}, {coarse_cell:?}: {p:?} -> {flow:?}"
                );
            }
        }
    }

    #[test]
    fn shared_coarse_searches_do_not_depend_on_the_order_of_points() {
        let prev = pyramid(&textured(160, 120, 0.0, 0.0, 1.0));
        let next = pyramid(&textured(160, 120, 2.6, 1.3, 1.0));
        let params = LucasKanadeParams {
            window_radius: 4,
            levels: 5,
            finest_window_radius: Some(2),
            coarse_cell: Some(0.5),
            ..Default::default()
        };
        // A small target's grid: points 1.2 px apart share cells above level 1.
        let points: Vec<Point> = (0..100)
            .map(|k| Point::new(70.0 + 1.2 * (k % 10) as f32, 50.0 + 1.2 * (k / 10) as f32))
            .collect();
        // Each point's flow when the points come in `order` (indices, some twice).
        let run = |order: &[usize]| {
            let mut lk = LucasKanade::new(params);
            let mut memo = CoarseMemo::default();
            let mut flows = vec![None; points.len()];
            for &k in order {
                flows[k] = Some(lk.track(&prev, &next, points[k], &mut memo));
            }
            flows
        };
        let forwards: Vec<usize> = (0..points.len()).collect();
        let backwards: Vec<usize> = forwards.iter().rev().copied().collect();
        let jumping: Vec<usize> = forwards.iter().step_by(7).chain(&forwards).copied().collect();
        let in_order = run(&forwards);
        assert_eq!(in_order, run(&backwards));
        assert_eq!(in_order, run(&jumping));
        let in_order = points.iter().zip(in_order.iter().flatten());
        // Sharing is an approximation only of the coarse levels: every point still finds the shift.
        for (p, flow) in in_order {
            assert!(
                flow.found && (flow.to.x - p.x - 2.6).abs() < 0.2 && (flow.to.y - p.y - 1.3).abs() < 0.2,
                "{p:?} -> {flow:?}"
            );
        }
    }

    #[test]
    fn a_search_that_leaves_the_image_is_lost() {
        let frame = textured(160, 120, 0.0, 0.0, 1.0);
        let prev = pyramid(&frame);
        // The next pyramid covers only the frame's left quarter, so the
        // point's window lies wholly past its right edge. Searching on, the
        // replicated border pulled this point to x = 87, inside the frame.
        let mut next = Pyramid::default();
        let quarter = Region {
            x: 0,
            y: 0,
            w: 40,
            h: 120,
        };
        next.build(&frame, quarter, 1, 5);
        let mut lk = LucasKanade::new(LucasKanadeParams {
            window_radius: 4,
            levels: 1,
            ..Default::default()
        });
        let flow = lk.track(&prev, &next, Point::new(100.0, 60.0), &mut CoarseMemo::default());
        assert!(!flow.found, "{flow:?}");
    }

    #[test]
    fn flat_windows_are_not_found() {
        let flat = pyramid(&image::RgbImage::from_pixel(64, 64, image::Rgb([120; 3])));
        let p = Point::new(30.0, 30.0);
        let flow =
            LucasKanade::new(LucasKanadeParams::default()).track(&flat, &flat, p, &mut CoarseMemo::default());
        assert!(!flow.found);
        assert_eq!(flow.anchor, p);
    }
}
