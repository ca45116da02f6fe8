//! The body model as geometry: capsules, spheres and ellipsoids placed in the world, with the
//! exact segment tests that visibility needs (does the ray from a marker to a camera pass
//! through the body, and by how much does it clear it).
use nalgebra::{Matrix3, Point3, Vector3};

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ShapeKind {
    Sphere {
        radius: f64,
    },
    /// Axis along the shape's local z, from -half_length to +half_length (MuJoCo's convention).
    Capsule {
        radius: f64,
        half_length: f64,
    },
    Ellipsoid {
        radii: Vector3<f64>,
    },
}

/// One geom of the body, placed in the world.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Shape {
    pub kind: ShapeKind,
    /// Index of the MuJoCo body that carries the geom.
    pub body: usize,
    pub centre: Point3<f64>,
    /// Local-to-world rotation.
    pub rotation: Matrix3<f64>,
}

/// Closest distance between the segments [p0, p1] and [q0, q1].
#[inline]
pub fn segment_segment_distance(p0: &Point3<f64>, p1: &Point3<f64>, q0: &Point3<f64>, q1: &Point3<f64>) -> f64 {
    let (s, t) = segment_segment_closest(p0, p1, q0, q1);
    ((p0 + (p1 - p0) * s) - (q0 + (q1 - q0) * t)).norm()
}

/// Parameters (s, t) ∈ [0, 1]² of the closest points p0 + s (p1 − p0) and q0 + t (q1 − q0).
#[inline]
pub fn segment_segment_closest(p0: &Point3<f64>, p1: &Point3<f64>, q0: &Point3<f64>, q1: &Point3<f64>) -> (f64, f64) {
    let d1 = p1 - p0;
    let d2 = q1 - q0;
    let r = p0 - q0;
    let a = d1.norm_squared();
    let e = d2.norm_squared();
    let f = d2.dot(&r);
    let eps = 1e-18;
    let (s, t) = if a <= eps && e <= eps {
        (0.0, 0.0)
    } else if a <= eps {
        (0.0, (f / e).clamp(0.0, 1.0))
    } else {
        let c = d1.dot(&r);
        if e <= eps {
            ((-c / a).clamp(0.0, 1.0), 0.0)
        } else {
            let b = d1.dot(&d2);
            let denom = a * e - b * b;
            let mut s = if denom > eps {
                ((b * f - c * e) / denom).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let mut t = (b * s + f) / e;
            if t < 0.0 {
                t = 0.0;
                s = (-c / a).clamp(0.0, 1.0);
            } else if t > 1.0 {
                t = 1.0;
                s = ((b - c) / a).clamp(0.0, 1.0);
            }
            (s, t)
        }
    };
    (s, t)
}

/// Closest distance from point `c` to the segment [a, b].
#[inline]
pub fn point_segment_distance(c: &Point3<f64>, a: &Point3<f64>, b: &Point3<f64>) -> f64 {
    (c - (a + (b - a) * point_segment_closest(c, a, b))).norm()
}

/// Parameter t ∈ [0, 1] of the point a + t (b − a) closest to `c`.
#[inline]
pub fn point_segment_closest(c: &Point3<f64>, a: &Point3<f64>, b: &Point3<f64>) -> f64 {
    let d = b - a;
    let l2 = d.norm_squared();
    if l2 > 0.0 {
        ((c - a).dot(&d) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    }
}

/// A segment prepared for many distance queries (a ray from a marker to a camera, culled
/// against every part of the body): its direction and squared length are computed once.
#[derive(Clone, Copy, Debug)]
pub struct Segment {
    a: Point3<f64>,
    d: Vector3<f64>,
    l2: f64,
}

impl Segment {
    #[inline]
    pub fn new(a: &Point3<f64>, b: &Point3<f64>) -> Segment {
        let d = b - a;
        Segment {
            a: *a,
            d,
            l2: d.norm_squared(),
        }
    }

    /// Squared distance from `c` to the segment.
    #[inline]
    pub fn distance_squared(&self, c: &Point3<f64>) -> f64 {
        let t = if self.l2 > 0.0 {
            ((c - self.a).dot(&self.d) / self.l2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        (c - (self.a + self.d * t)).norm_squared()
    }
}

/// Where a segment comes closest to a shape, for the derivative of its clearance: the
/// clearance, the parameter `s` of the segment's closest point P = a + s (b − a), a point Q
/// fixed to the shape (on a capsule's axis, a sphere's centre, or P itself in an ellipsoid),
/// and the gradient n of the clearance in P (a unit vector but for ellipsoids). To first
/// order, d(clearance) = n · (dP − dQ), with dQ the motion of Q as a point of the shape's body.
#[derive(Clone, Copy, Debug)]
pub struct Witness {
    pub clearance: f64,
    pub s: f64,
    pub core: Point3<f64>,
    pub normal: Vector3<f64>,
}

impl Shape {
    /// End points of a capsule's axis in the world (a sphere's centre twice otherwise).
    #[inline]
    pub fn axis(&self) -> (Point3<f64>, Point3<f64>) {
        match self.kind {
            ShapeKind::Capsule { half_length, .. } => {
                let z = self.rotation.column(2) * half_length;
                (self.centre - z, self.centre + z)
            }
            _ => (self.centre, self.centre),
        }
    }

    /// Radius of a sphere that holds the whole shape, about `centre`.
    #[inline]
    pub fn bounding_radius(&self) -> f64 {
        match self.kind {
            ShapeKind::Sphere { radius } => radius,
            ShapeKind::Capsule { radius, half_length } => radius + half_length,
            ShapeKind::Ellipsoid { radii } => radii.max(),
        }
    }

    /// Height of the shape's lowest point (exact for all three kinds).
    pub fn lowest_z(&self) -> f64 {
        match self.kind {
            ShapeKind::Sphere { radius } => self.centre.z - radius,
            ShapeKind::Capsule { radius, .. } => {
                let (p, q) = self.axis();
                p.z.min(q.z) - radius
            }
            // Support function of an ellipsoid along -z.
            ShapeKind::Ellipsoid { radii } => {
                let r = self.rotation.row(2);
                self.centre.z - ((r[0] * radii.x).powi(2) + (r[1] * radii.y).powi(2) + (r[2] * radii.z).powi(2)).sqrt()
            }
        }
    }

    /// Signed clearance of the segment [a, b] from the surface: the smallest distance from the
    /// segment to the surface, negative when the segment enters the shape (then its magnitude
    /// is how deep it goes). Exact for spheres and capsules; for ellipsoids the distance is
    /// measured in the ellipsoid's normalised frame and scaled by its smallest radius, which
    /// has the exact sign and is a lower bound on the true clearance magnitude.
    #[inline]
    pub fn clearance(&self, a: &Point3<f64>, b: &Point3<f64>) -> f64 {
        match self.kind {
            ShapeKind::Sphere { radius } => point_segment_distance(&self.centre, a, b) - radius,
            ShapeKind::Capsule { radius, .. } => {
                let (p, q) = self.axis();
                segment_segment_distance(a, b, &p, &q) - radius
            }
            ShapeKind::Ellipsoid { radii } => {
                let to_unit = |p: &Point3<f64>| {
                    let l = self.rotation.transpose() * (p - self.centre);
                    Point3::new(l.x / radii.x, l.y / radii.y, l.z / radii.z)
                };
                let (ua, ub) = (to_unit(a), to_unit(b));
                (point_segment_distance(&Point3::origin(), &ua, &ub) - 1.0) * radii.min()
            }
        }
    }

    /// [`Shape::clearance`] with where it is attained, for its derivative.
    pub fn witness(&self, a: &Point3<f64>, b: &Point3<f64>) -> Witness {
        let unit = |v: Vector3<f64>| {
            let n = v.norm();
            if n > 1e-12 {
                v / n
            } else {
                Vector3::z()
            }
        };
        let clearance = self.clearance(a, b);
        match self.kind {
            ShapeKind::Capsule { .. } => {
                let (p, q) = self.axis();
                let (s, t) = segment_segment_closest(a, b, &p, &q);
                let core = p + (q - p) * t;
                let normal = unit((a + (b - a) * s) - core);
                Witness {
                    clearance,
                    s,
                    core,
                    normal,
                }
            }
            ShapeKind::Sphere { .. } => {
                let s = point_segment_closest(&self.centre, a, b);
                let normal = unit((a + (b - a) * s) - self.centre);
                Witness {
                    clearance,
                    s,
                    core: self.centre,
                    normal,
                }
            }
            // clearance = r_min (|u| − 1), u = diag(1/r) Rᵀ (P − C): its gradient in P is
            // r_min R diag(1/r) û, and the ellipsoid's own motion acts through the body point
            // at P (centre and rotation together), which is the core.
            ShapeKind::Ellipsoid { radii } => {
                let to_unit = |p: &Point3<f64>| {
                    let l = self.rotation.transpose() * (p - self.centre);
                    Vector3::new(l.x / radii.x, l.y / radii.y, l.z / radii.z)
                };
                let (ua, ub) = (to_unit(a), to_unit(b));
                let s = point_segment_closest(&Point3::origin(), &Point3::from(ua), &Point3::from(ub));
                let u = unit(ua + (ub - ua) * s);
                let normal = self.rotation * Vector3::new(u.x / radii.x, u.y / radii.y, u.z / radii.z) * radii.min();
                Witness {
                    clearance,
                    s,
                    core: a + (b - a) * s,
                    normal,
                }
            }
        }
    }

    /// True when the segment [a, b] passes through the inside of the shape.
    pub fn blocks(&self, a: &Point3<f64>, b: &Point3<f64>) -> bool {
        self.clearance(a, b) < 0.0
    }

    /// Signed distance of a point from the surface (negative inside); the ellipsoid uses the
    /// same normalised-frame measure as [`Shape::clearance`].
    pub fn point_clearance(&self, p: &Point3<f64>) -> f64 {
        self.clearance(p, p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn brute_segment_distance(p0: &Point3<f64>, p1: &Point3<f64>, q0: &Point3<f64>, q1: &Point3<f64>) -> f64 {
        let n = 400;
        let mut best = f64::INFINITY;
        for i in 0..=n {
            let p = p0 + (p1 - p0) * (i as f64 / n as f64);
            best = best.min(point_segment_distance(&p, q0, q1));
        }
        best
    }

    #[test]
    fn segment_distance_matches_dense_sampling() {
        let mut s = 12345u64;
        let mut r = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s % 10_000) as f64 / 5_000.0 - 1.0
        };
        for _ in 0..300 {
            let p0 = Point3::new(r(), r(), r());
            let p1 = Point3::new(r(), r(), r());
            let q0 = Point3::new(r(), r(), r());
            let q1 = Point3::new(r(), r(), r());
            let exact = segment_segment_distance(&p0, &p1, &q0, &q1);
            let brute = brute_segment_distance(&p0, &p1, &q0, &q1);
            // Sampling can only overestimate, by at most half a sample step.
            assert!(exact <= brute + 1e-12 && brute - exact < 6e-3, "{exact} {brute}");
        }
    }

    #[test]
    fn capsule_clearance_closed_form() {
        let cap = Shape {
            kind: ShapeKind::Capsule {
                radius: 0.1,
                half_length: 0.5,
            },
            body: 0,
            centre: Point3::origin(),
            rotation: Matrix3::identity(),
        };
        // A segment parallel to x at height z = 0.3, y = 0.25: clears the axis by 0.25.
        let c = cap.clearance(&Point3::new(-1.0, 0.25, 0.3), &Point3::new(1.0, 0.25, 0.3));
        assert!((c - 0.15).abs() < 1e-12);
        // Above the cap: distance from (0, 0, 0.5) is 0.2.
        let c = cap.clearance(&Point3::new(-1.0, 0.0, 0.7), &Point3::new(1.0, 0.0, 0.7));
        assert!((c - 0.1).abs() < 1e-12);
        assert!(cap.blocks(&Point3::new(-1.0, 0.0, 0.0), &Point3::new(1.0, 0.0, 0.0)));
    }

    #[test]
    fn ellipsoid_sign_is_exact() {
        let e = Shape {
            kind: ShapeKind::Ellipsoid {
                radii: Vector3::new(0.1, 0.2, 0.3),
            },
            body: 0,
            centre: Point3::new(1.0, 2.0, 3.0),
            rotation: Matrix3::identity(),
        };
        // Passes at x = 0.099 through the thin axis: inside; at 0.101: outside.
        let inside = e.clearance(&Point3::new(1.099, 1.0, 3.0), &Point3::new(1.099, 3.0, 3.0));
        let outside = e.clearance(&Point3::new(1.101, 1.0, 3.0), &Point3::new(1.101, 3.0, 3.0));
        assert!(inside < 0.0 && outside > 0.0);
        assert!((outside - 0.001).abs() < 1e-9);
    }
}
