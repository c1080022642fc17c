//! Drawing on [`RgbImage`]s: nearest-neighbour upscaling, side-by-side and stacked panels, filled
//! rectangles, round- and square-brush lines, markers, text in the built-in bitmap font
//! ([`crate::font`]), and two-hand skeletons for overlays of poses (ground truth, forecasts) on ego
//! and exo frames. Plots and the synthetic renderer draw with the same functions.

use crate::font::{GLYPH_W, glyph};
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

/// Copies `src` into `dst` with its top-left corner at `(x0, y0)`, clipped to `dst`.
pub fn blit(dst: &mut RgbImage, src: &RgbImage, x0: u32, y0: u32) {
    let row = src.width.min(dst.width.saturating_sub(x0)) as usize * 3;
    for y in 0..src.height.min(dst.height.saturating_sub(y0)) as usize {
        let s = y * src.width as usize * 3;
        let d = ((y0 as usize + y) * dst.width as usize + x0 as usize) * 3;
        dst.data[d..d + row].copy_from_slice(&src.data[s..s + row]);
    }
}

/// Places images side by side, top-aligned, on a dark background.
pub fn hcat(images: &[RgbImage]) -> RgbImage {
    let w = images.iter().map(|i| i.width).sum::<u32>();
    let h = images.iter().map(|i| i.height).max().unwrap_or(0);
    let mut out = RgbImage::filled(w.max(1), h.max(1), [20, 20, 20]);
    let mut x0 = 0;
    for img in images {
        blit(&mut out, img, x0, 0);
        x0 += img.width;
    }
    out
}

/// Stacks images vertically, left-aligned, on black.
pub fn vcat(images: &[RgbImage]) -> RgbImage {
    let w = images.iter().map(|i| i.width).max().unwrap_or(0);
    let h = images.iter().map(|i| i.height).sum::<u32>();
    let mut out = RgbImage::filled(w, h, [0, 0, 0]);
    let mut y0 = 0;
    for img in images {
        blit(&mut out, img, 0, y0);
        y0 += img.height;
    }
    out
}

/// Fills the rectangle `[x0, x1) × [y0, y1)`, clipped to the image.
pub fn fill_rect(img: &mut RgbImage, x0: i64, y0: i64, x1: i64, y1: i64, rgb: [u8; 3]) {
    let (x1, y1) = (x1.min(i64::from(img.width)), y1.min(i64::from(img.height)));
    for y in y0.max(0)..y1 {
        for x in x0.max(0)..x1 {
            img.put(x, y, rgb);
        }
    }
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

/// Draws a line with a square brush `thick` pixels wide, one brush stamp per pixel of the longer
/// axis at the rounded position (crisp axis-parallel lines for plots).
pub fn line_square(img: &mut RgbImage, a: [f64; 2], b: [f64; 2], thick: i64, rgb: [u8; 3]) {
    let span = (b[0] - a[0]).abs().max((b[1] - a[1]).abs()).ceil();
    if !span.is_finite() || span > 1e5 {
        return;
    }
    let n = (span as i64).max(1);
    let r0 = -(thick - 1) / 2;
    for i in 0..=n {
        let t = i as f64 / n as f64;
        let (x, y) = ((a[0] + t * (b[0] - a[0])).round() as i64, (a[1] + t * (b[1] - a[1])).round() as i64);
        fill_rect(img, x + r0, y + r0, x + r0 + thick, y + r0 + thick, rgb);
    }
}

/// Draws a filled square marker of half-size `r` pixels.
pub fn marker(img: &mut RgbImage, p: [f64; 2], r: i64, rgb: [u8; 3]) {
    let (x, y) = (p[0].floor() as i64, p[1].floor() as i64);
    fill_rect(img, x - r, y - r, x + r + 1, y + r + 1, rgb);
}

/// Width in pixels of `text` drawn at `scale` (one blank font column after each glyph).
pub fn text_width(text: &str, scale: usize) -> usize {
    text.chars().count() * (GLYPH_W + 1) * scale
}

/// The font pixels of `c`'s glyph as (row, column), top-left first.
fn glyph_pixels(c: char) -> impl Iterator<Item = (i64, i64)> {
    glyph(c).into_iter().enumerate().flat_map(|(row, bits)| {
        (0..GLYPH_W)
            .filter(move |col| bits & (1 << (GLYPH_W - 1 - col)) != 0)
            .map(move |col| (row as i64, col as i64))
    })
}

/// Draws `text` with its top-left corner at `(x, y)`, each font pixel `scale` pixels wide.
pub fn text(img: &mut RgbImage, x: i64, y: i64, text: &str, scale: usize, rgb: [u8; 3]) {
    let s = scale as i64;
    for (i, ch) in text.chars().enumerate() {
        let gx = x + i as i64 * (GLYPH_W as i64 + 1) * s;
        for (row, col) in glyph_pixels(ch) {
            fill_rect(img, gx + col * s, y + row * s, gx + (col + 1) * s, y + (row + 1) * s, rgb);
        }
    }
}

/// Draws `text` rotated 90° counter-clockwise (reading bottom to top), its glyphs' top edge on the
/// left at `x`, ending at `y`.
pub fn text_vertical(img: &mut RgbImage, x: i64, y: i64, text: &str, scale: usize, rgb: [u8; 3]) {
    let s = scale as i64;
    for (i, ch) in text.chars().enumerate() {
        let gy = y - i as i64 * (GLYPH_W as i64 + 1) * s;
        for (row, col) in glyph_pixels(ch) {
            let (px, py) = (x + row * s, gy - (col + 1) * s);
            fill_rect(img, px, py, px + s, py + s, rgb);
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

#[cfg(test)]
mod tests {
    use super::*;

    const WHITE: [u8; 3] = [255, 255, 255];
    const BLACK: [u8; 3] = [0, 0, 0];

    #[test]
    fn text_draws_the_glyph_pixels() {
        let mut c = RgbImage::filled(20, 10, WHITE);
        text(&mut c, 0, 0, "1", 1, BLACK);
        // '1' row 0 is 0x04: only column 2 set.
        assert_eq!(c.get_checked(2, 0), Some(BLACK));
        assert_eq!(c.get_checked(1, 0), Some(WHITE));
        // Row 6 is 0x0E: columns 1..=3.
        assert!((1..=3).all(|x| c.get_checked(x, 6) == Some(BLACK)));
        assert_eq!(c.get_checked(4, 6), Some(WHITE));
        assert_eq!(text_width("12", 2), 24);
        // Vertical: the glyph's top row is the leftmost column, read bottom to top.
        let mut v = RgbImage::filled(10, 20, WHITE);
        text_vertical(&mut v, 0, 10, "1", 1, BLACK);
        assert_eq!(v.get_checked(0, 7), Some(BLACK));
        assert_eq!(v.get_checked(0, 8), Some(WHITE));
    }

    #[test]
    fn rects_clip_and_lines_and_panels_land_where_asked() {
        let mut c = RgbImage::filled(8, 6, WHITE);
        fill_rect(&mut c, -3, -3, 2, 2, BLACK);
        assert_eq!(c.get(1, 1), BLACK);
        assert_eq!(c.get(2, 1), WHITE);
        fill_rect(&mut c, 6, 4, 100, 100, BLACK);
        assert_eq!(c.get(7, 5), BLACK);
        let mut l = RgbImage::filled(10, 5, WHITE);
        line_square(&mut l, [1.0, 2.0], [8.0, 2.0], 1, BLACK);
        assert!((1..=8).all(|x| l.get(x, 2) == BLACK));
        assert_eq!(l.get(0, 2), WHITE);
        assert_eq!(l.get(4, 1), WHITE);
        let (a, b) = (RgbImage::filled(2, 1, [1, 1, 1]), RgbImage::filled(1, 2, [2, 2, 2]));
        let h = hcat(&[a.clone(), b.clone()]);
        assert_eq!((h.width, h.height), (3, 2));
        assert_eq!([h.get(1, 0), h.get(2, 1), h.get(0, 1)], [[1; 3], [2; 3], [20; 3]]);
        let v = vcat(&[a, b]);
        assert_eq!((v.width, v.height), (2, 3));
        assert_eq!([v.get(1, 0), v.get(0, 2), v.get(1, 2)], [[1; 3], [2; 3], [0; 3]]);
    }
}
