//! One module per subcommand.

pub mod demo;
pub mod eval;
pub mod extract;
pub mod forecast;
pub mod model_info;
pub mod score;
pub mod synth;
pub mod train;
pub mod viz;
