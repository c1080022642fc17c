//! Drawing on frames: nearest-neighbour upscaling, lines, markers and two-hand skeletons, for
//! overlays of poses (ground truth, forecasts) on ego and exo frames.

use crate::format::Episode;
use crate::image::RgbImage;
use hands::joints::bones;
use hands::{Intrinsics, NUM_JOINTS, Pose, Rigid, Validity};

/// Upscales an image by an integer factor (nearest neighbour).
pub fn upscale(img: &RgbImage, f: u32) -> RgbImage {
    let mut out = RgbImage::filled(img.width * f, img.height * f, [0, 0, 0]);
    for y in 0..out.height {
        for x in 0..out.width {
            out.put(x as i64, y as i64, img.get(x / f, y / f));
        }
    }
    out
}

/// Places images side by side, top-aligned, on a dark background.
pub fn hcat(images: &[RgbImage]) -> RgbImage {
    let w = images.iter().map(|i| i.width).sum::<u32>();
    let h = images.iter().map(|i| i.height).max().unwrap_or(0);
    let mut out = RgbImage::filled(w.max(1), h.max(1), [20, 20, 20]);
    let mut x0 = 0;
    for img in images {
        for y in 0..img.height {
            for x in 0..img.width {
                out.put((x0 + x) as i64, y as i64, img.get(x, y));
            }
        }
        x0 += img.width;
    }
    out
}

/// Draws a line of the given thickness (pixels).
pub fn line(img: &mut RgbImage, a: [f64; 2], b: [f64; 2], width: f64, rgb: [u8; 3]) {
    let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
    if !len.is_finite() || len > 1e5 {
        return;
    }
    let steps = (len * 2.0).ceil().max(1.0) as usize;
    let r = (width * 0.5).max(0.5);
    for s in 0..=steps {
        let t = s as f64 / steps as f64;
        let (u, v) = (a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t);
        let ri = r.ceil() as i64;
        for dy in -ri..=ri {
            for dx in -ri..=ri {
                if (dx * dx + dy * dy) as f64 <= r * r {
                    img.put(u.floor() as i64 + dx, v.floor() as i64 + dy, rgb);
                }
            }
        }
    }
}

/// Draws a filled square marker of half-size `r` pixels.
pub fn marker(img: &mut RgbImage, p: [f64; 2], r: i64, rgb: [u8; 3]) {
    for dy in -r..=r {
        for dx in -r..=r {
            img.put(p[0].floor() as i64 + dx, p[1].floor() as i64 + dy, rgb);
        }
    }
}

/// Projects the valid joints of a camera-frame pose (mm) with intrinsics `k`, scaled by `f`.
pub fn project_pose(pose: &Pose, valid: &Validity, k: &Intrinsics, f: f64) -> [Option<[f64; 2]>; NUM_JOINTS] {
    std::array::from_fn(|j| {
        if !valid[j] {
            return None;
        }
        let p = pose[j].map(|x| x as f64);
        k.project(p).map(|[u, v]| [u * f, v * f])
    })
}

/// Draws a two-hand skeleton from projected joints: bones as lines, joints as markers; `rgb` per
/// hand (right, left).
pub fn skeleton(img: &mut RgbImage, pts: &[Option<[f64; 2]>; NUM_JOINTS], width: f64, rgb: [[u8; 3]; 2]) {
    for (a, b) in bones() {
        if let (Some(pa), Some(pb)) = (pts[a], pts[b]) {
            line(img, pa, pb, width, rgb[a / 21]);
        }
    }
    for (j, p) in pts.iter().enumerate() {
        if let Some(p) = p {
            marker(img, *p, (width as i64).max(1), rgb[j / 21]);
        }
    }
}

/// A pose in the ego camera of frame `t` mapped into another camera given by its world→camera
/// transform.
pub fn ego_to_camera(pose: &Pose, ego: &Rigid, cam: &Rigid) -> Pose {
    let world_from_ego = ego.inverse();
    std::array::from_fn(|j| cam.apply(world_from_ego.apply(pose[j].map(|x| x as f64))).map(|x| x as f32))
}

/// Ego frame `t` and exo frame(s) of an episode, upscaled by `f`, with `poses` (each with its
/// validity and per-hand colours, in the ego camera of frame `t`, mm) drawn on top. Exo views
/// without stored cameras are shown without overlay.
pub fn overlay(
    ep: &Episode,
    t: usize,
    f: u32,
    poses: &[(&Pose, &Validity, [[u8; 3]; 2])],
) -> crate::Result<RgbImage> {
    let mut panels = Vec::new();
    let mut ego = upscale(&crate::image::read_image(&ep.ego_frame_path(t))?, f);
    for (p, v, c) in poses {
        skeleton(&mut ego, &project_pose(p, v, &ep.meta.ego.intrinsics, f as f64), f as f64 * 0.5, *c);
    }
    panels.push(ego);
    for (view, x) in ep.meta.exo.iter().enumerate() {
        let mut img = upscale(&crate::image::read_image(&ep.exo_frame_path(view, ep.exo_time(view, t)))?, f);
        if let (Some(k), Some(ext)) = (&x.intrinsics, &x.extrinsic) {
            let cam = Rigid::from_3x4(ext);
            for (p, v, c) in poses {
                let q = ego_to_camera(p, &ep.ego_extrinsics[t], &cam);
                skeleton(&mut img, &project_pose(&q, v, k, f as f64), f as f64 * 0.5, *c);
            }
        }
        panels.push(img);
    }
    Ok(hcat(&panels))
}
