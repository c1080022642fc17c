//! RGB8 images, the workspace's one raster type: frames read from PNG/JPEG files, synthetic
//! renders, overlays and plots ([`crate::draw`] draws on it), encoded as PNG and written
//! atomically.

use crate::error::{DatasetError, Result};
use std::path::Path;
use util::fsio::write_atomic;

/// An 8-bit RGB image, row-major, `data.len() == width * height * 3`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RgbImage {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Pixels, `[height][width][rgb]`.
    pub data: Vec<u8>,
}

impl RgbImage {
    /// A `width × height` image filled with one colour.
    pub fn filled(width: u32, height: u32, rgb: [u8; 3]) -> Self {
        let data = rgb.iter().copied().cycle().take(width as usize * height as usize * 3).collect();
        RgbImage { width, height, data }
    }

    /// The pixel at `(x, y)`.
    ///
    /// # Panics
    /// If `(x, y)` is outside the image.
    pub fn get(&self, x: u32, y: u32) -> [u8; 3] {
        let i = (y as usize * self.width as usize + x as usize) * 3;
        [self.data[i], self.data[i + 1], self.data[i + 2]]
    }

    /// The pixel at `(x, y)`, or `None` outside the image.
    pub fn get_checked(&self, x: u32, y: u32) -> Option<[u8; 3]> {
        (x < self.width && y < self.height).then(|| self.get(x, y))
    }

    /// Sets the pixel at `(x, y)`; ignored outside the image.
    pub fn put(&mut self, x: i64, y: i64, rgb: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as u32) < self.width && (y as u32) < self.height {
            let i = (y as usize * self.width as usize + x as usize) * 3;
            self.data[i..i + 3].copy_from_slice(&rgb);
        }
    }
}

/// Reads a PNG or JPEG frame as RGB8.
pub fn read_image(path: &Path) -> Result<RgbImage> {
    let bytes = std::fs::read(path).map_err(|e| DatasetError::io(path, e))?;
    let img = image::load_from_memory(&bytes)
        .map_err(|e| DatasetError::new(path, format!("cannot decode image: {e}")))?
        .to_rgb8();
    Ok(RgbImage { width: img.width(), height: img.height(), data: img.into_raw() })
}

/// How hard the PNG encoder compresses; the decoded pixels are the same either way.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PngCompression {
    /// Fast, larger files: frames, written by the thousand.
    Fast,
    /// The encoder's balanced default, smaller files: figures.
    Balanced,
}

/// Encodes an image as PNG with [`PngCompression::Fast`] (deterministic bytes for the same
/// pixels).
pub fn encode_png(img: &RgbImage) -> Vec<u8> {
    encode_png_with(img, PngCompression::Fast)
}

/// Encodes an image as PNG (deterministic bytes for the same pixels and compression).
pub fn encode_png_with(img: &RgbImage, compression: PngCompression) -> Vec<u8> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, img.width, img.height);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        enc.set_compression(match compression {
            PngCompression::Fast => png::Compression::Fast,
            PngCompression::Balanced => png::Compression::Balanced,
        });
        // Writing into a Vec cannot fail for a consistent image; a mismatch is an internal bug.
        let mut w = enc.write_header().expect("PNG header into memory");
        w.write_image_data(&img.data).expect("PNG data length matches width × height × 3");
    }
    out
}

/// Writes an image as PNG, atomically.
pub fn write_png(path: &Path, img: &RgbImage) -> Result<()> {
    write_atomic(path, &encode_png(img)).map_err(|e| DatasetError::io(path, e))
}

/// Encodes an image as baseline JPEG at `quality` (1–100).
pub fn encode_jpeg(img: &RgbImage, quality: u8) -> Vec<u8> {
    let mut out = Vec::new();
    let mut enc = ::image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, quality.clamp(1, 100));
    // Encoding into a Vec cannot fail for a consistent image; a mismatch is an internal bug.
    enc.encode(&img.data, img.width, img.height, ::image::ExtendedColorType::Rgb8)
        .expect("JPEG data length matches width × height × 3");
    out
}

/// Writes an image as JPEG (quality 90), atomically.
pub fn write_jpeg(path: &Path, img: &RgbImage) -> Result<()> {
    write_atomic(path, &encode_jpeg(img, 90)).map_err(|e| DatasetError::io(path, e))
}

/// The image resampled to `width × height` with an area-weighted box filter: each output pixel is
/// the mean of the source area it covers, a source pixel weighted by the part of it inside that
/// area (so a 64 → 16 reduction averages 4 × 4 blocks, and 96 → 16 averages 6 × 6). Row-major
/// `[height][width][rgb]`, values 0–255; empty when either size is 0.
pub fn box_resample(img: &RgbImage, width: u32, height: u32) -> Vec<f32> {
    if width == 0 || height == 0 || img.width == 0 || img.height == 0 {
        return Vec::new();
    }
    let xs = box_weights(img.width, width);
    let ys = box_weights(img.height, height);
    let mut out = Vec::with_capacity(width as usize * height as usize * 3);
    for wy in &ys {
        for wx in &xs {
            let mut acc = [0f64; 3];
            for &(sy, ky) in wy {
                for &(sx, kx) in wx {
                    let p = img.get(sx, sy);
                    for c in 0..3 {
                        acc[c] += ky * kx * f64::from(p[c]);
                    }
                }
            }
            out.extend(acc.iter().map(|v| *v as f32));
        }
    }
    out
}

/// Per output index along one axis (`src` source pixels onto `dst`), the source pixels it covers
/// with their normalised weights (overlap of `[s, s+1)` with the output's span, over the span).
fn box_weights(src: u32, dst: u32) -> Vec<Vec<(u32, f64)>> {
    let span = f64::from(src) / f64::from(dst);
    (0..dst)
        .map(|i| {
            let (lo, hi) = (f64::from(i) * span, f64::from(i + 1) * span);
            let first = lo.floor() as u32;
            let last = (hi.ceil() as u32).min(src);
            (first..last)
                .filter_map(|s| {
                    let w = (hi.min(f64::from(s) + 1.0) - lo.max(f64::from(s))) / span;
                    (w > 1e-12).then_some((s, w))
                })
                .collect()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_resample_averages_blocks_and_weights_partial_pixels() {
        // 4 × 2 image: left half (x < 2) black, right half white; to 2 × 1 = block means.
        let mut img = RgbImage::filled(4, 2, [0, 0, 0]);
        for y in 0..2 {
            img.put(2, y, [255, 255, 255]);
            img.put(3, y, [255, 255, 255]);
        }
        assert_eq!(box_resample(&img, 2, 1), vec![0.0, 0.0, 0.0, 255.0, 255.0, 255.0]);
        // 3 → 2 columns: the middle source column is split half/half between the outputs.
        let mut img = RgbImage::filled(3, 1, [0, 0, 0]);
        img.put(1, 0, [90, 30, 0]);
        let out = box_resample(&img, 2, 1);
        // Each output spans 1.5 source pixels: 1 black + 0.5 of the middle one.
        let want = [30.0, 10.0, 0.0, 30.0, 10.0, 0.0];
        assert!(out.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-4), "{out:?}");
        // A constant image stays constant; sizes and the empty case.
        let img = RgbImage::filled(7, 5, [10, 20, 30]);
        let out = box_resample(&img, 3, 2);
        assert_eq!(out.len(), 3 * 2 * 3);
        assert!(out.chunks(3).all(|p| (p[0] - 10.0).abs() < 1e-4 && (p[2] - 30.0).abs() < 1e-4));
        assert!(box_resample(&img, 0, 2).is_empty());
    }
}
