//! rerun recordings (`.rrd`) of an episode and, optionally, a forecast in it: what `viz --rrd`,
//! `forecast --rrd` and `eval --rrd` write (cargo feature `rerun`; docs/viewer.md lists the entity
//! paths, colours and units).
//!
//! Everything is in one world frame (the dataset's world, metres) on the sequence timeline
//! `frame` (the ego frame index): the ego camera moves with each frame's extrinsic, the exo
//! cameras are static, and poses stored in the ego camera of their frame are mapped to the world
//! with that frame's extrinsic. A forecast made at frame t is logged at t as a trail (one segment
//! per joint and step, fading with the step), and each step k's skeleton at frame t + k.

use std::path::Path;

use datasets::format::Episode;
use hands::Pose;
use hands::camera::{Mat3, Rigid, Vec3};
use hands::joints::{Hand, NUM_HAND_JOINTS, bones};
use train::forecast::PoseForecast;

/// The timeline of every recording.
pub const TIMELINE: &str = "frame";
/// Colour of each hand (right, left); the ground truth draws it at full strength.
pub const HAND_RGB: [[u8; 3]; 2] = [[255, 120, 20], [30, 140, 255]];
/// Colour of forecast joints whose validity probability is below one half.
pub const UNSURE_RGB: [u8; 3] = [150, 150, 150];

/// What a recording holds, for the command to print.
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    /// Ego frames logged.
    pub frames: std::ops::RangeInclusive<usize>,
    /// Exo views logged.
    pub exo_views: usize,
    /// Whether a forecast is in it.
    pub forecast: bool,
}

/// The predicted skeleton's colour: the hand's colour dimmed.
fn dim(c: [u8; 3]) -> [u8; 3] {
    c.map(|x| (u16::from(x) * 11 / 20) as u8)
}

/// Columns of a row-major 3 × 3 matrix (rerun takes matrices column by column).
fn columns(m: &Mat3) -> [[f32; 3]; 3] {
    std::array::from_fn(|c| std::array::from_fn(|r| m[r][c] as f32))
}

/// The camera → world transform of a world → camera extrinsic, in metres.
fn camera_to_world(world_to_camera: &Rigid) -> rerun::Transform3D {
    let inv = world_to_camera.inverse();
    rerun::Transform3D::from_translation_mat3x3(inv.t.map(|x| (x / 1000.0) as f32), columns(&inv.r))
}

/// A pose in the ego camera of `ego` as world points (metres).
fn to_world(pose: &Pose, ego: &Rigid) -> [[f32; 3]; 42] {
    let world_from_ego = ego.inverse();
    std::array::from_fn(|j| {
        let p: Vec3 = pose[j].map(f64::from);
        world_from_ego.apply(p).map(|x| (x / 1000.0) as f32)
    })
}

/// The pinhole of `k` (pixels), image plane drawn `plane` metres in front of the camera.
fn pinhole(k: &hands::camera::Intrinsics, plane: f32) -> rerun::Pinhole {
    rerun::Pinhole::from_focal_length_and_resolution(
        [k.fx as f32, k.fy as f32],
        [k.width as f32, k.height as f32],
    )
    .with_principal_point([k.cx as f32, k.cy as f32])
    .with_image_plane_distance(plane)
}

/// Logs one hand's skeleton under `path`: its joints (where `shown`) as points with per-joint
/// colours, and its bones (both ends shown) as `path/bones`.
fn log_hand(
    rec: &rerun::RecordingStream,
    path: &str,
    world: &[[f32; 3]; 42],
    hand: Hand,
    shown: &[bool; 42],
    colours: &[[u8; 4]; 42],
    radius: f32,
) -> anyhow::Result<()> {
    let js: Vec<usize> = (hand.base()..hand.base() + NUM_HAND_JOINTS).filter(|&j| shown[j]).collect();
    rec.log(
        path,
        &rerun::Points3D::new(js.iter().map(|&j| world[j]))
            .with_colors(js.iter().map(|&j| {
                rerun::Color::from_unmultiplied_rgba(
                    colours[j][0],
                    colours[j][1],
                    colours[j][2],
                    colours[j][3],
                )
            }))
            .with_radii([radius])
            .with_keypoint_ids(js.iter().map(|&j| (j - hand.base()) as u16)),
    )?;
    let strips: Vec<[[f32; 3]; 2]> = bones()
        .into_iter()
        .filter(|&(a, b)| Hand::of_joint(a) == hand && shown[a] && shown[b])
        .map(|(a, b)| [world[a], world[b]])
        .collect();
    let c = colours[hand.base() + hands::joints::WRIST_IN_HAND];
    rec.log(
        format!("{path}/bones"),
        &rerun::LineStrips3D::new(strips)
            .with_colors([rerun::Color::from_unmultiplied_rgba(c[0], c[1], c[2], c[3])])
            .with_radii([radius * 0.5]),
    )?;
    Ok(())
}

fn rgba(c: [u8; 3], a: u8) -> [u8; 4] {
    [c[0], c[1], c[2], a]
}

/// Writes a recording of `ep`'s frames `frames` (and of `forecast`, when given) to `path`,
/// atomically (a temporary sibling renamed into place).
pub fn write_rrd(
    path: &Path,
    ep: &Episode,
    frames: std::ops::RangeInclusive<usize>,
    forecast: Option<&PoseForecast>,
) -> anyhow::Result<Summary> {
    use anyhow::Context;
    anyhow::ensure!(!path.exists(), "{} exists; choose another path", path.display());
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).with_context(|| format!("creating {}", parent.display()))?;
    }
    let tmp = util::fsio::temp_sibling(path);
    let result = record(&tmp, ep, frames, forecast);
    match result {
        Ok(s) => {
            std::fs::rename(&tmp, path)
                .with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))?;
            Ok(s)
        }
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            Err(e)
        }
    }
}

fn record(
    file: &Path,
    ep: &Episode,
    frames: std::ops::RangeInclusive<usize>,
    forecast: Option<&PoseForecast>,
) -> anyhow::Result<Summary> {
    use anyhow::Context;
    let n = ep.num_frames();
    anyhow::ensure!(n > 0 && *frames.end() < n, "episode {} has {n} frames, not {frames:?}", ep.id());
    let rec = rerun::RecordingStreamBuilder::new("exo2egopose")
        .recording_id(format!(
            "{}-{}",
            ep.id(),
            forecast.map_or("episode".to_string(), |f| format!("t{}", f.t))
        ))
        .save(file)
        .with_context(|| format!("opening {}", file.display()))?;
    // Static: the world's axes (the cameras are x right, y down, z forward), the cameras'
    // intrinsics and the exo cameras' poses.
    rec.log_static("world", &rerun::ViewCoordinates::RDF())?;
    let plane = 0.15;
    rec.log_static("world/ego/image", &pinhole(&ep.meta.ego.intrinsics, plane))?;
    for x in &ep.meta.exo {
        let base = format!("world/exo/{}", x.name);
        if let (Some(k), Some(e)) = (&x.intrinsics, &x.extrinsic) {
            rec.log_static(base.as_str(), &camera_to_world(&Rigid::from_3x4(e)))?;
            rec.log_static(format!("{base}/image"), &pinhole(k, plane))?;
        }
    }
    let gt_rgb: [[u8; 4]; 42] = std::array::from_fn(|j| rgba(HAND_RGB[j / NUM_HAND_JOINTS], 255));
    let mut last_text: Option<Option<String>> = None;
    for t in frames.clone() {
        rec.set_time_sequence(TIMELINE, t as i64);
        let ego = &ep.ego_extrinsics[t];
        rec.log("world/ego", &camera_to_world(ego))?;
        let img = ep.ego_frame_path(t);
        rec.log(
            "world/ego/image",
            &rerun::EncodedImage::from_file(&img).with_context(|| format!("reading {}", img.display()))?,
        )?;
        for (v, x) in ep.meta.exo.iter().enumerate() {
            let img = ep.exo_frame_path(v, ep.exo_time(v, t));
            // An exo view without a stored camera is shown as a 2D image outside the world.
            let at = if x.intrinsics.is_some() && x.extrinsic.is_some() {
                format!("world/exo/{}/image", x.name)
            } else {
                format!("exo/{}", x.name)
            };
            rec.log(
                at,
                &rerun::EncodedImage::from_file(&img)
                    .with_context(|| format!("reading {}", img.display()))?,
            )?;
        }
        let world = to_world(&ep.poses[t], ego);
        for hand in Hand::BOTH {
            let path = format!("world/hands/gt/{}", hand.name());
            log_hand(&rec, &path, &world, hand, &ep.valid[t], &gt_rgb, 0.006)?;
            let valid =
                ep.valid[t][hand.base()..hand.base() + NUM_HAND_JOINTS].iter().filter(|v| **v).count();
            rec.log(format!("validity/gt/{}", hand.name()), &rerun::Scalars::single(valid as f64))?;
        }
        let text = ep.instruction_at(t).map(|i| i.text.clone());
        if last_text.as_ref() != Some(&text) {
            rec.log(
                "instruction",
                &rerun::TextDocument::new(text.clone().unwrap_or_else(|| "(no instruction)".into())),
            )?;
            last_text = Some(text);
        }
    }
    if let Some(f) = forecast {
        log_forecast(&rec, ep, f)?;
    }
    rec.flush_blocking().with_context(|| format!("writing {}", file.display()))?;
    drop(rec);
    Ok(Summary { frames, exo_views: ep.meta.exo.len(), forecast: forecast.is_some() })
}

/// The ego extrinsic of frame `t`, or of the last frame for a forecast step past the episode.
fn extrinsic_at(ep: &Episode, t: usize) -> &Rigid {
    &ep.ego_extrinsics[t.min(ep.num_frames() - 1)]
}

fn log_forecast(rec: &rerun::RecordingStream, ep: &Episode, f: &PoseForecast) -> anyhow::Result<()> {
    let h = f.pred.len();
    let worlds: Vec<[[f32; 3]; 42]> =
        f.pred.iter().enumerate().map(|(k, p)| to_world(p, extrinsic_at(ep, f.t + 1 + k))).collect();
    let sure: Vec<[bool; 42]> = f.pred_valid.iter().map(|v| v.map(|p| p >= 0.5)).collect();
    // At frame t: the whole horizon as a trail per joint, from its last observed position (or
    // its first forecast one) through steps 1..T̄, each segment fading with its step.
    rec.set_time_sequence(TIMELINE, f.t as i64);
    let last = to_world(&f.last_obs.0, extrinsic_at(ep, f.t));
    for hand in Hand::BOTH {
        let mut strips = Vec::new();
        let mut colours = Vec::new();
        for j in hand.base()..hand.base() + NUM_HAND_JOINTS {
            let mut prev = f.last_obs.1[j].then_some(last[j]);
            for (k, w) in worlds.iter().enumerate() {
                if let Some(p) = prev {
                    strips.push([p, w[j]]);
                    let a = (230.0 - 190.0 * k as f64 / (h.max(2) - 1) as f64) as u8;
                    let c = dim(HAND_RGB[hand.base() / NUM_HAND_JOINTS]);
                    colours.push(rerun::Color::from_unmultiplied_rgba(c[0], c[1], c[2], a));
                }
                prev = Some(w[j]);
            }
        }
        rec.log(
            format!("world/forecast/trail/{}", hand.name()),
            &rerun::LineStrips3D::new(strips).with_colors(colours).with_radii([0.0015]),
        )?;
    }
    rec.log(
        "forecast/origin",
        &rerun::TextDocument::new(format!(
            "forecast made at frame {} from {} observed frames",
            f.t, f.history
        )),
    )?;
    // At frame t + k: step k's skeleton; cleared after the horizon.
    for (k, w) in worlds.iter().enumerate() {
        rec.set_time_sequence(TIMELINE, (f.t + 1 + k) as i64);
        let colours: [[u8; 4]; 42] = std::array::from_fn(|j| {
            if sure[k][j] { rgba(dim(HAND_RGB[j / NUM_HAND_JOINTS]), 220) } else { rgba(UNSURE_RGB, 160) }
        });
        for hand in Hand::BOTH {
            log_hand(
                rec,
                &format!("world/hands/pred/{}", hand.name()),
                w,
                hand,
                &[true; 42],
                &colours,
                0.005,
            )?;
            let n_sure = sure[k][hand.base()..hand.base() + NUM_HAND_JOINTS].iter().filter(|v| **v).count();
            rec.log(format!("validity/pred/{}", hand.name()), &rerun::Scalars::single(n_sure as f64))?;
        }
    }
    rec.set_time_sequence(TIMELINE, (f.t + 1 + h) as i64);
    rec.log("world/hands/pred", &rerun::Clear::recursive())?;
    rec.log("world/forecast", &rerun::Clear::recursive())?;
    Ok(())
}
