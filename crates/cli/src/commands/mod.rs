//! One module per subcommand, and the one place that maps a method name to its config type.

pub mod demo;
pub mod eval;
pub mod extract;
pub mod forecast;
pub mod model_info;
pub mod prepare;
pub mod pretrain;
pub mod score;
pub mod synth;
pub mod tables;
pub mod train;
pub mod tsne;
pub mod viz;

/// Calls `$f::<C>(args…)` with the method config type `C` of the method named `$name` (one of
/// `models::methods::METHODS`); an unknown name is an error listing the known ones.
macro_rules! with_method {
    ($name:expr, $f:ident($($a:expr),* $(,)?)) => {
        match $name {
            "exo2egopose" => $f::<models::Exo2EgoPoseConfig>($($a),*),
            "constant-pose" => $f::<models::methods::ConstantPoseConfig>($($a),*),
            "constant-velocity" => $f::<models::methods::ConstantVelocityConfig>($($a),*),
            "random" => $f::<models::methods::RandomUniformConfig>($($a),*),
            "usst" => $f::<models::methods::UsstConfig>($($a),*),
            "gcbc" => $f::<models::methods::GcbcConfig>($($a),*),
            "mcil" => $f::<models::methods::McilConfig>($($a),*),
            "hulc" => $f::<models::methods::HulcConfig>($($a),*),
            "gr1" => $f::<models::methods::Gr1Config>($($a),*),
            "ar-vrm" => $f::<models::methods::ArVrmConfig>($($a),*),
            other => anyhow::bail!("unknown method `{other}` (known: {:?})", models::methods::METHODS),
        }
    };
}
pub(crate) use with_method;
