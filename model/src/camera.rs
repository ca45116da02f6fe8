//! Pinhole camera with Brown–Conrady distortion, in OpenCV conventions: camera frame x right,
//! y down, z forward; `x_c = R x_w + t`; pixel (0, 0) is the centre of the top-left pixel, so
//! the image spans [-0.5, w - 0.5] × [-0.5, h - 0.5].
use nalgebra::{Matrix2x3, Matrix3, Point2, Point3, Vector3};
use serde::{Deserialize, Serialize};

/// Brown–Conrady coefficients in OpenCV order (k1, k2, p1, p2, k3).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Distortion {
    #[serde(default)]
    pub k1: f64,
    #[serde(default)]
    pub k2: f64,
    #[serde(default)]
    pub p1: f64,
    #[serde(default)]
    pub p2: f64,
    #[serde(default)]
    pub k3: f64,
}

impl Distortion {
    /// Maps undistorted normalised coordinates to distorted ones.
    pub fn apply(&self, x: f64, y: f64) -> (f64, f64) {
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        let xd = x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x);
        let yd = y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y;
        (xd, yd)
    }

    /// Jacobian of [`Distortion::apply`] with respect to (x, y).
    pub fn jacobian(&self, x: f64, y: f64) -> [[f64; 2]; 2] {
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        // d radial / d r2
        let dr = self.k1 + r2 * (2.0 * self.k2 + 3.0 * r2 * self.k3);
        let dxd_dx = radial + x * dr * 2.0 * x + 2.0 * self.p1 * y + self.p2 * 6.0 * x;
        let dxd_dy = x * dr * 2.0 * y + 2.0 * self.p1 * x + self.p2 * 2.0 * y;
        let dyd_dx = y * dr * 2.0 * x + self.p1 * 2.0 * x + 2.0 * self.p2 * y;
        let dyd_dy = radial + y * dr * 2.0 * y + self.p1 * 6.0 * y + 2.0 * self.p2 * x;
        [[dxd_dx, dxd_dy], [dyd_dx, dyd_dy]]
    }

    /// True where the radial model is still monotonic in r, i.e. a point there cannot fold
    /// back into the image from outside the lens's valid field.
    pub fn is_monotonic_at(&self, r2: f64) -> bool {
        1.0 + r2 * (3.0 * self.k1 + r2 * (5.0 * self.k2 + 7.0 * r2 * self.k3)) > 0.0
    }

    pub fn is_zero(&self) -> bool {
        *self == Distortion::default()
    }
}

/// One calibrated camera.
#[derive(Clone, Debug, PartialEq)]
pub struct Camera {
    pub name: String,
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub distortion: Distortion,
    /// World-to-camera rotation (OpenCV `R`).
    pub rotation: Matrix3<f64>,
    /// World-to-camera translation (OpenCV `t`).
    pub translation: Vector3<f64>,
}

impl Camera {
    /// A camera at `position` looking at `target`, image `width`×`height`, horizontal field of
    /// view `hfov` (radians), square pixels, principal point at the image centre.
    pub fn look_at(
        name: impl Into<String>,
        position: Point3<f64>,
        target: Point3<f64>,
        width: u32,
        height: u32,
        hfov: f64,
    ) -> Camera {
        let forward = (target - position).normalize();
        let up = Vector3::z();
        // Straight down or up: any right vector will do.
        let right = match forward.cross(&up).try_normalize(1e-9) {
            Some(r) => r,
            None => Vector3::x(),
        };
        let down = forward.cross(&right);
        let rotation = Matrix3::from_rows(&[right.transpose(), down.transpose(), forward.transpose()]);
        let f = 0.5 * width as f64 / (0.5 * hfov).tan();
        Camera {
            name: name.into(),
            width,
            height,
            fx: f,
            fy: f,
            cx: 0.5 * (width as f64 - 1.0),
            cy: 0.5 * (height as f64 - 1.0),
            distortion: Distortion::default(),
            rotation,
            translation: -(rotation * position.coords),
        }
    }

    /// The camera centre in world coordinates.
    #[inline]
    pub fn centre(&self) -> Point3<f64> {
        Point3::from(-(self.rotation.transpose() * self.translation))
    }

    /// World point to camera coordinates.
    pub fn to_camera(&self, p: &Point3<f64>) -> Vector3<f64> {
        self.rotation * p.coords + self.translation
    }

    /// Projects a world point to pixels; `None` when it is not in front of the camera or lies
    /// where the distortion model folds over.
    #[inline]
    pub fn project(&self, p: &Point3<f64>) -> Option<Point2<f64>> {
        let c = self.to_camera(p);
        if c.z <= 1e-9 {
            return None;
        }
        let (x, y) = (c.x / c.z, c.y / c.z);
        if !self.distortion.is_monotonic_at(x * x + y * y) {
            return None;
        }
        let (xd, yd) = self.distortion.apply(x, y);
        Some(Point2::new(self.fx * xd + self.cx, self.fy * yd + self.cy))
    }

    /// Projection and its Jacobian d(u, v)/d(world point).
    #[inline]
    pub fn project_with_jacobian(&self, p: &Point3<f64>) -> Option<(Point2<f64>, Matrix2x3<f64>)> {
        let c = self.to_camera(p);
        if c.z <= 1e-9 {
            return None;
        }
        let iz = 1.0 / c.z;
        let (x, y) = (c.x * iz, c.y * iz);
        if !self.distortion.is_monotonic_at(x * x + y * y) {
            return None;
        }
        let (xd, yd) = self.distortion.apply(x, y);
        let d = self.distortion.jacobian(x, y);
        // d(x, y)/d(camera point)
        let dn = Matrix2x3::new(iz, 0.0, -x * iz, 0.0, iz, -y * iz);
        let dd = nalgebra::Matrix2::new(
            self.fx * d[0][0],
            self.fx * d[0][1],
            self.fy * d[1][0],
            self.fy * d[1][1],
        );
        let j = dd * dn * self.rotation;
        Some((Point2::new(self.fx * xd + self.cx, self.fy * yd + self.cy), j))
    }

    /// Undistorted normalised coordinates of a pixel (fixed-point inversion of the lens model).
    pub fn normalised(&self, uv: &Point2<f64>) -> (f64, f64) {
        let (xd, yd) = ((uv.x - self.cx) / self.fx, (uv.y - self.cy) / self.fy);
        let (mut x, mut y) = (xd, yd);
        for _ in 0..20 {
            let (fx, fy) = self.distortion.apply(x, y);
            x += xd - fx;
            y += yd - fy;
        }
        (x, y)
    }

    /// Unit direction, in the world, of the ray from the camera centre through a pixel.
    pub fn ray(&self, uv: &Point2<f64>) -> Vector3<f64> {
        let (x, y) = self.normalised(uv);
        (self.rotation.transpose() * Vector3::new(x, y, 1.0)).normalize()
    }

    /// True when a pixel position lies on the image (pixel-centre convention).
    #[inline]
    pub fn in_image(&self, uv: &Point2<f64>) -> bool {
        uv.x >= -0.5 && uv.y >= -0.5 && uv.x < self.width as f64 - 0.5 && uv.y < self.height as f64 - 0.5
    }

    /// Image area in px², the denominator of the uniform false-alarm density.
    pub fn area(&self) -> f64 {
        self.width as f64 * self.height as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn distorted_camera() -> Camera {
        Camera {
            name: "c".into(),
            width: 640,
            height: 480,
            fx: 500.0,
            fy: 510.0,
            cx: 320.0,
            cy: 240.0,
            distortion: Distortion {
                k1: -0.2,
                k2: 0.05,
                p1: 0.001,
                p2: -0.002,
                k3: 0.01,
            },
            rotation: Matrix3::identity(),
            translation: Vector3::zeros(),
        }
    }

    #[test]
    fn projection_with_distortion_matches_hand_computation() {
        // Point (0.2, -0.1, 1): x = 0.2, y = -0.1, r2 = 0.05.
        // radial = 1 - 0.2*0.05 + 0.05*0.0025 + 0.01*0.000125 = 0.99012625
        // xd = 0.2*radial + 2*0.001*0.2*(-0.1) + (-0.002)*(0.05 + 0.08) = 0.19772525
        // yd = -0.1*radial + 0.001*(0.05 + 0.02) + 2*(-0.002)*0.2*(-0.1) = -0.098862625
        // u = 500*xd + 320 = 418.862625, v = 510*yd + 240 = 189.58006125
        let uv = distorted_camera().project(&Point3::new(0.2, -0.1, 1.0)).unwrap();
        assert!((uv.x - 418.862625).abs() < 1e-9, "{}", uv.x);
        assert!((uv.y - 189.58006125).abs() < 1e-9, "{}", uv.y);
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let mut cam = distorted_camera();
        cam.rotation = nalgebra::Rotation3::from_euler_angles(0.3, -0.2, 0.1).into_inner();
        cam.translation = Vector3::new(0.1, -0.2, 3.0);
        let p = Point3::new(0.4, 0.3, -0.2);
        let (_, j) = cam.project_with_jacobian(&p).unwrap();
        let h = 1e-6;
        for k in 0..3 {
            let mut a = p;
            let mut b = p;
            a[k] += h;
            b[k] -= h;
            let d = (cam.project(&a).unwrap() - cam.project(&b).unwrap()) / (2.0 * h);
            assert!((d.x - j[(0, k)]).abs() < 1e-4 * (1.0 + d.x.abs()));
            assert!((d.y - j[(1, k)]).abs() < 1e-4 * (1.0 + d.y.abs()));
        }
    }

    #[test]
    fn look_at_puts_target_at_principal_point_and_up_is_up() {
        let cam = Camera::look_at(
            "c",
            Point3::new(4.0, 1.0, 1.5),
            Point3::new(0.0, 0.0, 1.0),
            640,
            480,
            60f64.to_radians(),
        );
        let uv = cam.project(&Point3::new(0.0, 0.0, 1.0)).unwrap();
        assert!((uv.x - 319.5).abs() < 1e-9 && (uv.y - 239.5).abs() < 1e-9);
        // A point above the target appears higher in the image (smaller v).
        let above = cam.project(&Point3::new(0.0, 0.0, 1.5)).unwrap();
        assert!(above.y < uv.y);
        assert!((cam.centre() - Point3::new(4.0, 1.0, 1.5)).norm() < 1e-12);
        // 60 degree horizontal field of view: a point at 30 degrees off-axis lands on the edge.
        assert!((cam.fx - 320.0 / 30f64.to_radians().tan()).abs() < 1e-9);
        assert!((cam.rotation.determinant() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn ray_inverts_projection_through_distortion() {
        let mut cam = distorted_camera();
        cam.rotation = nalgebra::Rotation3::from_euler_angles(0.1, 0.2, -0.3).into_inner();
        cam.translation = Vector3::new(0.2, 0.1, 4.0);
        let p = Point3::new(0.3, -0.4, 0.5);
        let uv = cam.project(&p).unwrap();
        let dir = (p - cam.centre()).normalize();
        assert!((cam.ray(&uv) - dir).norm() < 1e-9);
    }

    #[test]
    fn behind_camera_is_not_projected() {
        assert!(distorted_camera().project(&Point3::new(0.0, 0.0, -1.0)).is_none());
    }
}
