//! The actor's forward pass on the host, for the recognizer's per-observation queries.
//!
//! Recognition asks the GC policy about one state and a few dozen goals at a time (the candidate
//! goals and the marginal scorer's intermediate targets): matrices of 10-30 rows, where a burn
//! forward pass spends more time creating tensors and dispatching its nine operations than
//! multiplying. [`HostActor`] copies the actor's weights once and runs the same layers with the
//! `gemm` crate's kernels (the ones burn's flex backend calls) into buffers it owns: measured
//! 10.9 against 19.7 us (p50) for 10 rows and 21.5 against 30.7 us for 26 (this 2-core VM).
//! Training keeps the burn actor; a [`HostActor`] is a snapshot of its weights.

use crate::nets::{Actor, Dense};
use crate::sac::to_vec;

/// One dense layer `y = x W + b`, `W` row-major `[d_in, d_out]` as in [`Dense`].
#[derive(Debug, Clone)]
struct Layer {
    w: Vec<f32>,
    b: Vec<f32>,
    d_in: usize,
    d_out: usize,
}

impl Layer {
    fn of(d: &Dense) -> Self {
        let [d_in, d_out] = d.weight.val().dims();
        Self {
            w: to_vec(d.weight.val()),
            b: to_vec(d.bias.val()),
            d_in,
            d_out,
        }
    }

    /// `out = x W + b` for `rows` rows of `x` (row-major `[rows, d_in]`), then ReLU if `relu`.
    fn forward(&self, x: &[f32], rows: usize, relu: bool, out: &mut Vec<f32>) {
        assert_eq!(x.len(), rows * self.d_in, "layer input");
        out.clear();
        for _ in 0..rows {
            out.extend_from_slice(&self.b);
        }
        // SAFETY: `out` holds `rows x d_out`, `x` `rows x d_in` and `w` `d_in x d_out` elements
        // (asserted above and by construction), all row-major with the strides given; the three
        // do not overlap (`out` is a separate allocation). `read_dst` makes it out = out + x W.
        unsafe {
            gemm::gemm(
                rows,
                self.d_out,
                self.d_in,
                out.as_mut_ptr(),
                1,
                self.d_out as isize,
                true,
                x.as_ptr(),
                1,
                self.d_in as isize,
                self.w.as_ptr(),
                1,
                self.d_out as isize,
                1.0f32,
                1.0f32,
                false,
                false,
                false,
                gemm::Parallelism::None,
            );
        }
        if relu {
            out.iter_mut().for_each(|v| *v = v.max(0.0));
        }
    }
}

/// A snapshot of an [`Actor`]'s weights with a host forward pass.
#[derive(Debug, Clone)]
pub struct HostActor {
    hidden: Vec<Layer>,
    head: Layer,
}

impl HostActor {
    /// Copies the weights of `actor`.
    pub fn new(actor: &Actor) -> Self {
        Self {
            hidden: actor.hidden.iter().map(Layer::of).collect(),
            head: Layer::of(&actor.head),
        }
    }

    /// Input width.
    pub fn input_dim(&self) -> usize {
        self.hidden.first().unwrap_or(&self.head).d_in
    }

    /// [`Actor::forward`] on the host: `x` row-major `[rows, input_dim]` -> `[rows, 4]` =
    /// `[mean, log_std (unclamped)]` per row.
    pub fn forward(&self, x: &[f32], rows: usize) -> Vec<f32> {
        let (mut cur, mut next) = (x.to_vec(), Vec::new());
        for layer in &self.hidden {
            layer.forward(&cur, rows, true, &mut next);
            std::mem::swap(&mut cur, &mut next);
        }
        self.head.forward(&cur, rows, false, &mut next);
        next
    }
}
