//! Pinhole cameras and rigid transforms (OpenCV convention: x right, y down, z forward).
//!
//! Extrinsics are world→camera, `x_cam = R · x_world + t`, stored as a 3×4 matrix `[R | t]`, as in
//! AssemblyHands and Ego-Exo4D (docs/design.md §2).

use serde::{Deserialize, Serialize};

/// A 3-vector.
pub type Vec3 = [f64; 3];
/// A row-major 3×3 matrix.
pub type Mat3 = [[f64; 3]; 3];

/// Pinhole intrinsics in pixels, with the image size they belong to.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
}

impl Intrinsics {
    /// A camera with square pixels, the principal point at the image centre and the given
    /// horizontal field of view in degrees.
    pub fn from_fov(width: u32, height: u32, hfov_deg: f64) -> Self {
        let fx = 0.5 * width as f64 / (0.5 * hfov_deg.to_radians()).tan();
        Intrinsics { fx, fy: fx, cx: 0.5 * width as f64, cy: 0.5 * height as f64, width, height }
    }

    /// The 3×3 matrix `K`.
    pub fn matrix(&self) -> Mat3 {
        [[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]]
    }

    /// Projects a point in camera coordinates to pixel coordinates `(u, v)`; `None` when the point
    /// is not in front of the camera (`z <= 1e-9`).
    pub fn project(&self, p: Vec3) -> Option<[f64; 2]> {
        if p[2] <= 1e-9 {
            return None;
        }
        Some([self.fx * p[0] / p[2] + self.cx, self.fy * p[1] / p[2] + self.cy])
    }

    /// The point in camera coordinates at pixel `(u, v)` and depth `z` (inverse of [`project`]).
    ///
    /// [`project`]: Intrinsics::project
    pub fn unproject(&self, uv: [f64; 2], z: f64) -> Vec3 {
        [(uv[0] - self.cx) / self.fx * z, (uv[1] - self.cy) / self.fy * z, z]
    }

    /// Whether a camera-frame point is in front of the camera and projects inside the image.
    pub fn sees(&self, p: Vec3) -> bool {
        match self.project(p) {
            Some([u, v]) => u >= 0.0 && v >= 0.0 && u < self.width as f64 && v < self.height as f64,
            None => false,
        }
    }
}

/// A rigid transform `x ↦ R x + t`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Rigid {
    /// Rotation, row-major.
    pub r: Mat3,
    /// Translation.
    pub t: Vec3,
}

impl Rigid {
    /// The identity transform.
    pub const IDENTITY: Rigid = Rigid { r: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], t: [0.0; 3] };

    /// From a row-major 3×4 matrix `[R | t]`.
    pub fn from_3x4(m: &[[f64; 4]; 3]) -> Self {
        Rigid { r: std::array::from_fn(|i| [m[i][0], m[i][1], m[i][2]]), t: [m[0][3], m[1][3], m[2][3]] }
    }

    /// As a row-major 3×4 matrix `[R | t]`.
    pub fn to_3x4(&self) -> [[f64; 4]; 3] {
        std::array::from_fn(|i| [self.r[i][0], self.r[i][1], self.r[i][2], self.t[i]])
    }

    /// Applies the transform to a point.
    pub fn apply(&self, p: Vec3) -> Vec3 {
        add(mat_vec(&self.r, p), self.t)
    }

    /// Applies only the rotation (for directions).
    pub fn rotate(&self, v: Vec3) -> Vec3 {
        mat_vec(&self.r, v)
    }

    /// The inverse transform `x ↦ Rᵀ (x − t)`.
    pub fn inverse(&self) -> Rigid {
        let rt = transpose(&self.r);
        let t = mat_vec(&rt, self.t);
        Rigid { r: rt, t: [-t[0], -t[1], -t[2]] }
    }

    /// `self ∘ other`: first `other`, then `self`.
    pub fn compose(&self, other: &Rigid) -> Rigid {
        Rigid { r: mat_mul(&self.r, &other.r), t: self.apply(other.t) }
    }

    /// A world→camera transform for a camera at `eye` looking at `target`, with `up` the world
    /// direction that should appear upwards in the image (camera −y).
    pub fn look_at(eye: Vec3, target: Vec3, up: Vec3) -> Rigid {
        let z = normalize(sub(target, eye));
        let x = normalize(cross(z, up));
        let y = cross(z, x);
        let r = [x, y, z];
        let t = mat_vec(&r, eye);
        Rigid { r, t: [-t[0], -t[1], -t[2]] }
    }

    /// Largest deviation of `RᵀR` from the identity and of `det R` from 1 (0 for a rotation).
    pub fn orthonormality_error(&self) -> f64 {
        let rtr = mat_mul(&transpose(&self.r), &self.r);
        let mut e: f64 = 0.0;
        for (i, row) in rtr.iter().enumerate() {
            for (j, v) in row.iter().enumerate() {
                let want = if i == j { 1.0 } else { 0.0 };
                e = e.max((v - want).abs());
            }
        }
        e.max((det(&self.r) - 1.0).abs())
    }
}

/// Rotation matrix from an axis (need not be unit) and an angle in radians (Rodrigues).
pub fn axis_angle(axis: Vec3, angle: f64) -> Mat3 {
    let [x, y, z] = normalize(axis);
    let (s, c) = angle.sin_cos();
    let k = 1.0 - c;
    [
        [c + x * x * k, x * y * k - z * s, x * z * k + y * s],
        [y * x * k + z * s, c + y * y * k, y * z * k - x * s],
        [z * x * k - y * s, z * y * k + x * s, c + z * z * k],
    ]
}

/// `a + b`.
pub fn add(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
/// `a − b`.
pub fn sub(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
/// `s · a`.
pub fn scale(a: Vec3, s: f64) -> Vec3 {
    [a[0] * s, a[1] * s, a[2] * s]
}
/// Dot product.
pub fn dot(a: Vec3, b: Vec3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
/// Cross product.
pub fn cross(a: Vec3, b: Vec3) -> Vec3 {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
/// Euclidean norm.
pub fn norm(a: Vec3) -> f64 {
    dot(a, a).sqrt()
}
/// `a / ‖a‖` (returns `a` unchanged when it is the zero vector).
pub fn normalize(a: Vec3) -> Vec3 {
    let n = norm(a);
    if n > 0.0 { scale(a, 1.0 / n) } else { a }
}
/// `M · v`.
pub fn mat_vec(m: &Mat3, v: Vec3) -> Vec3 {
    [dot(m[0], v), dot(m[1], v), dot(m[2], v)]
}
/// `A · B`.
pub fn mat_mul(a: &Mat3, b: &Mat3) -> Mat3 {
    std::array::from_fn(|i| std::array::from_fn(|j| (0..3).map(|k| a[i][k] * b[k][j]).sum()))
}
/// `Mᵀ`.
pub fn transpose(m: &Mat3) -> Mat3 {
    std::array::from_fn(|i| std::array::from_fn(|j| m[j][i]))
}
/// Determinant.
pub fn det(m: &Mat3) -> f64 {
    dot(m[0], cross(m[1], m[2]))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: Vec3, b: Vec3) -> bool {
        norm(sub(a, b)) < 1e-9
    }

    #[test]
    fn optical_axis_projects_to_principal_point() {
        let k = Intrinsics { fx: 500.0, fy: 480.0, cx: 320.5, cy: 240.25, width: 640, height: 480 };
        assert_eq!(k.project([0.0, 0.0, 1234.0]), Some([320.5, 240.25]));
        assert_eq!(k.project([0.0, 0.0, -1.0]), None);
        // A point 1 unit right at depth 2 lands fx/2 pixels right of the principal point.
        assert_eq!(k.project([1.0, 0.0, 2.0]), Some([570.5, 240.25]));
        let p = [12.0, -30.0, 400.0];
        let uv = k.project(p).expect("in front");
        assert!(close(k.unproject(uv, 400.0), p));
        assert!(k.sees([0.0, 0.0, 10.0]));
        assert!(!k.sees([1e4, 0.0, 10.0]));
    }

    #[test]
    fn fov_gives_the_expected_focal_length() {
        let k = Intrinsics::from_fov(200, 100, 90.0);
        assert!((k.fx - 100.0).abs() < 1e-9);
        // The image edge is at 45° off axis.
        let [u, _] = k.project([1.0, 0.0, 1.0]).expect("in front");
        assert!((u - 200.0).abs() < 1e-9);
    }

    #[test]
    fn rigid_inverse_and_compose() {
        let a = Rigid { r: axis_angle([0.3, 1.0, -0.2], 0.7), t: [10.0, -5.0, 2.0] };
        let b = Rigid { r: axis_angle([1.0, 0.0, 0.0], -1.1), t: [0.0, 3.0, 1.0] };
        let p = [1.0, 2.0, 3.0];
        assert!(close(a.inverse().apply(a.apply(p)), p));
        assert!(close(a.compose(&b).apply(p), a.apply(b.apply(p))));
        assert!(a.orthonormality_error() < 1e-12);
        let m = a.to_3x4();
        assert_eq!(Rigid::from_3x4(&m), a);
    }

    #[test]
    fn look_at_puts_target_on_axis_and_up_upwards() {
        let cam = Rigid::look_at([0.0, -1000.0, 500.0], [0.0, 0.0, 0.0], [0.0, 0.0, 1.0]);
        let t = cam.apply([0.0, 0.0, 0.0]);
        assert!(t[0].abs() < 1e-9 && t[1].abs() < 1e-9 && t[2] > 0.0);
        // A point above the target appears with negative y (up in the image).
        let above = cam.apply([0.0, 0.0, 100.0]);
        assert!(above[1] < 0.0);
        assert!(cam.orthonormality_error() < 1e-12);
    }
}
