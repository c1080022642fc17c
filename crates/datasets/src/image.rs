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
