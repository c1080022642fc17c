//! A small software rasteriser for the synthetic benchmark: triangles with a depth buffer and
//! perspective-correct depth, flat Lambert shading with depth fog, and depth-tested thick lines and
//! discs for the hand skeletons. Everything is drawn through the stored camera (intrinsics +
//! world→camera extrinsic), so a joint's projection lands on its drawn pixel.

use crate::draw::fill_rect;
use crate::image::RgbImage;
use hands::camera::{Vec3, cross, dot, normalize, sub};
use hands::{Intrinsics, Rigid};

/// Near plane, mm: geometry closer than this to the camera is not drawn.
pub const NEAR: f64 = 30.0;

/// A camera and its colour and depth buffers.
pub struct Canvas {
    /// Intrinsics.
    pub k: Intrinsics,
    /// World→camera.
    pub pose: Rigid,
    /// The image.
    pub image: RgbImage,
    /// Camera-space depth per pixel (`f32::INFINITY` where nothing was drawn).
    pub depth: Vec<f32>,
    light: Vec3,
}

impl Canvas {
    /// A canvas with a vertical sky gradient as background.
    pub fn new(k: Intrinsics, pose: Rigid) -> Self {
        let mut image = RgbImage::filled(k.width, k.height, [0, 0, 0]);
        for y in 0..k.height {
            let a = y as f64 / k.height as f64;
            let c = [(70.0 + 40.0 * a) as u8, (80.0 + 40.0 * a) as u8, (95.0 + 35.0 * a) as u8];
            fill_rect(&mut image, 0, i64::from(y), i64::from(k.width), i64::from(y) + 1, c);
        }
        let depth = vec![f32::INFINITY; (k.width * k.height) as usize];
        Canvas { k, pose, image, depth, light: normalize([0.3, -0.5, 1.0]) }
    }

    fn shade(&self, rgb: [u8; 3], normal_world: Vec3, z: f64) -> [u8; 3] {
        let lambert = dot(normalize(normal_world), self.light).abs();
        let fog = 1.0 - 0.35 * ((z - 300.0) / 1500.0).clamp(0.0, 1.0);
        let s = (0.35 + 0.65 * lambert) * fog;
        rgb.map(|c| (c as f64 * s).round().clamp(0.0, 255.0) as u8)
    }

    /// Draws a world-space triangle with flat shading by its normal and depth.
    pub fn triangle(&mut self, a: Vec3, b: Vec3, c: Vec3, rgb: [u8; 3]) {
        let n = cross(sub(b, a), sub(c, a));
        let pa = self.pose.apply(a);
        let pb = self.pose.apply(b);
        let pc = self.pose.apply(c);
        if pa[2] < NEAR || pb[2] < NEAR || pc[2] < NEAR {
            return;
        }
        let colour = self.shade(rgb, n, (pa[2] + pb[2] + pc[2]) / 3.0);
        self.raster(pa, pb, pc, colour);
    }

    fn raster(&mut self, pa: Vec3, pb: Vec3, pc: Vec3, colour: [u8; 3]) {
        let (Some(a), Some(b), Some(c)) = (self.k.project(pa), self.k.project(pb), self.k.project(pc)) else {
            return;
        };
        let area = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
        if area.abs() < 1e-12 {
            return;
        }
        let (w, h) = (self.k.width as f64, self.k.height as f64);
        let x0 = a[0].min(b[0]).min(c[0]).floor().max(0.0) as i64;
        let x1 = a[0].max(b[0]).max(c[0]).ceil().min(w - 1.0) as i64;
        let y0 = a[1].min(b[1]).min(c[1]).floor().max(0.0) as i64;
        let y1 = a[1].max(b[1]).max(c[1]).ceil().min(h - 1.0) as i64;
        let (iza, izb, izc) = (1.0 / pa[2], 1.0 / pb[2], 1.0 / pc[2]);
        for y in y0..=y1 {
            for x in x0..=x1 {
                let (px, py) = (x as f64 + 0.5, y as f64 + 0.5);
                let w0 = ((b[0] - px) * (c[1] - py) - (b[1] - py) * (c[0] - px)) / area;
                let w1 = ((c[0] - px) * (a[1] - py) - (c[1] - py) * (a[0] - px)) / area;
                let w2 = 1.0 - w0 - w1;
                // A small tolerance closes cracks along shared edges (pixel centres exactly on a diagonal).
                if w0 < -1e-9 || w1 < -1e-9 || w2 < -1e-9 {
                    continue;
                }
                let z = 1.0 / (w0 * iza + w1 * izb + w2 * izc);
                self.plot(x, y, z, colour);
            }
        }
    }

    fn plot(&mut self, x: i64, y: i64, z: f64, colour: [u8; 3]) {
        let i = (y as u32 * self.k.width + x as u32) as usize;
        if (z as f32) < self.depth[i] {
            self.depth[i] = z as f32;
            self.image.put(x, y, colour);
        }
    }

    /// Draws a world-space quad `a b c d` (in order) as two triangles.
    pub fn quad(&mut self, a: Vec3, b: Vec3, c: Vec3, d: Vec3, rgb: [u8; 3]) {
        self.triangle(a, b, c, rgb);
        self.triangle(a, c, d, rgb);
    }

    /// Draws a depth-tested disc of world radius `r` mm at world point `p`, unshaded, in front of
    /// the surface it sits on by `lift` mm. Returns the pixel of its centre if it is in view.
    pub fn disc(&mut self, p: Vec3, r: f64, lift: f64, rgb: [u8; 3]) -> Option<(i64, i64)> {
        let q = self.pose.apply(p);
        if q[2] < NEAR {
            return None;
        }
        let [u, v] = self.k.project(q)?;
        let rp = (self.k.fx * r / q[2]).max(0.5);
        let z = q[2] - lift;
        let (cx, cy) = (u.floor() as i64, v.floor() as i64);
        let ri = rp.ceil() as i64;
        for y in cy - ri..=cy + ri {
            for x in cx - ri..=cx + ri {
                if x < 0 || y < 0 || x >= self.k.width as i64 || y >= self.k.height as i64 {
                    continue;
                }
                let (dx, dy) = (x as f64 + 0.5 - u, y as f64 + 0.5 - v);
                if dx * dx + dy * dy <= rp * rp || (x == cx && y == cy) {
                    self.plot(x, y, z, rgb);
                }
            }
        }
        let inside = cx >= 0 && cy >= 0 && cx < self.k.width as i64 && cy < self.k.height as i64;
        inside.then_some((cx, cy))
    }

    /// Draws a depth-tested line between world points with world thickness `r` mm (radius).
    pub fn segment(&mut self, a: Vec3, b: Vec3, r: f64, rgb: [u8; 3]) {
        let (qa, qb) = (self.pose.apply(a), self.pose.apply(b));
        if qa[2] < NEAR || qb[2] < NEAR {
            return;
        }
        let (Some(ua), Some(ub)) = (self.k.project(qa), self.k.project(qb)) else { return };
        let len = ((ub[0] - ua[0]).powi(2) + (ub[1] - ua[1]).powi(2)).sqrt();
        let steps = (len * 2.0).ceil().max(1.0) as usize;
        for s in 0..=steps {
            let t = s as f64 / steps as f64;
            let q = [qa[0] + (qb[0] - qa[0]) * t, qa[1] + (qb[1] - qa[1]) * t, qa[2] + (qb[2] - qa[2]) * t];
            let Some([u, v]) = self.k.project(q) else { continue };
            let rp = (self.k.fx * r / q[2]).max(0.5);
            let ri = rp.ceil() as i64;
            let shade = self.shade(rgb, [0.0, 0.0, 1.0], q[2]);
            let (cx, cy) = (u.floor() as i64, v.floor() as i64);
            for y in cy - ri..=cy + ri {
                for x in cx - ri..=cx + ri {
                    if x < 0 || y < 0 || x >= self.k.width as i64 || y >= self.k.height as i64 {
                        continue;
                    }
                    let (dx, dy) = (x as f64 + 0.5 - u, y as f64 + 0.5 - v);
                    if dx * dx + dy * dy <= rp * rp {
                        self.plot(x, y, q[2], shade);
                    }
                }
            }
        }
    }

    /// Camera-space depth stored at a pixel.
    pub fn depth_at(&self, x: i64, y: i64) -> Option<f32> {
        (x >= 0 && y >= 0 && x < self.k.width as i64 && y < self.k.height as i64)
            .then(|| self.depth[(y as u32 * self.k.width + x as u32) as usize])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearer_triangle_wins_and_disc_lands_on_projection() {
        let k = Intrinsics::from_fov(32, 32, 60.0);
        let mut c = Canvas::new(k, Rigid::IDENTITY);
        let far = 1000.0;
        c.quad(
            [-500.0, -500.0, far],
            [500.0, -500.0, far],
            [500.0, 500.0, far],
            [-500.0, 500.0, far],
            [200, 0, 0],
        );
        let near = 500.0;
        c.quad(
            [-10.0, -10.0, near],
            [10.0, -10.0, near],
            [10.0, 10.0, near],
            [-10.0, 10.0, near],
            [0, 200, 0],
        );
        let centre = c.image.get(16, 16);
        assert!(centre[1] > 0 && centre[0] == 0, "{centre:?}");
        let corner = c.image.get(4, 4);
        assert!(corner[0] > 0 && corner[1] == 0, "{corner:?}");
        let p = [40.0, -25.0, 300.0];
        let (x, y) = c.disc(p, 2.0, 5.0, [255, 255, 0]).expect("in view");
        let [u, v] = k.project(p).expect("in front");
        assert_eq!((x, y), (u.floor() as i64, v.floor() as i64));
        assert_eq!(c.image.get(x as u32, y as u32), [255, 255, 0]);
    }
}
