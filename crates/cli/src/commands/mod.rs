//! One module per subcommand, and the dispatch from a method name to its config type (over the
//! method registry, `models::for_each_method!`).

pub mod bench;
pub mod demo;
pub mod eval;
pub mod extract;
pub mod forecast;
pub mod model_info;
pub mod plots;
pub mod prepare;
pub mod pretrain;
pub mod probe_features;
pub mod robot;
pub mod score;
pub mod stream;
pub mod synth;
pub mod table3;
pub mod tables;
pub mod train;
pub mod tsne;
pub mod viz;

/// The dispatch arm of [`with_method!`]: one comparison per entry of the method registry
/// (`models::for_each_method!`).
macro_rules! dispatch_method {
    (($name:expr, $f:ident, $args:tt) $($config:path => $label:literal, $table1:literal, [$($paper:tt)*];)*) => {{
        let name: &str = $name;
        $(if name == <$config as models::MethodConfig>::NAME { $f::<$config> $args } else)* {
            anyhow::bail!("unknown method `{name}` (known: {:?})", models::methods::METHODS)
        }
    }};
}
pub(crate) use dispatch_method;

/// Calls `$f::<C>(args…)` with the config type `C` of the method named `$name` (one of
/// `models::methods::METHODS`, from the registry `models::for_each_method!`); an unknown name is
/// an error listing the known ones.
macro_rules! with_method {
    ($name:expr, $f:ident($($a:expr),* $(,)?)) => {
        models::for_each_method!(crate::commands::dispatch_method!($name, $f, ($($a),*)))
    };
}
pub(crate) use with_method;

/// Up to `n` samples to show, spread over the episodes of `data`: in each chosen episode the
/// latest frame t ≥ 9 with at least 30 valid joints and `horizon` frames after it (else its
/// middle frame), as (episode index, t). The demo's overlays and `eval --rrd` use it.
pub fn showcase_samples(data: &::train::data::SplitData, n: usize, horizon: usize) -> Vec<(usize, usize)> {
    let n_ep = data.episodes.len();
    (0..n.min(n_ep))
        .filter_map(|i| {
            let e = i * n_ep / n.max(1);
            let ep = &data.episodes[e].episode;
            let frames = ep.num_frames();
            if frames <= horizon {
                return None;
            }
            let pick = (0..frames - horizon)
                .rev()
                .find(|&t| ep.valid[t].iter().filter(|v| **v).count() >= 30 && t >= 9)
                .unwrap_or(frames / 2);
            Some((e, pick))
        })
        .collect()
}

/// Checks, before any work, that a recording can be written to `path`: a build with the `rerun`
/// feature, and no file there already.
pub fn check_recording_target(path: &std::path::Path) -> anyhow::Result<()> {
    anyhow::ensure!(
        cfg!(feature = "rerun"),
        "cannot write {}: this binary was built without rerun recordings; build it with `cargo build --release -p exo2egopose --features rerun` (docs/viewer.md)",
        path.display()
    );
    anyhow::ensure!(!path.exists(), "{} exists; choose another path", path.display());
    Ok(())
}

/// Writes a rerun recording of frames `frames` of `ep` (with `forecast`) to `path` and says so; in a
/// build without the `rerun` feature, an error saying how to get one.
pub fn write_recording(
    path: &std::path::Path,
    ep: &datasets::format::Episode,
    frames: std::ops::RangeInclusive<usize>,
    forecast: Option<&::train::forecast::PoseForecast>,
) -> anyhow::Result<()> {
    #[cfg(feature = "rerun")]
    {
        let s = crate::recording::write_rrd(path, ep, frames, forecast)?;
        eprintln!(
            "wrote {} (rerun recording: episode {}, frames {}–{}, {} exo view(s){}; open with `rerun {}`)",
            path.display(),
            ep.id(),
            s.frames.start(),
            s.frames.end(),
            s.exo_views,
            if s.forecast { ", the forecast" } else { "" },
            path.display()
        );
        Ok(())
    }
    #[cfg(not(feature = "rerun"))]
    {
        let _ = (ep, frames, forecast);
        check_recording_target(path)
    }
}
