//! `--device cpu|cuda:N|wgpu|libtorch|libtorch-cuda:N` (docs/design.md §7): parsed at run time
//! into a burn `Device`. A comma-separated list (`--devices cuda:0,cuda:1`, or `cpu,cpu` for two
//! CPU workers) trains data-parallel on those devices ([`parse_devices`], `trainer::parallel`).
//! GPU backends are compiled in with the cargo features `cuda` (CubeCL's CUDA runtime), `wgpu`
//! and `libtorch` (burn's LibTorch backend, linked against the libtorch of a PyTorch install:
//! the CUDA route that builds offline, docs/performance.md); asking for one that is not compiled
//! in is an error saying which feature to enable.

use burn::tensor::Device;

/// A parsed device choice.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DeviceSpec {
    /// The flex CPU backend.
    Cpu,
    /// CUDA device N.
    Cuda(usize),
    /// The default wgpu adapter.
    Wgpu,
    /// LibTorch on the CPU (`libtorch`) or on CUDA device N (`libtorch-cuda:N`).
    LibTorch(Option<usize>),
}

/// Errors of device selection.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DeviceError {
    /// Not a device string.
    #[error(
        "unknown device {0:?} (expected cpu, cuda:N, wgpu, libtorch or libtorch-cuda:N, or a comma-separated list of them)"
    )]
    Parse(String),
    /// The backend is not compiled in.
    #[error("device {device} needs a build with `--features {feature}`")]
    NotCompiled {
        /// The device asked for.
        device: String,
        /// The cargo feature.
        feature: &'static str,
    },
}

impl std::str::FromStr for DeviceSpec {
    type Err = DeviceError;
    fn from_str(s: &str) -> Result<Self, DeviceError> {
        let t = s.trim().to_ascii_lowercase();
        match t.as_str() {
            "cpu" | "flex" => Ok(DeviceSpec::Cpu),
            "wgpu" => Ok(DeviceSpec::Wgpu),
            "cuda" => Ok(DeviceSpec::Cuda(0)),
            "libtorch" => Ok(DeviceSpec::LibTorch(None)),
            "libtorch-cuda" => Ok(DeviceSpec::LibTorch(Some(0))),
            _ => {
                let index = |prefix: &str| t.strip_prefix(prefix).and_then(|n| n.parse::<usize>().ok());
                if let Some(n) = index("cuda:") {
                    Ok(DeviceSpec::Cuda(n))
                } else if let Some(n) = index("libtorch-cuda:") {
                    Ok(DeviceSpec::LibTorch(Some(n)))
                } else {
                    Err(DeviceError::Parse(s.to_string()))
                }
            }
        }
    }
}

impl std::fmt::Display for DeviceSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            DeviceSpec::Cpu => write!(f, "cpu"),
            DeviceSpec::Cuda(n) => write!(f, "cuda:{n}"),
            DeviceSpec::Wgpu => write!(f, "wgpu"),
            DeviceSpec::LibTorch(None) => write!(f, "libtorch"),
            DeviceSpec::LibTorch(Some(n)) => write!(f, "libtorch-cuda:{n}"),
        }
    }
}

impl DeviceSpec {
    /// The burn device (without autodiff; call `.autodiff()` for training).
    pub fn device(&self) -> Result<Device, DeviceError> {
        match *self {
            DeviceSpec::Cpu => Ok(Device::flex()),
            #[cfg(feature = "cuda")]
            DeviceSpec::Cuda(n) => Ok(Device::cuda(n)),
            #[cfg(not(feature = "cuda"))]
            DeviceSpec::Cuda(_) => {
                Err(DeviceError::NotCompiled { device: self.to_string(), feature: "cuda" })
            }
            #[cfg(feature = "wgpu")]
            DeviceSpec::Wgpu => Ok(Device::wgpu(burn::tensor::DeviceKind::DefaultDevice)),
            #[cfg(not(feature = "wgpu"))]
            DeviceSpec::Wgpu => Err(DeviceError::NotCompiled { device: self.to_string(), feature: "wgpu" }),
            // burn marks its LibTorch backend deprecated in favour of CubeCL's; it is the CUDA
            // route that builds without a download (docs/performance.md).
            #[cfg(feature = "libtorch")]
            #[allow(deprecated)]
            DeviceSpec::LibTorch(None) => Ok(Device::libtorch()),
            #[cfg(feature = "libtorch")]
            #[allow(deprecated)]
            DeviceSpec::LibTorch(Some(n)) => Ok(Device::libtorch_cuda(n)),
            #[cfg(not(feature = "libtorch"))]
            DeviceSpec::LibTorch(_) => {
                Err(DeviceError::NotCompiled { device: self.to_string(), feature: "libtorch" })
            }
        }
    }
}

/// The devices of a `train.device` string: one device, or a comma-separated list for
/// data-parallel training (the first is the main device: validation, optimiser, checkpoints).
pub fn parse_devices(s: &str) -> Result<Vec<DeviceSpec>, DeviceError> {
    s.split(',').map(str::parse).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_device_strings() {
        assert_eq!("cpu".parse(), Ok(DeviceSpec::Cpu));
        assert_eq!("CUDA:1".parse(), Ok(DeviceSpec::Cuda(1)));
        assert_eq!("cuda".parse(), Ok(DeviceSpec::Cuda(0)));
        assert_eq!("wgpu".parse(), Ok(DeviceSpec::Wgpu));
        assert!(matches!("cuda:x".parse::<DeviceSpec>(), Err(DeviceError::Parse(_))));
        assert!(matches!("tpu".parse::<DeviceSpec>(), Err(DeviceError::Parse(_))));
        assert_eq!("libtorch".parse(), Ok(DeviceSpec::LibTorch(None)));
        assert_eq!("LibTorch-CUDA:2".parse(), Ok(DeviceSpec::LibTorch(Some(2))));
        assert!(matches!("libtorch-cuda:".parse::<DeviceSpec>(), Err(DeviceError::Parse(_))));
        assert_eq!(DeviceSpec::LibTorch(Some(1)).to_string(), "libtorch-cuda:1");
        assert_eq!(DeviceSpec::LibTorch(None).to_string(), "libtorch");
        assert_eq!(DeviceSpec::Cuda(3).to_string(), "cuda:3");
        assert_eq!(parse_devices("cuda:0, cuda:1"), Ok(vec![DeviceSpec::Cuda(0), DeviceSpec::Cuda(1)]));
        assert_eq!(parse_devices("cpu"), Ok(vec![DeviceSpec::Cpu]));
        assert!(matches!(parse_devices("cpu,"), Err(DeviceError::Parse(_))));
    }

    #[test]
    fn cpu_is_always_available() {
        assert!(DeviceSpec::Cpu.device().is_ok());
        #[cfg(not(feature = "cuda"))]
        assert!(matches!(
            DeviceSpec::Cuda(0).device(),
            Err(DeviceError::NotCompiled { feature: "cuda", .. })
        ));
        #[cfg(not(feature = "libtorch"))]
        assert!(matches!(
            DeviceSpec::LibTorch(None).device(),
            Err(DeviceError::NotCompiled { feature: "libtorch", .. })
        ));
    }
}
