//! Running a method on the windows of the evaluation protocol (docs/design.md §3): every
//! evaluation sample of a split ([`forecast_split`], what `eval`, the demo and the validation of a
//! training run score), or one episode at one time ([`forecast_at`], `exo2egopose forecast`), and
//! the overlay figure of `exo2egopose forecast --png`.
//!
//! For every episode of the split and every t with `t + T̄ < num_frames`, the method runs on the
//! window of the last min(t+1, L) frames (right-padded) and its forecast at the window position of
//! t is read for frames t+1..t+T̄ (`datasets::window::eval_samples`). The forecasts come back as
//! `hands::metrics::ForecastSample`s in millimetres (each pose in the ego camera of its own frame),
//! the samples of the forecast file, with the ego camera's extrinsics of frames t..t+T̄ and its
//! visibility mask at t ([`forecast_sample`]). Scoring them is the `eval` crate's job (and
//! `hands::metrics`' for the validation of a training run).

use burn::tensor::Device;
use datasets::format::Episode;
use datasets::image::RgbImage;
use datasets::window::{EvalSample, Window, eval_samples};
use hands::metrics::ForecastSample;
use hands::{NUM_JOINTS, Pose, Validity};
use models::{Forecaster, ModelError};

use crate::data::{DataError, SplitData, for_each_batch};

/// Errors of running a method on evaluation windows ([`forecast_split`], [`forecast_at`]).
#[derive(Debug, thiserror::Error)]
pub enum ForecastError {
    /// Data loading.
    #[error(transparent)]
    Data(#[from] DataError),
    /// The method failed.
    #[error("{method}")]
    Model {
        /// Method name.
        method: String,
        /// The cause.
        #[source]
        source: ModelError,
    },
    /// A forecast came back with an unexpected size or non-finite values.
    #[error("{method}: {message}")]
    Output {
        /// Method name.
        method: String,
        /// What is wrong.
        message: String,
    },
    /// The split yields no evaluation sample (every episode shorter than T̄ + 1 frames).
    #[error("split `{split}` has no evaluation sample (every episode has at most {horizon} frames)")]
    NoSamples {
        /// The split.
        split: String,
        /// T̄.
        horizon: usize,
    },
}

/// The evaluation samples of a split, in episode order then time order.
pub fn split_samples(data: &SplitData) -> Vec<EvalSample> {
    eval_samples(&data.num_frames(), data.dims.spec)
}

/// Runs `method` on every evaluation sample of `data` (batches of `batch_size` windows built by
/// `workers` threads) and returns the forecasts with their ground truth, in mm.
pub fn forecast_split(
    method: &dyn Forecaster,
    data: &SplitData,
    device: &Device,
    batch_size: usize,
    workers: usize,
) -> Result<Vec<ForecastSample>, ForecastError> {
    let spec = data.dims.spec;
    let samples = split_samples(data);
    if samples.is_empty() {
        return Err(ForecastError::NoSamples { split: data.split.clone(), horizon: spec.horizon });
    }
    let chunks: Vec<&[EvalSample]> = samples.chunks(batch_size.max(1)).collect();
    let windows: Vec<Vec<Window>> = chunks
        .iter()
        .map(|c| c.iter().map(|s| s.window(data.episodes[s.episode].episode.num_frames(), spec)).collect())
        .collect();
    let mut out = Vec::with_capacity(samples.len());
    let name = method.name().to_string();
    for_each_batch(data, &windows, workers, |i, hb| -> Result<(), ForecastError> {
        let batch = hb.to_batch(device);
        let fo = method
            .forward(&batch.inputs, false)
            .map_err(|source| ForecastError::Model { method: name.clone(), source })?;
        let [b, l, h, j, c] = fo.pose.dims();
        if b != chunks[i].len() || l != spec.len || h != spec.horizon || j != NUM_JOINTS || c != 3 {
            return Err(ForecastError::Output {
                method: name.clone(),
                message: format!(
                    "forecast of shape {:?}, expected [{}, {}, {}, 42, 3]",
                    [b, l, h, j, c],
                    chunks[i].len(),
                    spec.len,
                    spec.horizon
                ),
            });
        }
        let pose: Vec<f32> = fo.pose.into_data().convert::<f32>().try_to_vec::<f32>().map_err(|e| {
            ForecastError::Output { method: name.clone(), message: format!("reading the forecast: {e:?}") }
        })?;
        let prob: Vec<f32> = burn::tensor::activation::sigmoid(fo.validity_logits)
            .into_data()
            .convert::<f32>()
            .try_to_vec::<f32>()
            .map_err(|e| ForecastError::Output {
                method: name.clone(),
                message: format!("reading validity: {e:?}"),
            })?;
        for (bi, s) in chunks[i].iter().enumerate() {
            let ep = &data.episodes[s.episode].episode;
            let p = s.position(spec);
            let mut pred = Vec::with_capacity(h);
            let mut pred_valid = Vec::with_capacity(h);
            for k in 0..h {
                let base = ((bi * l + p) * h + k) * NUM_JOINTS;
                let pk: Pose =
                    std::array::from_fn(|jj| std::array::from_fn(|cc| pose[(base + jj) * 3 + cc] * 1000.0));
                if pk.iter().flatten().any(|x| !x.is_finite()) {
                    return Err(ForecastError::Output {
                        method: name.clone(),
                        message: format!("non-finite forecast for episode {} t {}", ep.id(), s.t),
                    });
                }
                pred.push(pk);
                pred_valid.push(std::array::from_fn(|jj| prob[base + jj]));
            }
            out.push(forecast_sample(ep, s.t, pred, Some(pred_valid)));
        }
        Ok(())
    })?;
    Ok(out)
}

/// The forecast-file sample of a forecast of episode `ep` at frame `t` (`pred`, `pred_valid` for
/// frames t+1..t+T̄, T̄ = `pred.len()`): the ground truth of those frames, the last observation,
/// the ego camera's world→camera extrinsics of frames t..t+T̄ and its visibility mask at t.
///
/// # Panics
/// If frame t + T̄ is past the episode's end (callers forecast only evaluation samples, with
/// t + T̄ < N).
pub fn forecast_sample(
    ep: &Episode,
    t: usize,
    pred: Vec<Pose>,
    pred_valid: Option<Vec<[f32; NUM_JOINTS]>>,
) -> ForecastSample {
    let h = pred.len();
    assert!(t + h < ep.num_frames(), "sample t = {t} + horizon {h} is past the episode {}", ep.id());
    ForecastSample {
        episode: ep.id().to_string(),
        t,
        pred,
        pred_valid,
        gt: (1..=h).map(|k| ep.poses[t + k]).collect(),
        gt_valid: (1..=h).map(|k| ep.valid[t + k]).collect(),
        last_obs: ep.poses[t],
        last_obs_valid: ep.valid[t],
        ego_extrinsics: Some(ep.ego_extrinsics[t..=t + h].to_vec()),
        last_obs_ego_visible: Some(ep.ego_visible[t]),
    }
}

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
) -> Result<PoseForecast, ForecastError> {
    let spec = data.dims.spec;
    let e = data.episodes.get(episode).ok_or_else(|| ForecastError::Output {
        method: method.name().into(),
        message: format!("no episode {episode} (the split has {})", data.episodes.len()),
    })?;
    let ep = &e.episode;
    let n = ep.num_frames();
    if t >= n {
        return Err(ForecastError::Output {
            method: method.name().into(),
            message: format!("t = {t} is past the last frame {} of episode {}", n.saturating_sub(1), ep.id()),
        });
    }
    let s = EvalSample { episode, t };
    let window = s.window(n, spec);
    let mut result = None;
    for_each_batch(data, &[vec![window]], 1, |_, hb| -> Result<(), ForecastError> {
        let out = method
            .forward(&hb.to_batch(device).inputs, false)
            .map_err(|source| ForecastError::Model { method: method.name().into(), source })?;
        let read = |t: burn::tensor::TensorData| -> Result<Vec<f32>, ForecastError> {
            t.convert::<f32>().try_to_vec::<f32>().map_err(|e| ForecastError::Output {
                method: method.name().into(),
                message: format!("{e:?}"),
            })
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
