//! The drone camera: a pinhole looking down at the ground plane, mapped to
//! the image by a homography.
//!
//! World coordinates are metres on the ground: `x` east, `y` south, so that a
//! camera with yaw 0 and no tilt sees the world like a map (image right =
//! east, image down = south). The camera frame is right-handed with its
//! optical axis pointing down.

/// A 3x3 matrix, row-major.
pub type Mat3 = [[f64; 3]; 3];

/// Where the drone is and how its camera points.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraPose {
    /// The ground point at the image centre, metres.
    pub look_at: [f64; 2],
    /// Height above the ground, metres.
    pub altitude: f64,
    /// Rotation of the image about the vertical, radians (0: image up = north).
    pub yaw: f64,
    /// Pitch away from nadir towards the image top, radians (0: straight down).
    pub tilt: f64,
}

/// A posed camera with its ground-to-image homography.
#[derive(Clone, Debug)]
pub struct Camera {
    to_image: Mat3,
    to_ground: Mat3,
    width: u32,
    height: u32,
}

/// Horizontal field of view of the drone camera.
pub const FIELD_OF_VIEW_DEG: f64 = 55.0;

impl Camera {
    /// The camera of `pose` for a `width x height` image.
    pub fn new(pose: &CameraPose, width: u32, height: u32) -> Self {
        let focal = width as f64 / (2.0 * (FIELD_OF_VIEW_DEG.to_radians() / 2.0).tan());
        let (sy, cy) = pose.yaw.sin_cos();
        let (st, ct) = pose.tilt.sin_cos();
        // Camera axes in world coordinates: x right, y down the image, z the optical axis.
        let x_axis = [cy, sy, 0.0];
        let y_flat = [-sy, cy, 0.0];
        let y_axis = [ct * y_flat[0], ct * y_flat[1], st];
        let z_axis = [-st * y_flat[0], -st * y_flat[1], ct];
        // The optical axis meets the ground `altitude * tan(tilt)` ahead of the drone.
        let ahead = pose.altitude * pose.tilt.tan();
        let centre = [
            pose.look_at[0] + ahead * y_flat[0],
            pose.look_at[1] + ahead * y_flat[1],
        ];
        let k = [
            [focal, 0.0, width as f64 / 2.0],
            [0.0, focal, height as f64 / 2.0],
            [0.0, 0.0, 1.0],
        ];
        let r = [x_axis, y_axis, z_axis];
        // A ground point (X, Y, 0) relative to the drone at height h (z down) is (X - cx, Y - cy, h).
        let m = [
            [1.0, 0.0, -centre[0]],
            [0.0, 1.0, -centre[1]],
            [0.0, 0.0, pose.altitude],
        ];
        let to_image = mul(&mul(&k, &r), &m);
        Self {
            to_ground: inverse(&to_image),
            to_image,
            width,
            height,
        }
    }

    /// Image size in pixels.
    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    /// The ground-to-image homography.
    pub fn to_image(&self) -> &Mat3 {
        &self.to_image
    }

    /// The image-to-ground homography.
    pub fn to_ground(&self) -> &Mat3 {
        &self.to_ground
    }

    /// The image position of ground point `x, y`, or `None` when it is behind
    /// the camera.
    pub fn project(&self, x: f64, y: f64) -> Option<(f64, f64)> {
        apply(&self.to_image, x, y)
    }

    /// The ground point seen at image position `u, v`, or `None` above the horizon.
    pub fn unproject(&self, u: f64, v: f64) -> Option<(f64, f64)> {
        apply(&self.to_ground, u, v)
    }

    /// Image pixels per ground metre around ground point `x, y` (the square
    /// root of the homography's local area scale).
    pub fn pixels_per_metre(&self, x: f64, y: f64) -> f64 {
        let h = &self.to_image;
        let w = h[2][0] * x + h[2][1] * y + h[2][2];
        (det(h) / (w * w * w)).abs().sqrt()
    }
}

/// `a * b`.
pub fn mul(a: &Mat3, b: &Mat3) -> Mat3 {
    std::array::from_fn(|i| std::array::from_fn(|j| (0..3).map(|k| a[i][k] * b[k][j]).sum()))
}

/// The projective image of `x, y` under `h`, `None` at or behind infinity.
pub fn apply(h: &Mat3, x: f64, y: f64) -> Option<(f64, f64)> {
    let w = h[2][0] * x + h[2][1] * y + h[2][2];
    (w > 1e-12).then(|| {
        (
            (h[0][0] * x + h[0][1] * y + h[0][2]) / w,
            (h[1][0] * x + h[1][1] * y + h[1][2]) / w,
        )
    })
}

fn det(m: &Mat3) -> f64 {
    m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
}

/// The inverse of `m`, scaled so that the last entry is positive (so that
/// `apply` accepts points in front of the camera).
pub fn inverse(m: &Mat3) -> Mat3 {
    let d = det(m);
    let c = |r0: usize, c0: usize, r1: usize, c1: usize| m[r0][c0] * m[r1][c1] - m[r0][c1] * m[r1][c0];
    let adj = [
        [c(1, 1, 2, 2), -c(0, 1, 2, 2), c(0, 1, 1, 2)],
        [-c(1, 0, 2, 2), c(0, 0, 2, 2), -c(0, 0, 1, 2)],
        [c(1, 0, 2, 1), -c(0, 0, 2, 1), c(0, 0, 1, 1)],
    ];
    let s = if adj[2][2] / d < 0.0 { -1.0 / d } else { 1.0 / d };
    adj.map(|row| row.map(|v| v * s))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(yaw: f64, tilt: f64) -> CameraPose {
        CameraPose {
            look_at: [100.0, 50.0],
            altitude: 80.0,
            yaw,
            tilt,
        }
    }

    #[test]
    fn look_at_point_is_the_image_centre_and_round_trips() {
        for (yaw, tilt) in [(0.0, 0.0), (0.7, 0.0), (-2.0, 0.3)] {
            let cam = Camera::new(&pose(yaw, tilt), 720, 720);
            let (u, v) = cam.project(100.0, 50.0).unwrap();
            assert!((u - 360.0).abs() < 1e-6 && (v - 360.0).abs() < 1e-6, "{u} {v}");
            let (x, y) = cam.unproject(12.0, 700.0).unwrap();
            let (u, v) = cam.project(x, y).unwrap();
            assert!((u - 12.0).abs() < 1e-6 && (v - 700.0).abs() < 1e-6);
        }
    }

    #[test]
    fn nadir_camera_sees_a_map_at_focal_over_altitude() {
        let cam = Camera::new(&pose(0.0, 0.0), 720, 720);
        let focal = 360.0 / (FIELD_OF_VIEW_DEG.to_radians() / 2.0).tan();
        let (u, v) = cam.project(110.0, 50.0).unwrap();
        assert!((u - 360.0 - 10.0 * focal / 80.0).abs() < 1e-6 && (v - 360.0).abs() < 1e-6);
        assert!((cam.pixels_per_metre(100.0, 50.0) - focal / 80.0).abs() < 1e-9);
        // Tilted: the image top sees farther, smaller ground.
        let tilted = Camera::new(&pose(0.0, 0.3), 720, 720);
        let (_, far) = tilted.unproject(360.0, 0.0).unwrap();
        let (_, near) = tilted.unproject(360.0, 720.0).unwrap();
        assert!(far < 50.0 && near > 50.0);
        assert!(tilted.pixels_per_metre(100.0, far) < tilted.pixels_per_metre(100.0, near));
    }
}
