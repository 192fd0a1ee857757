//! Neural-network building blocks on faer: a flat parameter store, layers with hand-written backward passes,
//! orthogonal initialisation, Adam, gradient clipping and finite-difference checks.
//!
//! # Design
//!
//! - **One flat buffer per model.** A [`ParamLayout`] lists every parameter (name, shape, offset); a
//!   [`ParamBuf`] holds values for all of them in one `Vec<T>`. Gradients, and Adam's moments, are further
//!   buffers of the same layout, so optimiser steps, clipping, zeroing, summing per-worker gradients,
//!   checkpoints and finite differences are single loops.
//! - **Layers are handles.** [`Linear`], [`Mlp`] and [`Gru`] hold only [`Param`] handles and sizes: no values
//!   and no scalar type. Their methods are generic over [`Scalar`] (`f32` for training, `f64` for gradient
//!   checks) and view their slices as column-major faer matrices.
//! - **Batch in rows.** Inputs are `batch × features`; a minibatch is one GEMM per affine map
//!   (`faer::linalg::matmul::matmul` with the caller's [`Par`](faer::Par); pass `Par::Seq` inside rayon
//!   workers).
//! - **Caller-owned workspaces.** Forward passes cache what backward needs in an [`MlpWorkspace`] /
//!   [`GruWorkspace`] built for a maximum batch. Buffers grow only when a larger batch arrives, so once warmed up
//!   the hot path allocates nothing (faer's matmul with `Par::Seq` does not allocate; `Par::Rayon` may, inside
//!   rayon). [`Linear`] needs no workspace at all.
//! - **Backward accumulates.** Parameter gradients are *added* to the gradient buffer (zero it with
//!   [`ParamBuf::fill_zero`] before a minibatch), so a layer applied several times, e.g. a message MLP shared by
//!   all graph propagation steps, sums its gradients naturally. Input gradients go where an [`InputGrad`] says.
//!
//! # Example: a policy head trained on a batch
//!
//! ```
//! use std::sync::Arc;
//! use coordigraph::nn::{self, Adam, AdamConfig, InputGrad, Mlp, MlpConfig, MlpWorkspace, ParamBuf, ParamLayout};
//! use faer::{Mat, Par};
//!
//! // Build: layers register their parameters in one layout.
//! let mut layout = ParamLayout::new();
//! let actor = Mlp::new(&mut layout, "actor", &MlpConfig::new(11, &[64, 64], 3));
//! let log_std = layout.add("actor.log_std", 1, 3);
//! let layout = Arc::new(layout);
//!
//! let mut params = ParamBuf::<f32>::zeros(&layout);
//! let mut rng = nn::init::rng(7);
//! actor.init_orthogonal(&mut params, 2f64.sqrt(), 0.01, &mut rng);
//! let mut grads = params.zeros_like();
//! let mut adam = Adam::new(&params, AdamConfig::default());
//! let mut ws = MlpWorkspace::new(&actor, 64);
//!
//! // One minibatch: forward, a loss gradient, backward, clip, step.
//! let obs = Mat::<f32>::from_fn(64, 11, |i, j| ((i * 11 + j) as f32).sin());
//! let mean = actor.forward(&params, &mut ws, obs.as_ref(), Par::Seq);
//! let dmean = Mat::<f32>::from_fn(64, 3, |i, j| mean[(i, j)] / 64.0); // d/dmean of ½·mean²/64
//! grads.fill_zero();
//! actor.backward(&params, &mut grads, &mut ws, obs.as_ref(), dmean.as_ref(), InputGrad::Skip, Par::Seq);
//! grads.slice_mut(log_std).fill(0.1);
//! nn::check::check_params_and_grads(&params, &grads).unwrap();
//! let norm = nn::clip::clip_grad_norm(&mut grads, 0.5);
//! adam.step(&mut params, &grads);
//! assert!(norm > 0.0);
//!
//! // Checkpoint: values and optimiser state, loadable only into the same architecture.
//! let bytes = params.to_bytes();
//! let mut restored = params.zeros_like();
//! restored.load_bytes(&bytes).unwrap();
//! assert_eq!(restored.as_slice(), params.as_slice());
//! ```

pub mod activation;
pub mod adam;
pub mod check;
pub mod clip;
pub mod error;
pub mod fastmath;
pub mod gradcheck;
pub mod graph;
pub mod gru;
pub mod init;
pub mod input_grad;
pub mod io;
pub mod layer_norm;
pub mod linear;
pub mod mlp;
pub mod params;
pub mod reduce;
pub mod scalar;
pub mod scratch;
pub mod subequivariant;

pub use activation::Activation;
pub use adam::{Adam, AdamConfig, AdamStep};
pub use error::{NnError, NnResult};
pub use gru::{Gru, GruWorkspace};
pub use input_grad::InputGrad;
pub use layer_norm::{LayerNorm, LayerNormWorkspace};
pub use linear::Linear;
pub use mlp::{Mlp, MlpConfig, MlpWorkspace};
pub use params::{Param, ParamBuf, ParamEntry, ParamLayout};
pub use scalar::Scalar;
pub use scratch::Scratch;
