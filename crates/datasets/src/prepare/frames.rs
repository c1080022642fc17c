//! Frames of a prepared episode: copied from extracted image files, or decoded from a video by the
//! `ffmpeg` program.
//!
//! A frame source is either an image file (JPEG or PNG) or a frame index of a video. Image files
//! are copied byte for byte when every frame of a camera has the same format (no re-encoding, so
//! preparing millions of frames stays I/O-bound) and re-encoded as PNG otherwise. Videos are
//! decoded by running `ffmpeg` (the `EXO2EGOPOSE_FFMPEG` environment variable names another
//! binary); when it is not installed the error says so and how to give extracted frames instead.
//! Every frame's size is checked against the size its camera states, and a mismatch is refused,
//! naming the frame.

use crate::error::{DatasetError, Result};
use crate::format::frame_path;
use std::path::{Path, PathBuf};
use std::process::Command;

/// Where one frame comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum FrameSrc {
    /// An image file (`.jpg`, `.jpeg` or `.png`).
    File(PathBuf),
    /// Frame `index` (0-based, in decoding order) of a video file.
    Video {
        /// The video file.
        path: PathBuf,
        /// The frame index.
        index: usize,
    },
}

impl FrameSrc {
    /// The file the frame is read from.
    pub fn path(&self) -> &Path {
        match self {
            FrameSrc::File(p) => p,
            FrameSrc::Video { path, .. } => path,
        }
    }
}

/// The environment variable naming the ffmpeg binary (default `ffmpeg` on `PATH`).
pub const FFMPEG_ENV: &str = "EXO2EGOPOSE_FFMPEG";

fn image_ext(p: &Path) -> Option<&'static str> {
    match p.extension()?.to_str()?.to_ascii_lowercase().as_str() {
        "jpg" | "jpeg" => Some("jpg"),
        "png" => Some("png"),
        _ => None,
    }
}

/// Writes the frames of one camera into `dir/<sub>/000000.<ext>` …, checking each frame's size
/// against `size` (width, height); `(0, 0)` means "not stated": every frame must then have the
/// size of the first. Returns the extension used and the frame size. `episode` and `field` name the
/// camera in errors (e.g. `ego.frames`).
pub fn write_frames(
    frames: &[FrameSrc],
    size: (u32, u32),
    dir: &Path,
    sub: &str,
    episode: &str,
    field: &str,
) -> Result<(String, (u32, u32))> {
    let out = dir.join(sub);
    std::fs::create_dir_all(&out).map_err(|e| DatasetError::io(&out, e))?;
    let err = |p: &Path, t: usize, m: String| DatasetError::new(p, m).episode(episode).frame(t).field(field);
    let files: Option<Vec<&'static str>> = frames
        .iter()
        .map(|f| match f {
            FrameSrc::File(p) => image_ext(p),
            FrameSrc::Video { .. } => None,
        })
        .collect();
    let copy_ext = files.and_then(|e| e.first().copied().filter(|x| e.iter().all(|y| y == x)));
    let ext = copy_ext.unwrap_or("png");
    let stated = size != (0, 0);
    let mut size = size;
    let mut check = |p: &Path, t: usize, (w, h): (u32, u32)| {
        if size == (0, 0) {
            size = (w, h);
        }
        if (w, h) == size {
            Ok(())
        } else if stated {
            Err(err(p, t, format!("frame is {w}×{h}, the camera says {}×{}", size.0, size.1)))
        } else {
            Err(err(p, t, format!("frame is {w}×{h}, the camera's first frame is {}×{}", size.0, size.1)))
        }
    };
    // Videos: decode every needed frame of each video with one ffmpeg call.
    let mut decoded: std::collections::BTreeMap<(PathBuf, usize), PathBuf> = Default::default();
    let mut videos: std::collections::BTreeMap<&Path, Vec<usize>> = Default::default();
    for f in frames {
        if let FrameSrc::Video { path, index } = f {
            videos.entry(path).or_default().push(*index);
        }
    }
    let scratch = dir.join(format!(".{sub}-decode"));
    for (video, idx) in &videos {
        let lo = *idx.iter().min().unwrap_or(&0);
        let hi = *idx.iter().max().unwrap_or(&0);
        let tmp = scratch.join(decoded.len().to_string());
        decode_video(video, lo, hi, &tmp)?;
        for &i in idx {
            decoded.insert((video.to_path_buf(), i), tmp.join(format!("{i:06}.png")));
        }
    }
    for (t, f) in frames.iter().enumerate() {
        let target = frame_path(dir, sub, t, ext);
        match f {
            FrameSrc::File(p) => {
                let dims = ::image::image_dimensions(p).map_err(|e| match e {
                    ::image::ImageError::IoError(io) => err(p, t, format!("cannot read frame: {io}")),
                    other => err(p, t, format!("not a readable image: {other}")),
                })?;
                check(p, t, dims)?;
                if copy_ext.is_some() {
                    std::fs::copy(p, &target).map_err(|e| err(p, t, format!("cannot copy frame: {e}")))?;
                } else {
                    let img = crate::image::read_image(p).map_err(|e| err(p, t, e.message))?;
                    crate::image::write_png(&target, &img)?;
                }
            }
            FrameSrc::Video { path, index } => {
                let src = &decoded[&(path.clone(), *index)];
                if !src.is_file() {
                    return Err(err(path, t, format!("the video has no frame {index}")));
                }
                let dims = ::image::image_dimensions(src)
                    .map_err(|e| err(path, t, format!("ffmpeg wrote an unreadable frame {index}: {e}")))?;
                check(path, t, dims)?;
                std::fs::copy(src, &target).map_err(|e| DatasetError::io(&target, e))?;
            }
        }
    }
    if scratch.exists() {
        std::fs::remove_dir_all(&scratch).map_err(|e| DatasetError::io(&scratch, e))?;
    }
    Ok((ext.to_string(), size))
}

/// Decodes frames `lo..=hi` of `video` into `out/<index:06>.png` with ffmpeg.
fn decode_video(video: &Path, lo: usize, hi: usize, out: &Path) -> Result<()> {
    if !video.is_file() {
        return Err(DatasetError::new(video, "video file is missing"));
    }
    std::fs::create_dir_all(out).map_err(|e| DatasetError::io(out, e))?;
    let bin = std::env::var_os(FFMPEG_ENV).unwrap_or_else(|| "ffmpeg".into());
    let pattern = out.join("%06d.png");
    let status = Command::new(&bin)
        .args(["-nostdin", "-v", "error", "-i"])
        .arg(video)
        .args(["-vf", &format!("select=between(n\\,{lo}\\,{hi})"), "-vsync", "0"])
        .args(["-start_number", &lo.to_string()])
        .arg(&pattern)
        .output();
    match status {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Err(DatasetError::new(
            video,
            format!(
                "decoding this video needs the `ffmpeg` program, which was not found ({}); install \
                 it, set {FFMPEG_ENV} to its path, or give extracted frames instead (docs/datasets.md)",
                Path::new(&bin).display()
            ),
        )),
        Err(e) => Err(DatasetError::new(video, format!("cannot run ffmpeg: {e}"))),
        Ok(o) if !o.status.success() => Err(DatasetError::new(
            video,
            format!("ffmpeg failed ({}): {}", o.status, String::from_utf8_lossy(&o.stderr).trim()),
        )),
        Ok(_) => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::image::{RgbImage, write_png};

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("e2e-frames-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).expect("tmp dir");
        d
    }

    #[test]
    fn files_are_copied_and_sizes_checked() {
        let d = tmp("copy");
        let a = d.join("a.png");
        write_png(&a, &RgbImage::filled(4, 3, [9, 9, 9])).expect("png");
        let ext = write_frames(
            &[FrameSrc::File(a.clone()), FrameSrc::File(a.clone())],
            (4, 3),
            &d,
            "ego",
            "e",
            "ego",
        )
        .expect("writes");
        assert_eq!(ext, ("png".to_string(), (4, 3)));
        assert_eq!(std::fs::read(d.join("ego/000001.png")).expect("copied"), std::fs::read(&a).expect("src"));
        let e = write_frames(&[FrameSrc::File(a.clone())], (5, 3), &d, "ego2", "e", "ego.frames")
            .expect_err("size");
        assert_eq!((e.frame, e.field.as_deref()), (Some(0), Some("ego.frames")));
        assert!(e.message.contains("4×3") && e.message.contains("5×3"), "{e}");
        let e = write_frames(&[FrameSrc::File(d.join("missing.jpg"))], (4, 3), &d, "ego3", "e", "ego")
            .expect_err("missing");
        assert!(e.to_string().contains("missing.jpg"), "{e}");
    }

    #[test]
    fn a_missing_ffmpeg_is_a_clear_error() {
        let d = tmp("ffmpeg");
        let v = d.join("v.mp4");
        std::fs::write(&v, b"not a video").expect("write");
        temp_env_ffmpeg(&d.join("no-such-ffmpeg"), || {
            let e = write_frames(
                &[FrameSrc::Video { path: v.clone(), index: 0 }],
                (4, 3),
                &d,
                "exo",
                "e",
                "exo[0].frames",
            )
            .expect_err("no ffmpeg");
            assert!(e.message.contains("needs the `ffmpeg` program"), "{e}");
        });
    }

    fn temp_env_ffmpeg(bin: &Path, f: impl FnOnce()) {
        // Environment changes are process-wide; this crate's tests touch this variable only here.
        // `set_var` is unsafe in edition 2024, and the crate forbids unsafe code, so the test runs
        // the check in a child process instead when the variable is not already set.
        if std::env::var_os(FFMPEG_ENV).is_some() {
            f();
            return;
        }
        let exe = std::env::current_exe().expect("test binary");
        let out = Command::new(exe)
            .args(["--exact", "prepare::frames::tests::a_missing_ffmpeg_is_a_clear_error", "--nocapture"])
            .env(FFMPEG_ENV, bin)
            .output()
            .expect("runs the test binary");
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stdout));
        assert!(String::from_utf8_lossy(&out.stdout).contains("1 passed"));
    }
}
