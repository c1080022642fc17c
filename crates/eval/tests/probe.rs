//! The linear probes of `exo2egopose probe-features` (`eval::probe`): the ridge solver recovers a
//! known linear map and finds nothing in noise, the within-episode R² sees through a feature that
//! only names the episode, and the exo target is the projection of the wrist through the cameras.

use eval::probe::ridge::Standardizer;
use eval::probe::{Matrix, RidgeConfig, ego_to_exo_pixels, fit_ridge, fit_ridge_blocks, score};
use hands::Intrinsics;
use hands::camera::{Rigid, axis_angle};
use util::rng::SplitMix64;

/// `rows × cols` standard normal values.
fn normal(rng: &mut SplitMix64, rows: usize, cols: usize) -> Matrix {
    Matrix::from_vec(rows, cols, (0..rows * cols).map(|_| rng.normal()).collect())
}

/// `x · w + b` for `x` `[n, d]`, `w` `[d, m]`.
fn affine(x: &Matrix, w: &Matrix, b: &[f64]) -> Matrix {
    let mut y = Matrix::zeros(x.rows, w.cols);
    for r in 0..x.rows {
        for (c, bc) in b.iter().enumerate() {
            y.data[r * w.cols + c] =
                bc + (0..x.cols).map(|i| x.row(r)[i] * w.data[i * w.cols + c]).sum::<f64>();
        }
    }
    y
}

/// Group ids: `n` rows in runs of `per` (episodes of `per` frames).
fn runs(n: usize, per: usize) -> Vec<usize> {
    (0..n).map(|r| r / per).collect()
}

#[test]
fn ridge_recovers_a_known_linear_map() {
    let mut rng = SplitMix64::new(11);
    let (d, m) = (12, 3);
    // Features on different scales and offsets: the standardisation must undo them.
    let scale_feats = |x: &mut Matrix| {
        for r in 0..x.rows {
            for i in 0..x.cols {
                x.data[r * x.cols + i] = x.data[r * x.cols + i] * (1.0 + i as f64 * 10.0) + 100.0 * i as f64;
            }
        }
    };
    let mut x = normal(&mut rng, 600, d);
    let mut xv = normal(&mut rng, 200, d);
    scale_feats(&mut x);
    scale_feats(&mut xv);
    let w = normal(&mut rng, d, m);
    let b = [500.0, -20.0, 3.0];
    let mut y = affine(&x, &w, &b);
    // A little noise so the problem is a regression, not an interpolation.
    y.data.iter_mut().for_each(|v| *v += 0.01 * rng.normal());
    let yv = affine(&xv, &w, &b);
    // A grid down to 1e-8: on a map this clean, the penalty is the only error left.
    let cfg = RidgeConfig { lambdas: (-8..=2).map(|e| 10f64.powi(e)).collect(), folds: 5 };
    let fit = fit_ridge(&x, &y, &runs(600, 50), &cfg).expect("fit");
    let pred = fit.predict(&xv);
    let s = score(&yv, &pred, &runs(200, 50), &y.column_means());
    assert!(s.r2.expect("varies") > 0.9999, "R² {:?}", s.r2);
    assert!(s.mean_error < 0.05 * s.train_mean_error, "{s:?}");
    // The cross-validation prefers the smallest penalties on a nearly noiseless map.
    assert!(fit.lambda <= 1e-6, "λ {}", fit.lambda);
    assert_eq!(fit.cv_mse.len(), cfg.lambdas.len());
    // The weights, back in raw feature units, are the map's.
    for i in 0..d {
        for c in 0..m {
            let raw = fit.weights.data[i * m + c] / fit.standardizer.scale[i];
            assert!((raw - w.data[i * m + c]).abs() < 1e-3, "w[{i}][{c}] {raw} vs {}", w.data[i * m + c]);
        }
    }
}

#[test]
fn ridge_finds_nothing_in_noise() {
    let mut rng = SplitMix64::new(12);
    let x = normal(&mut rng, 800, 20);
    let y = normal(&mut rng, 800, 2);
    let xv = normal(&mut rng, 400, 20);
    let yv = normal(&mut rng, 400, 2);
    let fit = fit_ridge(&x, &y, &runs(800, 40), &RidgeConfig::default()).expect("fit");
    let s = score(&yv, &fit.predict(&xv), &runs(400, 40), &y.column_means());
    let r2 = s.r2.expect("varies");
    assert!(r2.abs() < 0.05 && r2 < 0.01, "R² {r2}");
    // Nothing to learn: the cross-validation picks a strong penalty.
    assert!(fit.lambda >= 1.0, "λ {}", fit.lambda);
    assert!(s.mean_error >= 0.99 * s.train_mean_error, "{s:?}");
}

#[test]
fn within_episode_r2_is_zero_for_a_feature_that_only_names_the_episode() {
    // Episodes of 40 frames: the feature is a per-episode constant vector; the target is a
    // per-episode offset (a linear function of that vector) plus a within-episode motion that no
    // feature carries.
    let mut rng = SplitMix64::new(13);
    let (d, per) = (6, 40);
    let w = normal(&mut rng, d, 3);
    let make = |rng: &mut SplitMix64, episodes: usize| {
        let (mut x, mut y) = (Vec::new(), Vec::new());
        for _ in 0..episodes {
            let f: Vec<f64> = (0..d).map(|_| rng.normal()).collect();
            let phase = rng.range(0.0, std::f64::consts::TAU);
            for t in 0..per {
                x.extend_from_slice(&f);
                for c in 0..3 {
                    let offset: f64 = (0..d).map(|i| 100.0 * f[i] * w.data[i * 3 + c]).sum();
                    y.push(offset + 20.0 * (0.3 * t as f64 + phase + c as f64).sin());
                }
            }
        }
        (Matrix::from_vec(episodes * per, d, x), Matrix::from_vec(episodes * per, 3, y))
    };
    let (x, y) = make(&mut rng, 30);
    let (xv, yv) = make(&mut rng, 10);
    let fit = fit_ridge(&x, &y, &runs(x.rows, per), &RidgeConfig::default()).expect("fit");
    let s = score(&yv, &fit.predict(&xv), &runs(xv.rows, per), &y.column_means());
    assert_eq!(s.episodes, 10);
    assert!(s.r2.expect("varies") > 0.9, "overall R² {:?}", s.r2);
    assert!(s.within_r2.expect("varies").abs() < 1e-9, "within-episode R² {:?}", s.within_r2);
    // A feature that does carry the motion scores high on both.
    let with_motion = |x: &Matrix, y: &Matrix| {
        let mut data = Vec::new();
        for r in 0..x.rows {
            data.extend_from_slice(x.row(r));
            data.extend_from_slice(y.row(r));
        }
        Matrix::from_vec(x.rows, d + 3, data)
    };
    let fit = fit_ridge(&with_motion(&x, &y), &y, &runs(x.rows, per), &RidgeConfig::default()).expect("fit");
    let s = score(&yv, &fit.predict(&with_motion(&xv, &yv)), &runs(xv.rows, per), &y.column_means());
    assert!(s.within_r2.expect("varies") > 0.99, "{s:?}");
}

#[test]
fn blocks_share_one_fit_and_get_their_own_lambda() {
    // One block is a clean linear map, the other noise: each block chooses its own λ, and each
    // equals the fit of that block alone.
    let mut rng = SplitMix64::new(14);
    let x = normal(&mut rng, 400, 8);
    let w = normal(&mut rng, 8, 2);
    let clean = affine(&x, &w, &[0.0, 0.0]);
    let noise = normal(&mut rng, 400, 3);
    let mut y = Matrix::zeros(400, 5);
    for r in 0..400 {
        y.data[r * 5..r * 5 + 2].copy_from_slice(clean.row(r));
        y.data[r * 5 + 2..r * 5 + 5].copy_from_slice(noise.row(r));
    }
    let g = runs(400, 20);
    let cfg = RidgeConfig::default();
    let fits = fit_ridge_blocks(&x, &y, &[0..2, 2..5], &g, &cfg).expect("fit");
    assert!(fits[0].lambda < fits[1].lambda, "{} vs {}", fits[0].lambda, fits[1].lambda);
    let alone = fit_ridge(&x, &noise, &g, &cfg).expect("fit");
    assert_eq!(alone.lambda, fits[1].lambda);
    for (a, b) in alone.weights.data.iter().zip(&fits[1].weights.data) {
        assert!((a - b).abs() < 1e-9);
    }
}

#[test]
fn ridge_rejects_bad_settings_instead_of_panicking() {
    let mut rng = SplitMix64::new(15);
    let x = normal(&mut rng, 10, 3);
    let y = normal(&mut rng, 10, 1);
    let g = runs(10, 5);
    assert!(fit_ridge(&x, &y, &g, &RidgeConfig { lambdas: vec![], folds: 5 }).is_err());
    assert!(fit_ridge(&x, &y, &g, &RidgeConfig { lambdas: vec![-1.0], folds: 5 }).is_err());
    assert!(fit_ridge(&x, &y, &g[..9], &RidgeConfig::default()).is_err());
    // A constant feature gets scale 1 and a zero weight.
    let mut xc = x.clone();
    (0..10).for_each(|r| xc.data[r * 3] = 7.0);
    assert_eq!(Standardizer::fit(&xc).scale[0], 1.0);
    let fit = fit_ridge(&xc, &y, &g, &RidgeConfig::default()).expect("fit");
    assert_eq!(fit.weights.data[0], 0.0);
}

#[test]
fn exo_target_is_the_wrist_projected_through_both_cameras() {
    // World: the exo camera sits at (0, 0, -1000) looking along +z (identity rotation), so a
    // world point (x, y, z) is at (x, y, z + 1000) in it.
    let k = Intrinsics { fx: 100.0, fy: 80.0, cx: 32.0, cy: 24.0, width: 64, height: 48 };
    let exo = Rigid { r: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], t: [0.0, 0.0, 1000.0] };
    // The ego camera: rotated and moved.
    let ego = Rigid { r: axis_angle([0.2, 1.0, 0.4], 0.9), t: [30.0, -250.0, 400.0] };
    let world = [100.0, -50.0, 0.0];
    let p_ego = ego.apply(world);
    let uv = ego_to_exo_pixels(p_ego, &ego, &exo, &k).expect("in front");
    // By hand: exo camera point (100, −50, 1000) → u = 100·100/1000 + 32 = 42, v = 80·(−50)/1000 + 24 = 20.
    assert!((uv[0] - 42.0).abs() < 1e-9 && (uv[1] - 20.0).abs() < 1e-9, "{uv:?}");
    // A point behind the exo camera has no pixel.
    assert_eq!(ego_to_exo_pixels(ego.apply([0.0, 0.0, -2000.0]), &ego, &exo, &k), None);
}

/// A 4-episode synthetic benchmark (train 2, val 1, test 1) and its cache with the tiny encoders'
/// random stand-ins, under `dir`.
fn benchmark_and_cache(dir: &std::path::Path, seed: u64) -> (std::path::PathBuf, std::path::PathBuf) {
    use encoders::{
        CacheWriter, Device, EncoderSettings, EpisodeFrames, Frame, Preset, dataset_id, extract_episode,
    };
    let data = dir.join(format!("data{seed}"));
    let cache = dir.join(format!("cache{seed}"));
    let cfg = datasets::synth::SynthConfig { episodes: 4, seed, image_size: 32, ..Default::default() };
    datasets::synth::generate(&data, &cfg, &|_, _| {}).expect("synth");
    let set = EncoderSettings::new(Preset::Tiny, 0).load(&Device::flex()).expect("tiny encoders");
    let mut w =
        CacheWriter::create_or_resume(&cache, set.cache_spec(dataset_id(&data).expect("id"))).expect("cache");
    let bench = datasets::Benchmark::open(&data).expect("benchmark");
    for e in &bench.manifest.episodes {
        let ep = bench.load_episode(&e.id).expect("episode");
        let frames = EpisodeFrames {
            id: e.id.clone(),
            ego: (0..ep.num_frames()).map(|t| ep.ego_frame_path(t)).collect(),
            exo: (0..ep.meta.exo.len())
                .map(|v| (0..ep.meta.exo[v].num_frames).map(|t| ep.exo_frame_path(v, t)).collect())
                .collect(),
            instructions: ep.meta.instructions.iter().map(|i| i.text.clone()).collect(),
        };
        let f = extract_episode(&set, &frames, 32, &Frame::read, &mut |_| {}).expect("extract");
        w.write_episode(&f).expect("write");
    }
    (data, cache)
}

#[test]
fn probe_features_reads_a_benchmark_and_its_cache_and_refuses_another() {
    use eval::probe::{ProbeConfig, ProbeError, probe_features};
    let dir = tempfile::tempdir().expect("tempdir");
    let (data, cache) = benchmark_and_cache(dir.path(), 5);
    // 8 × 8 pixels and a width cap of 512: the two 1,024-wide patch families are left out.
    let cfg = ProbeConfig {
        ridge: RidgeConfig { lambdas: vec![0.1, 10.0], folds: 2 },
        max_dim: 512,
        pixels: 8,
        threads: 2,
    };
    let report = probe_features(&data, &cache, &cfg).expect("probe");
    assert_eq!((report.train.episodes, report.val.episodes), (2, 1));
    for t in &report.targets {
        for (c, frames) in [(t.train, report.train.frames), (t.val, report.val.frames)] {
            assert_eq!(c.used + c.wrist_invalid + c.no_calibration + c.behind_camera, frames, "{}", t.key);
        }
        // A target is probed iff it has two training frames and one val frame.
        assert_eq!(t.skipped.is_none(), t.train.used >= 2 && t.val.used > 0, "{t:?}");
    }
    let live = report.targets.iter().filter(|t| t.skipped.is_none()).count();
    assert!(live > 0, "{:?}", report.targets);
    let skipped: Vec<&str> =
        report.families.iter().filter(|f| f.skipped.is_some()).map(|f| f.key.as_str()).collect();
    assert_eq!(skipped, ["ego.mae.patches", "exo.0.mae.patches"]);
    let pixels = report.families.iter().find(|f| f.key == "exo.0.pixels").expect("pixel family");
    assert_eq!(pixels.dim, 8 * 8 * 3);
    let probed = report.families.len() - skipped.len();
    assert_eq!(report.results.len(), probed * live);
    for r in &report.results {
        assert!(r.val.r2.is_some_and(f64::is_finite) && r.val.mean_error.is_finite(), "{r:?}");
        assert!(cfg.ridge.lambdas.contains(&r.lambda) && r.cv.len() == 2, "{r:?}");
    }
    // The table has a row per probe; the JSON holds the same figures.
    let md = report.markdown();
    assert_eq!(
        md.lines().filter(|l| l.starts_with("| ") && l.contains(" wrist, ")).count(),
        report.targets.len() + report.results.len()
    );
    // Left-out families (and targets) are named under the table.
    assert!(md.contains("Not probed: ego MAE patches (all) (1024 features > --max-dim 512)"), "{md}");
    let json_path = dir.path().join("probe.json");
    report.write_json(&json_path).expect("json");
    let back: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&json_path).expect("read")).expect("parse");
    assert_eq!(back["results"].as_array().map(Vec::len), Some(report.results.len()));
    assert_eq!(back["results"][0]["val"]["r2"].as_f64(), report.results[0].val.r2);

    // The cache of another benchmark is refused, naming the field.
    let (other, _) = benchmark_and_cache(dir.path(), 6);
    let err = probe_features(&other, &cache, &cfg).expect_err("another benchmark's cache");
    assert!(matches!(err, ProbeError::Cache { .. }) && err.to_string().contains("spec.dataset"), "{err}");
    // A cache whose val episode file is gone names that episode.
    let val_id = datasets::Benchmark::open(&data).expect("benchmark").split("val")[0].clone();
    std::fs::remove_file(cache.join("episodes").join(format!("{val_id}.safetensors"))).expect("remove");
    let err = probe_features(&data, &cache, &cfg).expect_err("missing episode file");
    assert!(err.to_string().contains(&val_id), "{err}");
}
