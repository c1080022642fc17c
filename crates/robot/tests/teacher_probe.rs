//! A measurement, not a test (ignored): how much a teacher's distillation targets vary over the
//! validation windows of a robot split, against the student's own action features, and how much
//! of that variation lies between tasks (docs/robot.md "What the teacher carries on robot frames").
//!
//! `EXO2EGOPOSE_PROBE_TEACHER_RUN=STUDENT_WITH_TEACHER EXO2EGOPOSE_PROBE_STUDENT_RUN=STUDENT_WITHOUT
//! cargo test --release -p robot --test teacher_probe -- --ignored --nocapture`

use std::path::{Path, PathBuf};

use burn::tensor::Device;
use robot::features::FrameEncoder;
use robot::train::{RobotSplit, Teacher, load_policy, read_run_config};

/// Mean cosine to the mean direction, variance per dimension, and the share of the variance
/// between task means.
fn spread(rows: &[Vec<f32>], tasks: &[usize]) -> (f64, f64, f64) {
    let (n, c) = (rows.len(), rows[0].len());
    let mut mean = vec![0f64; c];
    for r in rows {
        for (m, v) in mean.iter_mut().zip(r) {
            *m += f64::from(*v) / n as f64;
        }
    }
    let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
    let (mut cos, mut total) = (0.0, 0.0);
    for r in rows {
        let r: Vec<f64> = r.iter().map(|&x| f64::from(x)).collect();
        cos += r.iter().zip(&mean).map(|(a, b)| a * b).sum::<f64>() / (norm(&r) * norm(&mean)) / n as f64;
        total += r.iter().zip(&mean).map(|(a, b)| (a - b).powi(2)).sum::<f64>();
    }
    let k = tasks.iter().max().map_or(1, |m| m + 1);
    let (mut sums, mut counts) = (vec![vec![0f64; c]; k], vec![0f64; k]);
    for (r, &t) in rows.iter().zip(tasks) {
        counts[t] += 1.0;
        for (m, v) in sums[t].iter_mut().zip(r) {
            *m += f64::from(*v);
        }
    }
    let mut within = 0.0;
    for (r, &t) in rows.iter().zip(tasks) {
        within += r.iter().zip(&sums[t]).map(|(a, s)| (f64::from(*a) - s / counts[t]).powi(2)).sum::<f64>();
    }
    (cos, total / (n * c) as f64, 1.0 - within / total)
}

#[test]
#[ignore]
fn teacher_targets_against_student_features() {
    let (Ok(with), Ok(without)) =
        (std::env::var("EXO2EGOPOSE_PROBE_TEACHER_RUN"), std::env::var("EXO2EGOPOSE_PROBE_STUDENT_RUN"))
    else {
        eprintln!("skipped: set EXO2EGOPOSE_PROBE_TEACHER_RUN and EXO2EGOPOSE_PROBE_STUDENT_RUN");
        return;
    };
    let cfg = read_run_config(Path::new(&with)).expect("student run with a teacher");
    let enc = FrameEncoder::load(&cfg.model.encoders).expect("encoders");
    let data = PathBuf::from(&cfg.data.benchmark).join(&cfg.data.val_split);
    let val = RobotSplit::open(&data, &cfg.model, &enc, &|s| eprintln!("{s}")).expect("split");
    let teacher =
        Teacher::load(Path::new(&cfg.model.teacher), &cfg.model.teacher_checkpoint, &cfg.model, &enc)
            .expect("teacher");
    let windows = val.windows(&cfg.model.windows(), true, 0);
    let names: Vec<&str> = val.split.lang.iter().map(|a| a.task.as_str()).collect();
    let mut uniq = names.clone();
    uniq.sort_unstable();
    uniq.dedup();
    let lang = val.lookup.lang.as_ref().expect("language windows");
    let tasks: Vec<usize> =
        windows.iter().map(|&(i, _)| uniq.iter().position(|u| *u == names[lang[i]]).unwrap_or(0)).collect();
    let cpu = Device::flex();
    let (scfg, student, _) = load_policy(Path::new(&without), train::trainer::Which::Best).expect("student");
    let (mut t_rows, mut s_rows) = (Vec::new(), Vec::new());
    for chunk in windows.chunks(64) {
        let (_, _, tx) = val.batch(chunk, &cfg.model, &cpu, true).expect("batch");
        let f = teacher.features(&tx.expect("teacher inputs")).expect("teacher");
        let [b, l, c] = f.dims();
        let v = f.into_data().try_to_vec::<f32>().expect("f32");
        t_rows.extend((0..b).map(|i| v[(i * l + l - 1) * c..(i * l + l) * c].to_vec()));
        let (xs, _, _) = val.batch(chunk, &scfg.model, &cpu, false).expect("batch");
        let out = student.forward(&xs, false).expect("student");
        let [b, l, k, c] = out.features.dims();
        let v = out.features.into_data().try_to_vec::<f32>().expect("f32");
        s_rows.extend((0..b).map(|i| v[(i * l + l - 1) * k * c..((i * l + l - 1) * k + 1) * c].to_vec()));
    }
    for (name, rows) in [("teacher targets", &t_rows), ("student features (no teacher)", &s_rows)] {
        let (cos, var, between) = spread(rows, &tasks);
        println!(
            "{name}: {} windows × {} dims, mean cosine to the mean direction {cos:.3}, variance per dimension \
             {var:.4}, share between tasks {between:.2}",
            rows.len(),
            rows[0].len()
        );
    }
}
