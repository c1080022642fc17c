//! Gradient clipping by the global norm over all parameters (the `optim.grad_clip_norm` of the
//! config, docs/design.md §4 training recipe): with g the concatenation of every parameter's
//! gradient, all gradients are scaled by `min(1, max_norm / ‖g‖₂)`, as PyTorch's
//! `clip_grad_norm_`. burn's `GradientClipping::Norm` clips each parameter tensor by its own norm,
//! which is a different rule, so it is not used.

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::GradientsParams;
use burn::tensor::Tensor;

struct SquaredNorms<'a> {
    grads: &'a GradientsParams,
    parts: Vec<Tensor<1>>,
}

impl ModuleVisitor for SquaredNorms<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.get::<D>(param.id) {
            self.parts.push(g.powi_scalar(2).sum());
        }
    }
}

struct Scale<'a> {
    grads: &'a mut GradientsParams,
    factor: f64,
}

impl ModuleVisitor for Scale<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.remove::<D>(param.id) {
            self.grads.register(param.id, g.mul_scalar(self.factor));
        }
    }
}

/// The global L2 norm of the gradients of `model`'s parameters in `grads`.
pub fn global_norm<M: Module>(model: &M, grads: &GradientsParams) -> f64 {
    let mut v = SquaredNorms { grads, parts: Vec::new() };
    model.visit(&mut v);
    if v.parts.is_empty() {
        return 0.0;
    }
    let total: f64 = Tensor::cat(v.parts, 0).sum().into_scalar::<f32>().into();
    total.sqrt()
}

/// Scales every gradient by `min(1, max_norm / ‖g‖₂)` and returns the norm before clipping.
/// `max_norm ≤ 0` leaves the gradients as they are.
pub fn clip_global_norm<M: Module>(model: &M, grads: &mut GradientsParams, max_norm: f64) -> f64 {
    let norm = global_norm(model, grads);
    if max_norm > 0.0 && norm > max_norm {
        let mut s = Scale { grads, factor: max_norm / norm };
        model.visit(&mut s);
    }
    norm
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::{Device, TensorData};

    #[derive(Module, Debug)]
    struct Two {
        a: Param<Tensor<1>>,
        b: Param<Tensor<2>>,
    }

    fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        t.into_data().try_to_vec::<f32>().expect("f32")
    }

    /// Gradients (3, 4) and [[12]]: the global norm is √(9 + 16 + 144) = 13; clipping at 6.5
    /// halves every gradient (a per-tensor clip would leave (3, 4) alone, norm 5 < 6.5).
    #[test]
    fn clips_by_the_norm_over_all_parameters() {
        let d = Device::flex();
        let m = Two {
            a: Param::from_tensor(Tensor::zeros([2], &d)),
            b: Param::from_tensor(Tensor::zeros([1, 1], &d)),
        };
        let mut g = GradientsParams::new();
        g.register(m.a.id, Tensor::<1>::from_data(TensorData::new(vec![3.0f32, 4.0], [2]), &d));
        g.register(m.b.id, Tensor::<2>::from_data(TensorData::new(vec![12.0f32], [1, 1]), &d));
        assert!((global_norm(&m, &g) - 13.0).abs() < 1e-6);
        let before = clip_global_norm(&m, &mut g, 6.5);
        assert!((before - 13.0).abs() < 1e-6);
        assert_eq!(values(g.get::<1>(m.a.id).expect("a")), vec![1.5, 2.0]);
        assert_eq!(values(g.get::<2>(m.b.id).expect("b")), vec![6.0]);
        // Below the threshold nothing changes.
        let before = clip_global_norm(&m, &mut g, 100.0);
        assert!((before - 6.5).abs() < 1e-6);
        assert_eq!(values(g.get::<1>(m.a.id).expect("a")), vec![1.5, 2.0]);
    }
}
