//! Image preprocessing for the frame encoders (`docs/encoders.md`): resize the shortest side, center crop, scale to [0, 1], normalise with the ImageNet
//! mean/std (MAE and DINOv2), channel-first output.
//!
//! Resampling is separable with PIL's filter definitions (bicubic a = −0.5 or triangle, support
//! widened by the scale when downscaling, i.e. antialiased), computed in f32 without PIL's
//! intermediate 8-bit rounding, so values agree with PIL to about one grey level, not bit for bit.

use burn::config::Config;

use crate::error::EncoderError;

/// ImageNet mean (RGB).
pub const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
/// ImageNet standard deviation (RGB).
pub const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];

/// Resampling filter.
#[derive(Config, Debug, Copy, PartialEq, Eq)]
pub enum Resample {
    /// Triangle filter (PIL `BILINEAR`).
    Bilinear,
    /// Cubic convolution a = −0.5 (PIL `BICUBIC`, the reference pipelines' choice).
    Bicubic,
}

/// Resize → center crop → normalise.
#[derive(Config, Debug, PartialEq)]
pub struct PreprocessConfig {
    /// The shortest side is resized to this many pixels (aspect kept, long side truncated as
    /// torchvision's `Resize(int)`).
    pub resize_shortest: usize,
    /// Side of the square center crop (the encoder's input size; ≤ `resize_shortest`).
    pub crop: usize,
    /// Per-channel mean subtracted after scaling to [0, 1].
    #[config(default = "IMAGENET_MEAN")]
    pub mean: [f32; 3],
    /// Per-channel standard deviation divided by.
    #[config(default = "IMAGENET_STD")]
    pub std: [f32; 3],
    /// Filter.
    #[config(default = "Resample::Bicubic")]
    pub resample: Resample,
}

impl PreprocessConfig {
    /// The ImageNet evaluation transform for an encoder with input `crop`: shortest side to
    /// `round(crop · 256 / 224)`, center crop `crop`, bicubic (224 → 256/224, 196 → 224/196).
    pub fn imagenet_eval(crop: usize) -> Self {
        let resize = ((crop as f64) * 256.0 / 224.0).round() as usize;
        PreprocessConfig::new(resize, crop)
    }

    /// Output values per image (`3 · crop²`).
    pub fn output_len(&self) -> usize {
        3 * self.crop * self.crop
    }
}

/// A borrowed RGB8 image, row-major, 3 bytes per pixel.
#[derive(Debug, Clone, Copy)]
pub struct RgbView<'a> {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `height · width · 3` bytes.
    pub data: &'a [u8],
}

/// Filter kernel value and support radius.
fn filter(kind: Resample, x: f64) -> f64 {
    let x = x.abs();
    match kind {
        Resample::Bilinear => (1.0 - x).max(0.0),
        Resample::Bicubic => {
            const A: f64 = -0.5;
            if x < 1.0 {
                ((A + 2.0) * x - (A + 3.0)) * x * x + 1.0
            } else if x < 2.0 {
                ((A * x - 5.0 * A) * x + 8.0 * A) * x - 4.0 * A
            } else {
                0.0
            }
        }
    }
}

fn support(kind: Resample) -> f64 {
    match kind {
        Resample::Bilinear => 1.0,
        Resample::Bicubic => 2.0,
    }
}

/// Taps of one axis: for output pixels `first..first+count` of a resize `n_in → n_out`,
/// `(first input index, normalised weights)`.
fn taps(kind: Resample, n_in: usize, n_out: usize, first: usize, count: usize) -> Vec<(usize, Vec<f32>)> {
    let scale = n_in as f64 / n_out as f64;
    let fscale = scale.max(1.0);
    let radius = support(kind) * fscale;
    (first..first + count)
        .map(|o| {
            let center = (o as f64 + 0.5) * scale;
            let lo = ((center - radius).floor().max(0.0)) as usize;
            let hi = ((center + radius).ceil() as usize).min(n_in);
            let mut w: Vec<f64> =
                (lo..hi).map(|i| filter(kind, (i as f64 + 0.5 - center) / fscale)).collect();
            let sum: f64 = w.iter().sum();
            if sum != 0.0 {
                w.iter_mut().for_each(|v| *v /= sum);
            }
            (lo, w.into_iter().map(|v| v as f32).collect())
        })
        .collect()
}

/// Output size of "resize the shortest side to `s`" for a `w × h` image.
pub fn resized_size(w: usize, h: usize, s: usize) -> (usize, usize) {
    if w <= h {
        (s, (s as f64 * h as f64 / w as f64) as usize)
    } else {
        ((s as f64 * w as f64 / h as f64) as usize, s)
    }
}

/// Preprocesses one image into `out` (`[3, crop, crop]` channel-first, normalised).
pub fn preprocess_into(
    img: RgbView<'_>,
    cfg: &PreprocessConfig,
    out: &mut [f32],
) -> crate::error::Result<()> {
    let (w, h) = (img.width, img.height);
    if w == 0 || h == 0 || img.data.len() != w * h * 3 {
        return Err(EncoderError::Input(format!(
            "image {w}×{h} with {} bytes (expected {})",
            img.data.len(),
            w * h * 3
        )));
    }
    if cfg.crop == 0 || cfg.crop > cfg.resize_shortest {
        return Err(EncoderError::Config(format!(
            "crop {} must be in 1..={}",
            cfg.crop, cfg.resize_shortest
        )));
    }
    if out.len() != cfg.output_len() {
        return Err(EncoderError::Input(format!(
            "output buffer of {} values, need {}",
            out.len(),
            cfg.output_len()
        )));
    }
    let (rw, rh) = resized_size(w, h, cfg.resize_shortest);
    let c = cfg.crop;
    let left = ((rw - c) as f64 / 2.0).round() as usize;
    let top = ((rh - c) as f64 / 2.0).round() as usize;
    let tx = taps(cfg.resample, w, rw, left, c);
    let ty = taps(cfg.resample, h, rh, top, c);
    // Horizontal pass over the needed input rows: [h, c, 3].
    let rows_lo = ty.iter().map(|(lo, _)| *lo).min().unwrap_or(0);
    let rows_hi = ty.iter().map(|(lo, wts)| lo + wts.len()).max().unwrap_or(0);
    let mut tmp = vec![0f32; (rows_hi - rows_lo) * c * 3];
    for y in rows_lo..rows_hi {
        let src = &img.data[y * w * 3..(y + 1) * w * 3];
        let dst = &mut tmp[(y - rows_lo) * c * 3..(y - rows_lo + 1) * c * 3];
        for (ox, (lo, wts)) in tx.iter().enumerate() {
            let mut acc = [0f32; 3];
            for (k, wt) in wts.iter().enumerate() {
                let p = &src[(lo + k) * 3..(lo + k) * 3 + 3];
                acc[0] += wt * f32::from(p[0]);
                acc[1] += wt * f32::from(p[1]);
                acc[2] += wt * f32::from(p[2]);
            }
            dst[ox * 3..ox * 3 + 3].copy_from_slice(&acc);
        }
    }
    // Vertical pass, clamp to [0, 255] as an 8-bit image would be, normalise, channel-first.
    let scale: [f32; 3] = std::array::from_fn(|ch| 1.0 / (255.0 * cfg.std[ch]));
    let shift: [f32; 3] = std::array::from_fn(|ch| cfg.mean[ch] / cfg.std[ch]);
    for (oy, (lo, wts)) in ty.iter().enumerate() {
        for ox in 0..c {
            let mut acc = [0f32; 3];
            for (k, wt) in wts.iter().enumerate() {
                let p = &tmp[((lo + k - rows_lo) * c + ox) * 3..((lo + k - rows_lo) * c + ox) * 3 + 3];
                acc[0] += wt * p[0];
                acc[1] += wt * p[1];
                acc[2] += wt * p[2];
            }
            for ch in 0..3 {
                out[ch * c * c + oy * c + ox] = acc[ch].clamp(0.0, 255.0) * scale[ch] - shift[ch];
            }
        }
    }
    Ok(())
}

/// Preprocesses one image (`[3, crop, crop]`).
pub fn preprocess(img: RgbView<'_>, cfg: &PreprocessConfig) -> crate::error::Result<Vec<f32>> {
    let mut out = vec![0.0; cfg.output_len()];
    preprocess_into(img, cfg, &mut out)?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_image_normalises_exactly() {
        let data = vec![128u8; 50 * 40 * 3];
        let cfg = PreprocessConfig::imagenet_eval(32);
        let out = preprocess(RgbView { width: 50, height: 40, data: &data }, &cfg).expect("preprocess");
        assert_eq!(out.len(), 3 * 32 * 32);
        for ch in 0..3 {
            let want = (128.0 / 255.0 - IMAGENET_MEAN[ch]) / IMAGENET_STD[ch];
            for v in &out[ch * 1024..(ch + 1) * 1024] {
                assert!((v - want).abs() < 1e-5, "{v} vs {want}");
            }
        }
    }

    #[test]
    fn same_size_is_identity_and_crop_is_centered() {
        // 6×4 image, resize shortest to 4 (no-op), crop 4 → columns 1..5.
        let (w, h) = (6usize, 4usize);
        let data: Vec<u8> = (0..w * h * 3).map(|i| ((i / 3) * 10) as u8).collect();
        let cfg = PreprocessConfig::new(4, 4).with_mean([0.0; 3]).with_std([1.0 / 255.0; 3]);
        let out = preprocess(RgbView { width: w, height: h, data: &data }, &cfg).expect("preprocess");
        for y in 0..4 {
            for x in 0..4 {
                let want = ((y * w + x + 1) * 10) as f32;
                assert!((out[y * 4 + x] - want).abs() < 1e-3, "({x},{y}) {} vs {want}", out[y * 4 + x]);
            }
        }
    }

    #[test]
    fn bad_inputs_are_errors() {
        let cfg = PreprocessConfig::new(8, 8);
        assert!(preprocess(RgbView { width: 4, height: 4, data: &[0; 10] }, &cfg).is_err());
        let cfg = PreprocessConfig::new(8, 9);
        assert!(preprocess(RgbView { width: 4, height: 4, data: &[0; 48] }, &cfg).is_err());
    }
}
