//! Polylines walked by arc length: the routes of cars and people.

/// A polyline with its cumulative lengths.
#[derive(Clone, Debug)]
pub struct Path {
    points: Vec<[f64; 2]>,
    lengths: Vec<f64>,
}

impl Path {
    /// A path through `points` with every corner replaced by a quadratic
    /// curve starting `radius` metres before it (less on short segments).
    ///
    /// # Panics
    /// With fewer than two points (a programming error in the planner).
    pub fn rounded(points: &[[f64; 2]], radius: f64) -> Self {
        assert!(points.len() >= 2, "a path needs two points");
        let mut out = vec![points[0]];
        for w in points.windows(3) {
            let (a, b, c) = (w[0], w[1], w[2]);
            let r = radius.min(dist(a, b) / 2.0).min(dist(b, c) / 2.0);
            let p0 = towards(b, a, r);
            let p2 = towards(b, c, r);
            for k in 0..=8 {
                let t = k as f64 / 8.0;
                let q = |i: usize| (1.0 - t).powi(2) * p0[i] + 2.0 * t * (1.0 - t) * b[i] + t * t * p2[i];
                out.push([q(0), q(1)]);
            }
        }
        out.push(points[points.len() - 1]);
        out.dedup_by(|a, b| dist(*a, *b) < 1e-9);
        let mut lengths = vec![0.0];
        for w in out.windows(2) {
            lengths.push(lengths.last().unwrap() + dist(w[0], w[1]));
        }
        Self { points: out, lengths }
    }

    /// Total length, metres.
    pub fn length(&self) -> f64 {
        *self.lengths.last().unwrap()
    }

    /// The point `s` metres along (clamped to the ends).
    pub fn at(&self, s: f64) -> [f64; 2] {
        let s = s.clamp(0.0, self.length());
        let i = self
            .lengths
            .partition_point(|&l| l <= s)
            .clamp(1, self.points.len() - 1);
        let (l0, l1) = (self.lengths[i - 1], self.lengths[i]);
        let t = if l1 > l0 { (s - l0) / (l1 - l0) } else { 0.0 };
        let (a, b) = (self.points[i - 1], self.points[i]);
        [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t]
    }

    /// The direction of travel at `s`, radians from east towards south,
    /// smoothed over a metre either side.
    pub fn heading(&self, s: f64) -> f64 {
        let (a, b) = (self.at(s - 1.0), self.at(s + 1.0));
        (b[1] - a[1]).atan2(b[0] - a[0])
    }

    /// How much the path turns between `s` and `s + ahead`, radians.
    pub fn turn_ahead(&self, s: f64, ahead: f64) -> f64 {
        let d = self.heading(s + ahead) - self.heading(s);
        d.sin().atan2(d.cos()).abs()
    }
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

fn towards(from: [f64; 2], to: [f64; 2], d: f64) -> [f64; 2] {
    let l = dist(from, to).max(1e-9);
    [
        from[0] + (to[0] - from[0]) * d / l,
        from[1] + (to[1] - from[1]) * d / l,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rounded_corner_path_is_continuous_and_turns() {
        let p = Path::rounded(&[[0.0, 0.0], [20.0, 0.0], [20.0, 20.0]], 5.0);
        assert!(p.length() < 40.0 && p.length() > 37.0);
        assert_eq!(p.at(0.0), [0.0, 0.0]);
        assert!((p.heading(2.0)).abs() < 1e-9);
        assert!((p.heading(p.length() - 2.0) - std::f64::consts::FRAC_PI_2).abs() < 1e-9);
        assert!(p.turn_ahead(10.0, 20.0) > 1.5);
    }
}
