//! Forecasting as a library call: the next T̄ poses of one episode from the
//! history ending at frame t (the last min(t+1, L) frames, the instruction active at t, the
//! poses), and the overlay figure of `exo2egopose forecast --png`.

use burn::tensor::Device;
use datasets::image::RgbImage;
use datasets::window::EvalSample;
use hands::{NUM_JOINTS, Pose, Validity};
use models::Forecaster;

use crate::data::{SplitData, for_each_batch};
use crate::evaluate::EvalError;

/// The forecast of one episode at one time.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseForecast {
    /// Episode id.
    pub episode: String,
    /// The last observed frame.
    pub t: usize,
    /// Frames of history used (min(t+1, L)).
    pub history: usize,
    /// The instruction used as language input, if the episode has any.
    pub instruction: Option<String>,
    /// Forecast poses of frames t+1..t+T̄, mm, each in the ego camera of its own frame.
    pub pred: Vec<Pose>,
    /// Forecast validity probabilities.
    pub pred_valid: Vec<[f32; NUM_JOINTS]>,
    /// Ground truth of the future frames inside the episode (fewer than T̄ near its end).
    pub gt: Vec<(Pose, Validity)>,
    /// The last observation and its validity.
    pub last_obs: (Pose, Validity),
}

/// Forecasts episode `episode` (index into `data`) at frame `t` with `method`.
pub fn forecast_at(
    method: &dyn Forecaster,
    data: &SplitData,
    episode: usize,
    t: usize,
    device: &Device,
) -> Result<PoseForecast, EvalError> {
    let spec = data.dims.spec;
    let e = data.episodes.get(episode).ok_or_else(|| EvalError::Output {
        method: method.name().into(),
        message: format!("no episode {episode} (the split has {})", data.episodes.len()),
    })?;
    let ep = &e.episode;
    let n = ep.num_frames();
    if t >= n {
        return Err(EvalError::Output {
            method: method.name().into(),
            message: format!("t = {t} is past the last frame {} of episode {}", n.saturating_sub(1), ep.id()),
        });
    }
    let s = EvalSample { episode, t };
    let window = s.window(n, spec);
    let mut result = None;
    for_each_batch(data, &[vec![window]], 1, |_, hb| -> Result<(), EvalError> {
        let out = method
            .forward(&hb.to_batch(device).inputs, false)
            .map_err(|source| EvalError::Model { method: method.name().into(), source })?;
        let read = |t: burn::tensor::TensorData| -> Result<Vec<f32>, EvalError> {
            t.convert::<f32>()
                .try_to_vec::<f32>()
                .map_err(|e| EvalError::Output { method: method.name().into(), message: format!("{e:?}") })
        };
        let pose = read(out.pose.into_data())?;
        let prob = read(burn::tensor::activation::sigmoid(out.validity_logits).into_data())?;
        result = Some((pose, prob));
        Ok(())
    })?;
    let Some((pose, prob)) = result else { unreachable!("one batch was consumed") };
    let (l, h) = (spec.len, spec.horizon);
    let p = s.position(spec);
    let mut pred = Vec::with_capacity(h);
    let mut pred_valid = Vec::with_capacity(h);
    for k in 0..h {
        let base = (p * h + k) * NUM_JOINTS;
        debug_assert!(base + NUM_JOINTS <= l * h * NUM_JOINTS);
        pred.push(std::array::from_fn(|j| std::array::from_fn(|c| pose[(base + j) * 3 + c] * 1000.0)));
        pred_valid.push(std::array::from_fn(|j| prob[base + j]));
    }
    Ok(PoseForecast {
        episode: ep.id().to_string(),
        t,
        history: window.valid_len,
        instruction: ep.instruction_index_at(t).map(|i| ep.meta.instructions[i].text.clone()),
        pred,
        pred_valid,
        gt: (t + 1..(t + 1 + h).min(n)).map(|g| (ep.poses[g], ep.valid[g])).collect(),
        last_obs: (ep.poses[t], ep.valid[t]),
    })
}

/// Colours of the forecast (saturated) and the ground truth (light), per hand (right, left).
pub const PRED_RGB: [[u8; 3]; 2] = [[255, 40, 40], [40, 90, 255]];
/// Ground-truth colours.
pub const GT_RGB: [[u8; 3]; 2] = [[120, 255, 120], [255, 255, 90]];

/// The overlay figure: one row per future step in `steps` (1-based k, those inside the episode),
/// each the ego frame t+k and the exo view(s) with the forecast (red / blue) and the ground truth
/// (green / yellow) drawn with the cameras of frame t+k, upscaled by `scale`.
pub fn overlay_figure(
    data: &SplitData,
    episode: usize,
    f: &PoseForecast,
    steps: &[usize],
    scale: u32,
) -> Result<RgbImage, datasets::DatasetError> {
    let ep = &data.episodes[episode].episode;
    let mut rows = Vec::new();
    for &k in steps {
        if k == 0 || k > f.pred.len() || f.t + k >= ep.num_frames() {
            continue;
        }
        let (gt, gv) = &f.gt[k - 1];
        let pv: Validity = std::array::from_fn(|j| gv[j] || f.pred_valid[k - 1][j] > 0.5);
        rows.push(datasets::draw::overlay(
            ep,
            f.t + k,
            scale,
            &[(gt, gv, GT_RGB), (&f.pred[k - 1], &pv, PRED_RGB)],
        )?);
    }
    Ok(datasets::draw::vcat(&rows))
}
